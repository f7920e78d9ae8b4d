// fepilot console (desktop page): camera, decision, policy heat map, mini-map, lane-pose plots.
import { PREFS, RobotLink, bindKeys, fmt, prefInfo } from "/static/common.js";

const $ = (id) => document.getElementById(id);
const HISTORY_S = 60;

let config = null;
let state = null;
let stateAt = 0; // performance.now() when `state` arrived
let history = []; // {time, d, phi, preference, barrier, episode}
let trail = []; // recent poses for the mini-map
let mapLayer = null; // pre-rendered track
let robotLink = null; // the RobotLink, for the robot selector

// ---------------------------------------------------------------------- canvas helpers
function fit(canvas) {
  const dpr = window.devicePixelRatio || 1;
  const w = Math.max(10, Math.round(canvas.clientWidth));
  const h = Math.max(10, Math.round(canvas.clientHeight));
  if (canvas.width !== Math.round(w * dpr) || canvas.height !== Math.round(h * dpr)) {
    canvas.width = Math.round(w * dpr);
    canvas.height = Math.round(h * dpr);
  }
  const ctx = canvas.getContext("2d");
  ctx.setTransform(dpr, 0, 0, dpr, 0, 0);
  return { ctx, w, h };
}

const PLASMA = [[13, 8, 135], [126, 3, 168], [204, 71, 120], [248, 149, 64], [240, 249, 33]];
function plasma(t) {
  const x = Math.min(1, Math.max(0, t)) * (PLASMA.length - 1);
  const i = Math.min(PLASMA.length - 2, Math.floor(x));
  const f = x - i;
  const c = PLASMA[i].map((a, k) => Math.round(a + (PLASMA[i + 1][k] - a) * f));
  return `rgb(${c[0]},${c[1]},${c[2]})`;
}

function hexA(hex, a) {
  const n = parseInt(hex.slice(1), 16);
  return `rgba(${(n >> 16) & 255},${(n >> 8) & 255},${n & 255},${a})`;
}

// ---------------------------------------------------------------------- policy heat map
function drawPolicy() {
  drawGrid("policy", state && state.probs, "policy-max", "\u03c0");
  drawGrid("qgrid", state && state.q, "q-max", "q");
}

