// The one websocket to the server: connecting and reconnecting by itself (backing off from
// 0.5 s to 5 s), sending, the page's token passed on from its address, and the watchdog
// that drops a server gone silent. Messages go to the handler given to connect().

import { state, TOKEN } from "./state.js";
import { setPill, updateControl } from "./status.js";

export { TOKEN };

// Where each parsed message goes (app.js's dispatch).
let handle = () => {};

function wsUrl() {
  const proto = location.protocol === "https:" ? "wss" : "ws";
  return `${proto}://${location.host}/ws${TOKEN ? `?token=${encodeURIComponent(TOKEN)}` : ""}`;
}

// Connects now with `onMessage` for every message, and again after each close.
export function connect(onMessage) {
  handle = onMessage;
  openSocket();
}

function openSocket() {
  setPill("ws-state", "connecting", "server: connecting");
  const ws = new WebSocket(wsUrl());
  state.ws = ws;
  ws.onopen = () => {
    state.connected = true;
    state.lastMsgAt = performance.now();
    state.retryMs = 500;
    setPill("ws-state", "ok", "server: connected");
  };
  ws.onmessage = (ev) => {
    state.lastMsgAt = performance.now();
    let msg;
    try {
      msg = JSON.parse(ev.data);
    } catch {
      return;
    }
    handle(msg);
  };
  ws.onclose = () => {
    state.connected = false;
    state.youControl = false;
    state.ws = null;
    // A latency measured on a link that is gone is no figure.
    state.echoMs = null;
    const s = (state.retryMs / 1000).toFixed(1);
    setPill("ws-state", "down", `server: offline, retrying in ${s} s`);
    setTimeout(openSocket, state.retryMs);
    state.retryMs = Math.min(5000, state.retryMs * 2);
    updateControl();
  };
}

export function send(obj) {
  if (state.ws && state.ws.readyState === WebSocket.OPEN) state.ws.send(JSON.stringify(obj));
}

// The server sends telemetry 30 times a second: a second and a half of silence is a dead
// server or network even when the socket has not closed (a hung machine, a half-open
// link). Drop it: the page then says so instead of showing old data as live.
export function watchServer() {
  setInterval(() => {
    if (state.ws && state.connected && !state.replay && performance.now() - (state.lastMsgAt || 0) > 1500) {
      state.ws.close();
    }
  }, 250);
}
