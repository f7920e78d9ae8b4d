// fepilot headset view: full-screen camera with the preference overlaid; big touch buttons.
import { RobotLink, bindKeys, fmt, prefInfo } from "/static/common.js";

const $ = (id) => document.getElementById(id);
let state = null;

function badge(id, text, cls) {
  const el = $(id);
  el.textContent = text;
  el.className = `badge ${cls}`;
}

function onState(s) {
  state = s;
  const info = prefInfo(s.preference);
  $("pref-glyph").textContent = info.glyph;
  $("pref-label").textContent = info.label;
  $("pref").style.borderLeftColor = info.color;
  $("pref").dataset.pref = s.preference;
  $("cmd").textContent = `v ${fmt(s.chosen?.v, 2)} \u00b7 \u03c9 ${fmt(s.chosen?.omega, 2)}`;
  $("barrier").hidden = !s.barrier;
  $("safe").hidden = !s.safe;
  $("safe").textContent = s.safe ? `NO DRIVER \u2014 ${String(s.reason).toUpperCase()}` : "";
  $("paused").hidden = !s.paused;
  if (!s.running) badge("link", "RUN ENDED", "bad");
  document.querySelectorAll(".big").forEach((b) => b.classList.toggle("active", b.dataset.pref === s.preference));
}

function notice(text) {
  $("notice").textContent = text;
  clearTimeout(notice.t);
  notice.t = setTimeout(() => { $("notice").textContent = ""; }, 4000);
}

const link = new RobotLink({
  onState,
  onStatus: (text, ok) => badge("link", ok ? "LIVE" : "OFFLINE", ok ? "ok" : "bad"),
  onAck: (m) => { if (!m.ok && m.error) notice(m.error); },
});
document.querySelectorAll(".big").forEach((b) => b.addEventListener("click", () => link.prefer(b.dataset.pref)));
bindKeys(link, { onPause: () => link.pause(!(state && state.paused)), onReset: () => link.reset() });
$("btn-full").addEventListener("click", () => {
  if (document.fullscreenElement) document.exitFullscreen();
  else document.documentElement.requestFullscreen?.().catch(() => notice("full screen refused by the browser"));
});
const img = $("camera");
img.addEventListener("error", () => setTimeout(() => { img.src = `/stream.mjpg?r=${Date.now()}`; }, 1000));