// a probability over the action grid as a heat map, with u_ref (ring) and the command (square)
function drawGrid(canvasId, values, maxId, symbol) {
  const { ctx, w, h } = fit($(canvasId));
  ctx.clearRect(0, 0, w, h);
  if (!config) return;
  const vs = config.v_values, ws = config.omega_values;
  const m = { l: 58, r: 10, t: 10, b: 34 };
  const pw = w - m.l - m.r, ph = h - m.t - m.b;
  if (pw <= 0 || ph <= 0) return; // not laid out yet (or too small to draw)
  const cw = pw / ws.length, ch = ph / vs.length;
  const col = (om) => ws.findIndex((x) => Math.abs(x - om) < 1e-6);
  const row = (v) => vs.findIndex((x) => Math.abs(x - v) < 1e-6);
  const cx = (j) => m.l + j * cw, cy = (i) => m.t + (vs.length - 1 - i) * ch;
  // infeasible background
  const pat = document.createElement("canvas");
  pat.width = pat.height = 6;
  const pc = pat.getContext("2d");
  pc.fillStyle = "#0b0f14"; pc.fillRect(0, 0, 6, 6);
  pc.strokeStyle = "#21262d"; pc.beginPath(); pc.moveTo(0, 6); pc.lineTo(6, 0); pc.stroke();
  ctx.fillStyle = ctx.createPattern(pat, "repeat");
  ctx.fillRect(m.l, m.t, pw, ph);
  const probs = values && values.length === config.actions.length ? values : null;
  const pmax = probs ? Math.max(...probs, 1e-12) : 1;
  config.actions.forEach(([v, om], k) => {
    const i = row(v), j = col(om);
    ctx.fillStyle = probs ? plasma(probs[k] / pmax) : "#21262d";
    ctx.fillRect(cx(j) + 0.5, cy(i) + 0.5, cw - 1, ch - 1);
  });
  $(maxId).textContent = probs ? `max ${symbol} = ${pmax.toFixed(3)}` : "max \u2014";
  // axes
  ctx.fillStyle = "#8b949e";
  ctx.font = "11px ui-monospace, DejaVu Sans Mono, monospace";
  ctx.textAlign = "center";
  ws.forEach((om, j) => {
    if (j % 4 === 0 || j === ws.length - 1) ctx.fillText(om.toFixed(1), cx(j) + cw / 2, h - m.b + 14);
  });
  ctx.fillText("\u03c9  (rad/s)", m.l + pw / 2, h - 4);
  ctx.textAlign = "right";
  vs.forEach((v, i) => {
    if (i % 2 === 0) ctx.fillText(v.toFixed(2), m.l - 6, cy(i) + ch / 2 + 4);
  });
  ctx.save();
  ctx.translate(12, m.t + ph / 2);
  ctx.rotate(-Math.PI / 2);
  ctx.textAlign = "center";
  ctx.fillText("v  (m/s)", 0, 0);
  ctx.restore();
  if (!state) return;
  // u_ref (ring) and the chosen action (square)
  const ur = state.u_ref, ch0 = state.chosen;
  if (ur && state.preference !== "none") {
    const i = nearest(vs, ur.v), j = nearest(ws, ur.omega);
    ctx.strokeStyle = "#ffffff"; ctx.lineWidth = 2;
    ctx.beginPath();
    ctx.arc(cx(j) + cw / 2, cy(i) + ch / 2, Math.min(cw, ch) * 0.42, 0, 2 * Math.PI);
    ctx.stroke();
  }
  if (ch0) {
    const i = nearest(vs, ch0.v), j = nearest(ws, ch0.omega);
    ctx.strokeStyle = "#ff7b72"; ctx.lineWidth = 2.5;
    ctx.strokeRect(cx(j) + 1, cy(i) + 1, cw - 2, ch - 2);
  }
}

function nearest(values, x) {
  let best = 0;
  values.forEach((v, i) => { if (Math.abs(v - x) < Math.abs(values[best] - x)) best = i; });
  return best;
}

// ---------------------------------------------------------------------- mini-map
function mapTransform(w, h) {
  const [x0, y0, x1, y1] = config.track.bounds;
  const pad = 14;
  const s = Math.min((w - 2 * pad) / (x1 - x0), (h - 2 * pad) / (y1 - y0));
  const ox = (w - s * (x1 - x0)) / 2, oy = (h - s * (y1 - y0)) / 2;
  return { s, X: (x) => ox + (x - x0) * s, Y: (y) => h - oy - (y - y0) * s };
}

function buildMapLayer(w, h) {
  const dpr = window.devicePixelRatio || 1;
  const layer = document.createElement("canvas");
  layer.width = Math.round(w * dpr); layer.height = Math.round(h * dpr);
  const ctx = layer.getContext("2d");
  ctx.setTransform(dpr, 0, 0, dpr, 0, 0);
  const T = mapTransform(w, h);
  ctx.fillStyle = "#0b0f14"; ctx.fillRect(0, 0, w, h);
  // road surface: a thick stroke along the yellow centre dashes' centres
  ctx.fillStyle = "#2a2f36";
  for (const mk of config.track.markings) {
    if (mk.color !== "white") continue;
    poly(ctx, T, mk.polygon); ctx.fill();
  }
  for (const mk of config.track.markings) {
    ctx.fillStyle = mk.color === "white" ? "#e6edf3" : "#e3b341";
    poly(ctx, T, mk.polygon); ctx.fill();
  }
  return { layer, w, h, dpr, T };
}

function poly(ctx, T, pts) {
  ctx.beginPath();
  pts.forEach(([x, y], i) => (i ? ctx.lineTo(T.X(x), T.Y(y)) : ctx.moveTo(T.X(x), T.Y(y))));
  ctx.closePath();
}

