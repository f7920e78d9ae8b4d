// fepilot console: what the desktop page and the headset view share.
// A WebSocket link to the robot side (state pushes in, preferences out, with a keep-alive),
// the operator token, preference names and colours, and the keyboard map. No dependencies.

export const PREFS = {
  F: { label: "Forward", color: "#3fb950", glyph: "\u2191" },
  L: { label: "Left", color: "#58a6ff", glyph: "\u2190" },
  R: { label: "Right", color: "#d29922", glyph: "\u2192" },
  S: { label: "Stop", color: "#f85149", glyph: "\u25A0" },
  none: { label: "Agent", color: "#8b949e", glyph: "\u2205" },
};

export function prefInfo(p) {
  return PREFS[p] || PREFS.none;
}

// Keys -> actions. Arrows and WASD; the authors' letters F/L/R as well; space = Stop.
export const KEYMAP = {
  ArrowUp: "F", KeyW: "F", KeyF: "F",
  ArrowLeft: "L", KeyA: "L", KeyL: "L",
  ArrowRight: "R", KeyD: "R", KeyR: "R",
  ArrowDown: "S", KeyS: "S", Space: "S",
  KeyP: "pause", Home: "reset",
};

export function readToken() {
  const params = new URLSearchParams(window.location.search);
  const fromUrl = params.get("token");
  if (fromUrl) {
    sessionStorage.setItem("fepilot-token", fromUrl);
    return fromUrl;
  }
  return sessionStorage.getItem("fepilot-token") || "";
}

export function fmt(x, digits = 3, unit = "") {
  if (x === null || x === undefined || Number.isNaN(x)) return "\u2014";
  const s = Number(x).toFixed(digits);
  return unit ? `${s}\u2009${unit}` : s;
}

// The link to /ws. Calls onState(state), onHistory(items), onAck(reply), onStatus(text, ok).
export class RobotLink {
  constructor(handlers) {
    this.h = handlers;
    this.ws = null;
    this.held = null; // the preference this page drives with (resent as keep-alive)
    this.token = readToken();
    this.refused = false;
    this.retry = 500;
    this.keepAliveMs = 250; // well inside the robot's 1 s silence timeout
    this.connect();
    setInterval(() => this.keepAlive(), this.keepAliveMs);
  }

  url() {
    const proto = window.location.protocol === "https:" ? "wss:" : "ws:";
    return `${proto}//${window.location.host}/ws`;
  }

  connect() {
    const ws = new WebSocket(this.url());
    this.ws = ws;
    ws.onopen = () => {
      this.retry = 500;
      this.h.onStatus?.("connected", true);
    };
    ws.onmessage = (ev) => {
      let msg;
      try {
        msg = JSON.parse(ev.data);
      } catch {
        return;
      }
      if (msg.type === "state") this.h.onState?.(msg);
      else if (msg.type === "history") this.h.onHistory?.(msg.items || []);
      else if (msg.type === "hello") this.h.onHello?.(msg);
      else if (msg.type === "ack") this.onAck(msg);
    };
    ws.onclose = () => {
      this.h.onStatus?.("disconnected \u2014 retrying", false);
      this.held = null;
      setTimeout(() => this.connect(), this.retry);
      this.retry = Math.min(this.retry * 2, 5000);
    };
    ws.onerror = () => {};
  }

  onAck(msg) {
    if (!msg.ok && msg.status === 409) {
      this.refused = true;
      this.held = null;
    } else if (!msg.ok && msg.status === 403) {
      this.held = null;
    } else if (msg.ok && msg.preference) {
      this.refused = false;
    }
    this.h.onAck?.(msg);
  }

  send(obj) {
    if (!this.ws || this.ws.readyState !== WebSocket.OPEN) return false;
    this.ws.send(JSON.stringify({ ...obj, token: this.token || undefined }));
    return true;
  }

  prefer(p) {
    this.held = p;
    this.refused = false;
    return this.send({ type: "preference", preference: p });
  }

  keepAlive() {
    if (this.held && !this.refused) this.send({ type: "preference", preference: this.held });
  }

  release() {
    this.held = null;
    this.send({ type: "release" });
  }

  pause(paused) {
    return this.send({ type: "pause", paused });
  }

  reset() {
    return this.send({ type: "reset" });
  }

  setToken(t) {
    this.token = t;
    sessionStorage.setItem("fepilot-token", t);
  }
}

// Route keyboard shortcuts to the link; ignores typing in inputs.
export function bindKeys(link, { onPause, onReset, onKey } = {}) {
  window.addEventListener("keydown", (ev) => {
    if (ev.target instanceof HTMLInputElement || ev.ctrlKey || ev.metaKey || ev.altKey) return;
    const action = KEYMAP[ev.code];
    if (!action) return;
    ev.preventDefault();
    if (ev.repeat) return;
    if (action === "pause") onPause?.();
    else if (action === "reset") onReset?.();
    else {
      link.prefer(action);
      onKey?.(action);
    }
  });
}
