// What the whole dashboard shares: the one `state` object (what the server last said, what
// the operator is doing) and small helpers ($ for an element by id, deg, fix). Imports
// nothing, so every other module can import it.

export const $ = (id) => document.getElementById(id);
// A token in the page's address (/?token=...) is passed on: to watch from another machine
// and to take control.
export const TOKEN = new URLSearchParams(location.search).get("token");
export const deg = (r) => (r * 180) / Math.PI;
// Fixed decimals without a "-0.00".
export const fix = (x, n = 2) => {
  const s = x.toFixed(n);
  return Number(s) === 0 ? (0).toFixed(n) : s;
};

// The terrain's name when a real robot has no terrain file (the server's
// config::LIVE_ONLY_TERRAIN): the world is the live map alone, which follows the robot.
export const LIVE_ONLY = "live map only";

export const state = {
  ws: null,
  slip: [], // [time, alpha[3], beta[3]] from `adrc` messages
  connected: false,
  retryMs: 500,
  hello: null,
  terrainName: null,
  robot: null,
  youControl: false,
  controller: null,
  estop: false,
  lastTelemetryAt: 0,
  telemetry: null,
  seq: 0,
  keys: new Set(),
  lastDriveAt: 0,
  // seq -> send time, to measure how long a command takes to show up as in force.
  sentAt: new Map(),
  echoMs: null,
  pad: null,
  padRumbleAt: 0,
  // The browser gamepad's X was down at the last look (a mark per press).
  padMarkHeld: false,
  lastZeroAt: 0,
  // Inputs ("keys", "stick", "pad") whose commands do not count until they are back at
  // rest (after an e-stop, a reset, taking control, Space, a lost pointer or focus).
  heldOff: new Set(),
  released: false, // in control, and a held-off input is not at rest: said in the banner
  verdictWithdrawn: false, // the Prediction card says "no current prediction" (alerts.js)
  recording: null, // the server's `recording` status
  replay: null, // hello.replay when this server replays a recording
  replayStatus: null,
  seeking: false,
  // The robot's own frames, when its link sends them: {img, at (page clock), age_ms}.
  camera: null,
};