function interpolatedPose() {
  if (!state || !state.pose) return null;
  const a = state.pose, b = state.next_pose || state.pose;
  const dt = (config?.dt || 0.2) * 1000;
  const f = state.paused || !state.running ? 1 : Math.min(1, (performance.now() - stateAt) / dt);
  let dth = b.theta - a.theta;
  dth = Math.atan2(Math.sin(dth), Math.cos(dth));
  return { x: a.x + (b.x - a.x) * f, y: a.y + (b.y - a.y) * f, theta: a.theta + dth * f };
}

function drawMap() {
  const canvas = $("map");
  const { ctx, w, h } = fit(canvas);
  if (!config) return;
  if (!mapLayer || mapLayer.w !== w || mapLayer.h !== h) mapLayer = buildMapLayer(w, h);
  ctx.drawImage(mapLayer.layer, 0, 0, w, h);
  const T = mapLayer.T;
  // trail
  if (trail.length > 1) {
    ctx.strokeStyle = "#58a6ff99"; ctx.lineWidth = 2; ctx.beginPath();
    trail.forEach((p, i) => (i ? ctx.lineTo(T.X(p.x), T.Y(p.y)) : ctx.moveTo(T.X(p.x), T.Y(p.y))));
    ctx.stroke();
  }
  const r = Math.max(7, 0.09 * T.s);
  // the other robots (several on the road): their pose at the last step, selected one below
  for (const o of (state && state.robots) || []) {
    if (o.index === state.selected) continue;
    ctx.save();
    ctx.translate(T.X(o.pose.x), T.Y(o.pose.y));
    ctx.rotate(-o.pose.theta);
    ctx.fillStyle = o.collided ? "#d63031" : "#8b949e";
    ctx.strokeStyle = "#0d1117"; ctx.lineWidth = 1.5;
    ctx.beginPath();
    ctx.moveTo(r, 0); ctx.lineTo(-0.7 * r, 0.6 * r); ctx.lineTo(-0.4 * r, 0); ctx.lineTo(-0.7 * r, -0.6 * r);
    ctx.closePath(); ctx.fill(); ctx.stroke();
    ctx.fillStyle = "#e6edf3"; ctx.font = "10px ui-monospace, monospace"; ctx.rotate(o.pose.theta);
    ctx.fillText(String(o.index), -3, -r - 2);
    ctx.restore();
  }
  const p = interpolatedPose();
  if (!p) return;
  ctx.save();
  ctx.translate(T.X(p.x), T.Y(p.y));
  ctx.rotate(-p.theta);
  ctx.fillStyle = prefInfo(state.preference).color;
  ctx.strokeStyle = "#0d1117"; ctx.lineWidth = 1.5;
  ctx.beginPath();
  ctx.moveTo(r, 0); ctx.lineTo(-0.7 * r, 0.6 * r); ctx.lineTo(-0.4 * r, 0); ctx.lineTo(-0.7 * r, -0.6 * r);
  ctx.closePath(); ctx.fill(); ctx.stroke();
  ctx.restore();
}

// ---------------------------------------------------------------------- time plots
function drawPlot(canvasId, key, label, unit, scale) {
  const { ctx, w, h } = fit($(canvasId));
  ctx.clearRect(0, 0, w, h);
  const m = { l: 52, r: 10, t: 8, b: 22 };
  const pw = w - m.l - m.r, ph = h - m.t - m.b;
  const tNow = history.length ? history[history.length - 1].time : 0;
  const t1 = Math.max(HISTORY_S, tNow);
  const X = (t) => m.l + ((t - (t1 - HISTORY_S)) / HISTORY_S) * pw;
  const pts = history.filter((r) => r.time >= t1 - HISTORY_S && r[key] !== null);
  let lim = scale * 1.6;
  for (const r of pts) lim = Math.max(lim, Math.abs(r[key]) * 1.1);
  const Y = (v) => m.t + ph / 2 - (v / lim) * (ph / 2);
  // preference background bands: one rectangle per run of equal preference
  const dt = config?.dt || 0.2;
  let i0 = 0;
  for (let i = 1; i <= pts.length; i++) {
    if (i === pts.length || pts[i].preference !== pts[i0].preference || pts[i].time - pts[i - 1].time > 1.5 * dt) {
      ctx.fillStyle = hexA(prefInfo(pts[i0].preference).color, 0.17);
      const xa = Math.max(m.l, X(pts[i0].time)), xb = Math.min(m.l + pw, X(pts[i - 1].time + dt));
      ctx.fillRect(xa, m.t, Math.max(1, xb - xa), ph);
      i0 = i;
    }
  }
  // frame, zero line, +-scale guides
  ctx.strokeStyle = "#30363d"; ctx.lineWidth = 1;
  ctx.strokeRect(m.l + 0.5, m.t + 0.5, pw - 1, ph - 1);
  ctx.setLineDash([4, 4]);
  ctx.strokeStyle = "#8b949e66";
  for (const g of [scale, -scale]) { ctx.beginPath(); ctx.moveTo(m.l, Y(g)); ctx.lineTo(m.l + pw, Y(g)); ctx.stroke(); }
  ctx.setLineDash([]);
  ctx.strokeStyle = "#8b949e88";
  ctx.beginPath(); ctx.moveTo(m.l, Y(0)); ctx.lineTo(m.l + pw, Y(0)); ctx.stroke();
  // barrier ticks
  ctx.fillStyle = "#f85149";
  for (const r of pts) if (r.barrier) ctx.fillRect(X(r.time), m.t, Math.max(2, X(r.time + dt) - X(r.time)), 4);
  // the trace
  ctx.strokeStyle = "#e6edf3"; ctx.lineWidth = 1.6; ctx.beginPath();
  let prevEp = null;
  pts.forEach((r, i) => {
    const x = X(r.time), y = Y(r[key]);
    if (i === 0 || r.episode !== prevEp) ctx.moveTo(x, y); else ctx.lineTo(x, y);
    prevEp = r.episode;
  });
  ctx.stroke();
  // labels
  ctx.fillStyle = "#8b949e"; ctx.font = "11px ui-monospace, DejaVu Sans Mono, monospace";
  ctx.textAlign = "right";
  for (const g of [scale, 0, -scale]) {
    ctx.fillText(g.toFixed(unit === "m" ? 3 : 2), m.l - 6, Y(g) + 4);
  }
  ctx.textAlign = "left";
  ctx.fillStyle = "#c9d1d9"; ctx.font = "12px system-ui, DejaVu Sans, sans-serif";
  ctx.fillText(`${label} (${unit})`, m.l + 8, m.t + 16);
  ctx.fillStyle = "#8b949e"; ctx.font = "11px ui-monospace, DejaVu Sans Mono, monospace";
  ctx.textAlign = "center";
  for (let s = Math.ceil((t1 - HISTORY_S) / 10) * 10; s <= t1; s += 10) ctx.fillText(`${s}s`, X(s), h - 6);
}

// ---------------------------------------------------------------------- text panels
function setChip(id, text, cls) {
  const el = $(id);
  el.className = `chip ${cls || ""}`;
  el.querySelector("span").textContent = text;
}

function renderText() {
  if (!state) return;
  const info = prefInfo(state.preference);
  $("pref-value").textContent = info.label;
  $("pref-value").style.color = info.color;
  $("pref-big").style.borderTopColor = info.color;
  $("pref-big").dataset.pref = state.preference;
  const reason = state.safe ? `safe mode (${state.reason})`
    : state.operator_mode === "shared" ? `pooled: ${(state.operators || []).length} operator${(state.operators || []).length === 1 ? "" : "s"}`
    : `driver ${state.driver || ""}`;
  $("pref-reason").textContent = reason;
  $("cam-pref").textContent = `${info.glyph}  ${info.label}`;
  $("cam-pref").style.borderLeftColor = info.color;
  $("chosen-v").textContent = fmt(state.chosen?.v, 3, "m/s");
  $("chosen-w").textContent = fmt(state.chosen?.omega, 2, "rad/s");
  $("uref").textContent = state.preference === "none" ? "uniform q(u)" : `(${fmt(state.u_ref?.v, 2)}, ${fmt(state.u_ref?.omega, 2)})`;
  const flag = $("barrier-flag");
  flag.textContent = state.barrier ? "ACTIVE" : "off";
  flag.classList.toggle("on", !!state.barrier);
  $("cam-barrier").hidden = !state.barrier;
  $("cam-paused").hidden = !state.paused;
  $("val-d").textContent = fmt(state.d, 4, "m");
  $("val-phi").textContent = fmt(state.phi, 3, "rad");
  $("step").textContent = `step ${state.step ?? "\u2014"} \u00b7 ep ${state.episode ?? 0}`;
  $("chip-clock").textContent = `t = ${fmt(state.time, 1)} s`;
  $("chip-fps").textContent = `camera ${fmt(state.camera_fps, 1)} fps`;
  if (state.fault) setChip("chip-run", `fault: ${state.fault}`, "bad");
  else if (!state.running) setChip("chip-run", "run ended \u2014 robot stopped", "bad");
  else if (state.paused) setChip("chip-run", "paused", "warn");
  else setChip("chip-run", "running", "ok");
  const nops = (state.operators || []).length;
  if (state.safe) setChip("chip-driver", `no driver \u2014 ${state.reason}`, "warn");
  else if ((state.veto || []).length) setChip("chip-driver", `Stop veto by ${state.veto.join(", ")}`, "bad");
  else if (state.operator_mode === "shared") setChip("chip-driver", `${nops} operator${nops === 1 ? "" : "s"} pooled`, "ok");
  else setChip("chip-driver", `driver ${state.driver}`, "ok");
  renderOperators();
  renderRobots();
  const pause = $("btn-pause");
  pause.firstChild.textContent = state.paused ? "Resume" : "Pause";
  pause.classList.toggle("active", !!state.paused);
  document.querySelectorAll(".pref-btn").forEach((b) => b.classList.toggle("active", b.dataset.pref === state.preference));
}

function renderRobots() {
  const box = $("robot-select");
  const n = state.n_robots || 1;
  box.hidden = n < 2;
  if (n < 2) return;
  if (box.children.length !== n) {
    box.replaceChildren();
    for (let i = 0; i < n; i++) {
      const b = document.createElement("button");
      b.textContent = `robot ${i}`;
      b.dataset.robot = String(i);
      b.addEventListener("click", () => { trail = []; history = []; robotLink && robotLink.send({ type: "select", robot: i }); });
      box.appendChild(b);
    }
  }
  [...box.children].forEach((b, i) => b.classList.toggle("active", i === state.selected));
}

function renderOperators() {
  const ops = state.operators || [];
  const veto = new Set(state.veto || []);
  const body = $("operators-body");
  body.replaceChildren();
  if (!ops.length) {
    const tr = document.createElement("tr");
    tr.innerHTML = `<td colspan="6" class="muted">nobody \u2014 ${state.safe ? "safe mode" : "agent alone"}</td>`;
    body.appendChild(tr);
  }
  for (const o of ops) {
    const tr = document.createElement("tr");
    tr.dataset.operator = o.name;
    if (veto.has(o.name)) tr.className = "veto";
    const info = prefInfo(o.preference);
    const cells = [o.name, `${info.glyph} ${info.label}${veto.has(o.name) ? " (veto)" : ""}`,
      fmt(o.sigma_v, 3), fmt(o.sigma_omega, 2), null, `${fmt(o.age_s, 1)} s ago`];
    cells.forEach((text, k) => {
      const td = document.createElement("td");
      if (k === 4) {
        const bar = document.createElement("span");
        bar.className = "wbar";
        bar.style.width = `${Math.round(60 * (o.weight || 0))}px`;
        td.append(bar, document.createTextNode(fmt(o.weight, 2)));
      } else td.textContent = text;
      if (k === 1) td.style.color = info.color;
      tr.appendChild(td);
    });
    body.appendChild(tr);
  }
  const mode = state.operator_mode || "single";
  $("operators-info").textContent = mode === "shared"
    ? `shared \u00b7 ${state.pooling || "geometric"} pooling \u00b7 trust ${state.trust || "fixed"}`
    : `single driver \u00b7 trust ${state.trust || "fixed"}`;
}

function toast(text) {
  const el = $("toast");
  el.textContent = text;
  clearTimeout(toast.timer);
  toast.timer = setTimeout(() => { el.textContent = ""; }, 4000);
}

// ---------------------------------------------------------------------- wiring
function onState(s) {
  state = s;
  stateAt = performance.now();
  const last = history[history.length - 1];
  if (s.d !== null && s.d !== undefined && (!last || s.step !== last.step)) {
    if (last && s.step < last.step) history = [];
    history.push({ step: s.step, time: s.time, d: s.d, phi: s.phi, preference: s.preference, barrier: s.barrier, episode: s.episode });
    const cut = s.time - HISTORY_S - 1;
    while (history.length && history[0].time < cut) history.shift();
    trail.push(s.pose);
    if (trail.length > 150) trail.shift();
    if (trail.length > 1) {
      const a = trail[trail.length - 2], b = trail[trail.length - 1];
      if (Math.hypot(a.x - b.x, a.y - b.y) > 0.3) trail = [b]; // a reset
    }
  }
  renderText();
  drawPolicy();
  drawPlot("plot-d", "d", "d", "m", config?.rover?.d_scale || 0.105);
  drawPlot("plot-phi", "phi", "\u03c6", "rad", config?.rover?.phi_scale || 0.4);
}

function onHistory(items) {
  history = items.map((r) => ({ ...r }));
}

async function main() {
  const res = await fetch("/api/config");
  config = await res.json();
  $("map-info").textContent = `${config.track.name} \u00b7 lane ${config.track.lane_width} m`;
  if (!config.log_available) $("link-log").hidden = true;
  const legend = $("pref-legend");
  for (const [k, v] of Object.entries(PREFS)) {
    const s = document.createElement("span");
    s.innerHTML = `<i class="sw" style="background:${v.color}"></i>${v.label}`;
    legend.appendChild(s);
  }
  const link = robotLink = new RobotLink({
    onState, onHistory,
    onStatus: (text, ok) => setChip("chip-link", text, ok ? "ok" : "bad"),
    onAck: (msg) => { if (!msg.ok && msg.error) toast(msg.error); },
  });
  if (config.token_required) {
    $("token-box").hidden = false;
    $("token-input").value = link.token;
    $("token-input").addEventListener("change", (e) => link.setToken(e.target.value.trim()));
    $("link-headset").href = "/headset";
  }
  document.querySelectorAll(".pref-btn").forEach((b) => {
    b.addEventListener("click", () => link.prefer(b.dataset.pref));
  });
  const togglePause = () => link.pause(!(state && state.paused));
  const reset = () => { trail = []; link.reset(); };
  $("btn-pause").addEventListener("click", togglePause);
  $("btn-reset").addEventListener("click", reset);
  bindKeys(link, { onPause: togglePause, onReset: reset });
  const img = $("camera");
  img.addEventListener("error", () => { setTimeout(() => { img.src = `/stream.mjpg?r=${Date.now()}`; }, 1000); });
  window.addEventListener("resize", () => { mapLayer = null; if (state) onState(state); });
  const frame = () => { drawMap(); requestAnimationFrame(frame); };
  requestAnimationFrame(frame);
  drawPolicy();
  drawPlot("plot-d", "d", "d", "m", 0.105);
  drawPlot("plot-phi", "phi", "\u03c6", "rad", 0.4);
}

main();
