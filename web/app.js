// The dashboard: one websocket to the server (reconnecting by itself), the map, the
// panels, and driving by keyboard or on-screen joystick. Commands go out at 20 Hz only
// while this dashboard is in control and the operator is driving; when they stop, the
// server's deadman stops the robot.

import { TerrainMap, MATERIAL_COLOURS, terrainColour, inside } from "./map.js";
import { Joystick } from "./joystick.js";
import { CameraView } from "./camera.js";

const $ = (id) => document.getElementById(id);
const deg = (r) => (r * 180) / Math.PI;
// Fixed decimals without a "-0.00".
const fix = (x, n = 2) => {
  const s = x.toFixed(n);
  return Number(s) === 0 ? (0).toFixed(n) : s;
};

const state = {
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
  lastZeroAt: 0,
  recording: null, // the server's `recording` status
  replay: null, // hello.replay when this server replays a recording
  replayStatus: null,
  seeking: false,
};

const map = new TerrainMap($("map"));
// For scripts and the browser tests: where a world point is on screen, what the page knows.
window.tracksight = { map, state };
const joystick = new Joystick($("joystick"), $("knob"));
const camera = new CameraView($("camera-view"));
// The robot's own frames, when its link sends them: {img, at (page clock), age_ms}.
state.camera = null;

// ---- connection ----------------------------------------------------------------------

// A token in the page's address (/?token=...) is passed on: to watch from another machine
// and to take control.
const TOKEN = new URLSearchParams(location.search).get("token");

function wsUrl() {
  const proto = location.protocol === "https:" ? "wss" : "ws";
  return `${proto}://${location.host}/ws${TOKEN ? `?token=${encodeURIComponent(TOKEN)}` : ""}`;
}

function connect() {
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
    const s = (state.retryMs / 1000).toFixed(1);
    setPill("ws-state", "down", `server: offline, retrying in ${s} s`);
    setTimeout(connect, state.retryMs);
    state.retryMs = Math.min(5000, state.retryMs * 2);
    updateControl();
  };
}

function send(obj) {
  if (state.ws && state.ws.readyState === WebSocket.OPEN) state.ws.send(JSON.stringify(obj));
}

// The server sends telemetry 30 times a second: a second and a half of silence is a dead
// server or network even when the socket has not closed (a hung machine, a half-open
// link). Drop it: the page then says so instead of showing old data as live.
setInterval(() => {
  if (state.ws && state.connected && !state.replay && performance.now() - (state.lastMsgAt || 0) > 1500) {
    state.ws.close();
  }
}, 250);

const UNREACHABLE =
  "Server unreachable: nothing this page shows is current and no command reaches the robot. The robot stops by its own watchdog within 500 ms of its last command.";

// The e-stop, from the button or Esc wherever the focus is. Without a server it cannot be
// sent: say so and what that means, never fail silently.
function estop() {
  if (!(state.ws && state.ws.readyState === WebSocket.OPEN)) {
    hint(UNREACHABLE, true);
    banner(UNREACHABLE);
    return;
  }
  send({ type: "estop" });
}

async function loadTerrain(name) {
  const r = await fetch(`/api/terrain${TOKEN ? `?token=${encodeURIComponent(TOKEN)}` : ""}`);
  if (!r.ok) throw new Error(`GET /api/terrain: ${r.status}`);
  const t = await r.json();
  state.terrainName = name;
  map.resize();
  map.setTerrain(t);
  camera.setTerrain(t);
  renderLegend(t);
  state.terrain = t;
}

function handle(msg) {
  switch (msg.type) {
    case "hello":
      // A new session (a restarted server, a respawned robot): the trail breaks at the
      // first pose rather than drawing a line from the old one.
      state.poseJumps = undefined;
      state.breakTrail = true;
      state.hello = msg;
      state.robot = msg.robot;
      map.setRobot(msg.robot);
      $("title").textContent = `${msg.robot.name} on ${msg.terrain.name} · ${msg.server}`;
      $("att-limit").textContent = `safety limits: roll ±${deg(msg.robot.limits.max_roll_rad).toFixed(0)}°, pitch ±${deg(msg.robot.limits.max_pitch_rad).toFixed(0)}° (pitch > 0 is nose down)`;
      $("speed").max = msg.robot.limits.max_linear_mps;
      if (state.terrainName !== msg.terrain.name) loadTerrain(msg.terrain.name).catch((e) => banner(String(e)));
      state.replay = msg.replay || null;
      if (msg.recording) updateRecording(msg.recording);
      setupReplay();
      break;
    case "recording":
      updateRecording(msg);
      break;
    case "replay":
      updateReplay(msg);
      break;
    case "telemetry":
      // Round trip of a command to the robot: sent here, applied by the robot, reported in
      // its measurements (includes the robot's 50 Hz reporting and the 30 Hz telemetry).
      if (state.sentAt.has(msg.robot_cmd_seq)) {
        state.echoMs = performance.now() - state.sentAt.get(msg.robot_cmd_seq);
        for (const k of state.sentAt.keys()) if (k <= msg.robot_cmd_seq) state.sentAt.delete(k);
      }
      state.telemetry = msg;
      state.lastTelemetryAt = performance.now();
      state.youControl = msg.you_control;
      state.controller = msg.controller;
      state.estop = msg.estop;
      {
        // A jump in the reported pose (an odometry reset, a restarted driver) breaks the
        // trail there instead of drawing a line across the map, and is said for 10 s.
        const jumped = state.poseJumps !== undefined && msg.pose_jumps > state.poseJumps;
        state.poseJumps = msg.pose_jumps;
        if (jumped && msg.pose_jump) state.jumpNotice = { text: msg.pose_jump.reason, until: performance.now() + 10000 };
        map.setPose(msg.pose, jumped || state.breakTrail);
        state.breakTrail = false;
        // Commanded but not moving: since when (for the danger banner).
        const commanded = Math.abs(msg.cmd.v) > 0.05 || Math.abs(msg.cmd.w) > 0.1;
        const moving = Math.abs(msg.twist.v) > 0.02 || Math.abs(msg.twist.w) > 0.05;
        if (!commanded || moving) state.stalledSince = null;
        else if (state.stalledSince == null) state.stalledSince = performance.now();
      }
      updatePanels(msg);
      break;
    case "prediction":
      state.prediction = msg;
      state.predictionAt = performance.now();
      updatePrediction();
      break;
    case "alert":
      state.alert = msg;
      updateAlert();
      break;
    case "adrc":
      state.slip.push([performance.now(), msg.alpha, msg.beta]);
      if (state.slip.length > 300) state.slip.shift();
      if (document.activeElement !== $("adrc")) $("adrc").checked = msg.enabled;
      $("slip-tag").textContent = msg.enabled ? "ADRC on" : "EKF";
      $("slip-values").textContent =
        `α ${msg.alpha.map((a) => a.toFixed(2)).join(" ")}  β ${msg.beta.map((b) => b.toFixed(3)).join(" ")}`;
      drawSlip();
      break;
    case "terrain_class":
      state.terrainClass = msg;
      map.setTerrainLabel(msg.label);
      updateTerrain(msg);
      break;
    case "plan":
      state.plan = msg;
      map.setPlan(msg);
      $("plan-tag").textContent = msg.status.replace("_", " ");
      $("plan-tag").dataset.status = msg.status;
      if (msg.status !== "idle") $("plan-status").textContent = msg.message;
      break;
    case "control":
      state.youControl = msg.you;
      state.controller = msg.controller;
      state.estop = msg.estop;
      // Control changed hands without anyone asking (a controller that stopped answering).
      if (msg.reason && msg.controller === null) hint(msg.reason, true);
      updateControl();
      break;
    case "error":
      hint(`${msg.code}: ${msg.message}`, true);
      break;
    case "camera":
      fetchFrame(msg);
      break;
  }
}

// ---- predictions and alerts ----------------------------------------------------------

// A prediction is current while it is fresh and for the command still in force.
function predictionStale() {
  const p = state.prediction, t = state.telemetry;
  if (!p || !t || !p.cmd) return true;
  // In a replay the recording decides what is current, not this page's clock.
  if (!state.replay && performance.now() - state.predictionAt > 600) return true;
  const judged = t.cmd_operator || t.cmd;
  return Math.abs(p.cmd.v - judged.v) > 1e-6 || Math.abs(p.cmd.w - judged.w) > 1e-6;
}

function updatePrediction() {
  const p = state.prediction;
  map.setPrediction(p, predictionStale());
  const el = $("pred-verdict");
  if (!p || p.verdict === "unknown") {
    el.textContent = p && p.trajectory && p.trajectory.length ? "unknown (over budget)" : "no prediction";
    el.dataset.verdict = "unknown";
  } else {
    el.textContent = p.verdict === "ok" ? `safe for ${p.horizon_s.toFixed(0)} s` : `${p.failure.kind.replace("_", " ")} in ${p.failure.t.toFixed(1)} s`;
    el.dataset.verdict = p.verdict === "ok" ? "ok" : "fail";
  }
  $("pred-ms").textContent = p && p.compute_ms != null ? `${p.compute_ms.toFixed(1)} ms` : "—";
  const ms = (x) => (x < 10 ? x.toFixed(1) : Math.round(x).toString());
  $("pred-lead").textContent = p && p.lead_s > 0 ? `from where the robot will be in ${ms(p.lead_s * 1000)} ms (link delay ${ms(p.delay_ms)} ms each way)` : "";

  const s = p && p.suggestion;
  $("pred-suggestion").textContent = s ? `safer: v ${fix(s.cmd.v)} m/s, ω ${fix(s.cmd.w)} rad/s` : "";
}

const KIND_TEXT = { tipover: "TIP-OVER", collision: "COLLISION", stuck: "STUCK", off_map: "OFF MAP" };

function updateAlert() {
  const a = state.alert;
  const wrap = $("map-wrap");
  const level = a && a.kind && a.kind !== "unknown" && !predictionStale() ? a.level : 0;
  wrap.style.setProperty("--alert", level.toFixed(2));
  wrap.dataset.alert = level >= 0.6 ? "high" : level > 0 ? "low" : "none";
  const box = $("alert");
  if (level > 0) {
    box.hidden = false;
    const s = state.prediction && state.prediction.suggestion;
    const op = state.telemetry.cmd_operator || state.telemetry.cmd;
    const hintText = s ? ` · safer: ${s.cmd.w > op.w + 0.05 ? "steer left" : s.cmd.w < op.w - 0.05 ? "steer right" : s.cmd.v <= 0 ? "stop or back off" : "slow down"}` : "";
    box.innerHTML = `<b>${KIND_TEXT[a.kind] || a.kind}</b> predicted in ${a.time_to_failure.toFixed(1)} s${hintText}<i style="width:${Math.round(level * 100)}%"></i>`;
  } else {
    box.hidden = true;
  }
  sound.level = $("sound").checked ? level : 0;
  rumbleBrowserPad(level);
}

// Parking-sensor style beeps: faster as the failure comes closer. Off until asked for.
const sound = {
  level: 0,
  ctx: null,
  next: 0,
  tick() {
    if (this.level <= 0) return;
    const now = performance.now();
    if (now < this.next) return;
    this.ctx = this.ctx || new (window.AudioContext || window.webkitAudioContext)();
    const o = this.ctx.createOscillator(), g = this.ctx.createGain();
    o.frequency.value = 660 + 440 * this.level;
    g.gain.setValueAtTime(0.0001, this.ctx.currentTime);
    g.gain.exponentialRampToValueAtTime(0.12, this.ctx.currentTime + 0.01);
    g.gain.exponentialRampToValueAtTime(0.0001, this.ctx.currentTime + 0.09);
    o.connect(g).connect(this.ctx.destination);
    o.start();
    o.stop(this.ctx.currentTime + 0.1);
    this.next = now + 700 - 560 * this.level;
  },
};

// ---- panels --------------------------------------------------------------------------

function setPill(id, s, text) {
  const el = $(id);
  el.dataset.state = s;
  el.textContent = text;
}

function bar(id, value, max) {
  const f = Math.max(-1, Math.min(1, value / max));
  const el = $(id);
  el.style.left = f >= 0 ? "50%" : `${50 + f * 50}%`;
  el.style.width = `${Math.abs(f) * 50}%`;
}

function updatePanels(t) {
  const lim = state.robot ? state.robot.limits : { max_linear_mps: 1, max_angular_rps: 1, max_roll_rad: 0.6, max_pitch_rad: 0.6 };
  $("cmd-v").textContent = `${fix(t.cmd.v)} m/s`;
  $("cmd-w").textContent = `${fix(t.cmd.w)} rad/s`;
  bar("cmd-v-bar", t.cmd.v, lim.max_linear_mps);
  bar("cmd-w-bar", t.cmd.w, lim.max_angular_rps);
  const src = $("cmd-source");
  src.textContent = { idle: "idle", operator: "operator", assist: "assisted", auto: "auto (plan)", deadman: "deadman stop", estop: "e-stop", link_lost: "link lost", unsupervised: "operator not answering: stopped" }[t.cmd_source] || t.cmd_source;
  if (document.activeElement !== $("assist")) $("assist").checked = t.mode === "assist";
  src.dataset.source = t.cmd_source;
  $("meas-v").textContent = `${fix(t.twist.v)} m/s`;
  $("meas-w").textContent = `${fix(t.twist.w)} rad/s`;
  bar("meas-v-bar", t.twist.v, lim.max_linear_mps);
  bar("meas-w-bar", t.twist.w, lim.max_angular_rps);
  $("tracks").textContent = `tracks L ${fix(t.track_mps[0])} · R ${fix(t.track_mps[1])} m/s`;
  $("roll").textContent = `${fix(deg(t.pose.roll), 1)}°`;
  $("pitch").textContent = `${fix(deg(t.pose.pitch), 1)}°`;
  $("pose-x").textContent = `${fix(t.pose.x)} m`;
  $("pose-y").textContent = `${fix(t.pose.y)} m`;
  $("pose-z").textContent = `${fix(t.pose.z)} m`;
  $("pose-yaw").textContent = `${fix(deg(t.pose.yaw), 1)}°`;
  const g = t.gamepad;
  $("station-pad").textContent = g && g.connected
    ? `station gamepad: ${g.name || "connected"}${g.battery ? ` (${g.battery})` : ""}${g.in_control ? " · in control" : ""}`
    : "station gamepad: none";
  if (state.terrain) $("material").textContent = `ground: ${materialAt(state.terrain, t.pose.x, t.pose.y)}`;
  drawAttitude(t.pose.roll, t.pose.pitch, lim);
  const link = t.link;
  if (state.replay) setPill("link-state", "replay", `replay · robot was ${link === "ok" ? "live" : link}`);
  else if (t.link_error && link !== "lost") setPill("link-state", "lost", "robot: link error");
  else setPill("link-state", link === "ok" ? "ok" : link === "lost" ? "lost" : "stale", `robot: ${link === "ok" ? "live" : link}`);
  updateControl();
}

function materialAt(t, x, y) {
  for (let k = t.regions.length - 1; k >= 0; k--) {
    const r = t.regions[k];
    if (inside(r.polygon, x, y)) return `${r.material} (μ ${r.friction})`;
  }
  return `default (μ ${t.friction})`;
}

function drawAttitude(roll, pitch, lim) {
  const c = $("attitude");
  const g = c.getContext("2d");
  const w = c.width, h = c.height, r = w / 2 - 4;
  g.clearRect(0, 0, w, h);
  g.save();
  g.translate(w / 2, h / 2);
  g.beginPath();
  g.arc(0, 0, r, 0, Math.PI * 2);
  g.clip();
  // Horizon: sky above, ground below; pitch moves it, roll turns it. Nose-down pitch
  // (REP 103 positive) shows more sky.
  const frac = Math.max(-1, Math.min(1, pitch / lim.max_pitch_rad));
  g.rotate(-roll);
  g.fillStyle = "#23435f";
  g.fillRect(-w, -h, 2 * w, 2 * h);
  g.fillStyle = "#5b4a33";
  g.fillRect(-w, frac * r, 2 * w, 2 * h);
  g.strokeStyle = "#e3e8ee";
  g.lineWidth = 1.5;
  g.beginPath();
  g.moveTo(-r, frac * r);
  g.lineTo(r, frac * r);
  g.stroke();
  g.restore();
  // Fixed robot symbol, coloured by how close to the limits it is.
  const worst = Math.max(Math.abs(roll) / lim.max_roll_rad, Math.abs(pitch) / lim.max_pitch_rad);
  const col = worst > 0.8 ? "#ff5252" : worst > 0.5 ? "#f2b63c" : "#3ecf6e";
  g.strokeStyle = col;
  g.lineWidth = 3;
  g.beginPath();
  g.moveTo(w / 2 - 30, h / 2);
  g.lineTo(w / 2 - 10, h / 2);
  g.moveTo(w / 2 + 10, h / 2);
  g.lineTo(w / 2 + 30, h / 2);
  g.stroke();
  g.beginPath();
  g.arc(w / 2, h / 2, r, 0, Math.PI * 2);
  g.strokeStyle = col;
  g.lineWidth = 2;
  g.stroke();
}

function updateControl() {
  const st = $("control-status");
  const take = $("take-control"), rel = $("release-control");
  if (!state.connected) {
    st.textContent = "Offline: waiting for the server";
    st.dataset.role = "viewer";
  } else if (state.replay) {
    st.textContent = "Replay: watching a recording";
    st.dataset.role = "viewer";
  } else if (state.youControl) {
    const mode = state.telemetry ? state.telemetry.mode : "manual";
    st.textContent = mode === "auto" ? "You are in control · AUTO: the robot drives itself to the goal"
      : mode === "assist" ? "You are in control · ASSIST on" : "You are in control";
    st.dataset.role = "controller";
  } else if (state.controller != null) {
    const mode = state.telemetry ? state.telemetry.mode : "manual";
    st.textContent = `Watching: client ${state.controller} is in control${mode === "auto" ? " · AUTO" : mode === "assist" ? " · ASSIST" : ""}`;
    st.dataset.role = "other";
  } else {
    st.textContent = "Watching: nobody is in control";
    st.dataset.role = "viewer";
  }
  take.disabled = !state.connected || state.youControl || !!state.replay;
  rel.disabled = !state.youControl;
  $("estop").disabled = !!state.replay;
  $("estop").dataset.latched = String(state.estop);
  $("estop").textContent = state.estop ? "E-STOP LATCHED" : "E-STOP";
  $("estop-reset").hidden = !state.estop;
  document.body.dataset.offline = String(!state.connected && !state.replay);
  $("estop").dataset.offline = String(!state.connected && !state.replay);
  if (!state.connected && !state.replay) {
    banner(UNREACHABLE);
    setPill("link-state", "stale", "robot: unknown (no server)");
  } else if (dangerNow()) banner(dangerNow());
  else if (state.estop) banner("E-stop latched: the robot is held stopped until reset");
  else if (state.telemetry && state.telemetry.link === "lost" && !state.replay) banner("Robot out of reach: the link is lost, commands have stopped, and the robot is told to stop when it is back");
  else if (state.telemetry && state.telemetry.link_error && !state.replay) banner(`Robot link problem: ${state.telemetry.link_error}`);
  else if (state.jumpNotice && performance.now() < state.jumpNotice.until) banner(`Pose jump: ${state.jumpNotice.text}. The trail is broken there and the estimators start again.`);
  else banner(null);
}

// A dangerous state of the robot now, whatever is commanded or predicted: tipped past its
// limits, or commanded but not moving for over a second.
function dangerNow() {
  const t = state.telemetry;
  if (!t || state.replay || t.link === "lost" || !state.robot) return null;
  const lim = state.robot.limits;
  const roll = deg(t.pose.roll), pitch = deg(t.pose.pitch);
  if (Math.abs(t.pose.pitch) > lim.max_pitch_rad)
    return `DANGER now: the robot is tipped past its limit, pitch ${pitch.toFixed(0)}° (limit ±${deg(lim.max_pitch_rad).toFixed(0)}°)`;
  if (Math.abs(t.pose.roll) > lim.max_roll_rad)
    return `DANGER now: the robot is tipped past its limit, roll ${roll.toFixed(0)}° (limit ±${deg(lim.max_roll_rad).toFixed(0)}°)`;
  if (state.stalledSince != null && performance.now() - state.stalledSince > 1000)
    return "DANGER now: commanded but not moving for over a second (stuck, or pressed against something?)";
  return null;
}

function banner(text) {
  const b = $("banner");
  b.hidden = !text;
  if (text) b.textContent = text;
}

function hint(text, warn = false) {
  const h = $("control-hint");
  h.textContent = text;
  h.classList.toggle("warn", warn);
  clearTimeout(hint.timer);
  hint.timer = setTimeout(() => {
    h.textContent = "Drive with W A S D or the arrows, or the joystick below. Space stops.";
    h.classList.remove("warn");
  }, 4000);
}

function renderLegend(t) {
  const used = [...new Set(t.regions.map((r) => r.material))];
  const rows = used.map((m) => {
    const f = t.regions.find((r) => r.material === m).friction;
    return `<div><i style="background:${MATERIAL_COLOURS[m] || "#888"}"></i>${m} <span class="small">μ ${f}</span></div>`;
  });
  rows.push(`<div><i style="background:#9aa3ad"></i>default <span class="small">μ ${t.friction}</span></div>`);
  if (t.obstacles.length) rows.push(`<div><i style="background:#2b2f36;border:1px solid #c9d1da"></i>obstacle</div>`);
  $("legend").innerHTML = `<div class="small">${t.name} · ${(t.bounds[2] - t.bounds[0]).toFixed(1)} × ${(t.bounds[3] - t.bounds[1]).toFixed(1)} m</div>` + rows.join("");
}

// ---- driving -------------------------------------------------------------------------

const DRIVE_KEYS = { KeyW: [1, 0], ArrowUp: [1, 0], KeyS: [-1, 0], ArrowDown: [-1, 0], KeyA: [0, 1], ArrowLeft: [0, 1], KeyD: [0, -1], ArrowRight: [0, -1] };

function driveInput() {
  let v = 0, w = 0;
  for (const k of state.keys) {
    const d = DRIVE_KEYS[k];
    if (d) {
      v += d[0];
      w += d[1];
    }
  }
  if (joystick.active) [v, w] = [joystick.y, -joystick.x];
  const pad = browserPad();
  if (pad && pad.armed) [v, w] = [pad.v, pad.w];
  const vmax = parseFloat($("speed").value);
  const wmax = state.robot ? Math.min(state.robot.limits.max_angular_rps, 0.4 + vmax) : 1;
  return { v: Math.max(-1, Math.min(1, v)) * vmax, w: Math.max(-1, Math.min(1, w)) * wmax, active: v !== 0 || w !== 0 || joystick.active || !!(pad && pad.armed) };
}

function tickDrive() {
  const d = driveInput();
  const now = performance.now();
  if (d.active) {
    if (state.replay) {
      hint("This is a replay: nothing is sent to any robot.", true);
      return;
    }
    if (!state.youControl) {
      hint("Take control first to drive (button above).", true);
      return;
    }
    state.lastDriveAt = now;
    sendCmd(d.v, d.w);
  } else if (state.youControl && (now - state.lastDriveAt < 250 || now - state.lastZeroAt > 100)) {
    // Explicit zeros: at once when the operator lets go, so the stop does not wait for the
    // deadman, then at 10 Hz to hold the robot still (a hidden tab's slowed timers let the
    // deadman take over).
    state.lastZeroAt = now;
    sendCmd(0, 0);
  }
}

function sendCmd(v, w) {
  state.seq += 1;
  state.sentAt.set(state.seq, performance.now());
  if (state.sentAt.size > 200) state.sentAt.delete(state.sentAt.keys().next().value);
  send({ type: "cmd", v, w, seq: state.seq });
}

// The Web Gamepad API, for a pad plugged into this browser's machine: hold the left bumper
// (the deadman) and steer with the left stick, as on the station's pad.
function shapeAxis(x, dz = 0.1, expo = 0.3) {
  const m = Math.abs(x);
  if (!(m > dz)) return 0;
  const r = (Math.min(m, 1) - dz) / (1 - dz);
  return Math.sign(x) * ((1 - expo) * r + expo * r * r * r);
}

function browserPad() {
  const pads = navigator.getGamepads ? [...navigator.getGamepads()].filter((p) => p && p.connected) : [];
  const p = pads.find((q) => q.mapping === "standard") || pads[0];
  state.pad = p || null;
  if (!p) return null;
  const armed = !!(p.buttons[4] && p.buttons[4].pressed);
  return { armed, v: -shapeAxis(p.axes[1] || 0), w: -shapeAxis(p.axes[0] || 0) };
}

function rumbleBrowserPad(level) {
  const p = state.pad;
  const now = performance.now();
  if (!p || !p.vibrationActuator || level <= 0 || !state.youControl || now - state.padRumbleAt < 160) return;
  state.padRumbleAt = now;
  p.vibrationActuator.playEffect("dual-rumble", { duration: 150, strongMagnitude: level, weakMagnitude: level / 2 }).catch(() => {});
}

// Where typing is what the key means (text fields): only Esc acts there.
function typing(t) {
  if (t instanceof HTMLTextAreaElement || (t && t.isContentEditable)) return true;
  return t instanceof HTMLInputElement && !["checkbox", "radio", "range", "button", "submit"].includes(t.type);
}

// Driving keys, Space (stop) and Esc (e-stop) work whatever has focus: a checkbox, a
// slider or a button never swallows them (capture phase, default prevented).
window.addEventListener("keyup", (e) => {
  if (e.code === "Space" && !typing(e.target)) e.preventDefault(); // no click on the focused control
}, { capture: true });
window.addEventListener("keydown", (e) => {
  if (e.code === "Escape") {
    e.preventDefault();
    estop();
    return;
  }
  if (typing(e.target)) return;
  if (DRIVE_KEYS[e.code]) {
    state.keys.add(e.code);
    e.preventDefault();
  } else if (e.code === "Space") {
    state.keys.clear();
    send({ type: "cmd", v: 0, w: 0, seq: ++state.seq });
    e.preventDefault();
  } else if (e.key === "+" || e.key === "=") map.zoom(1.25);
  else if (e.key === "-") map.zoom(0.8);
  else if (e.key === "0") {
    map.follow = false;
    map.fit();
  } else if (e.key === "f") toggleFollow();
}, { capture: true });
window.addEventListener("keyup", (e) => state.keys.delete(e.code));
window.addEventListener("blur", () => state.keys.clear());

// ---- camera ------------------------------------------------------------------------------

let fetching = false;
async function fetchFrame(msg) {
  if (fetching) return; // one at a time: a slow page skips frames instead of queueing them
  fetching = true;
  try {
    const r = await fetch(`/api/camera.jpg?seq=${msg.seq}${TOKEN ? `&token=${encodeURIComponent(TOKEN)}` : ""}`, { cache: "no-store" });
    if (r.ok) {
      const age = Number(r.headers.get("x-frame-age-ms") || msg.age_ms || 0);
      const bmp = await createImageBitmap(await r.blob());
      state.camera = { img: bmp, at: performance.now(), age_ms: age };
    }
  } catch {
    // a frame that does not decode is skipped
  } finally {
    fetching = false;
  }
}

function drawCamera() {
  const cv = $("camera-view");
  const f = state.camera;
  const now = performance.now();
  if (f && now - f.at < 2000) {
    cv.getContext("2d").drawImage(f.img, 0, 0, cv.width, cv.height);
    $("camera-tag").textContent = `robot camera · ${Math.round(f.age_ms + now - f.at)} ms old`;
    $("camera-tag").dataset.source = "robot";
  } else if (state.telemetry && now - (drawCamera.last || 0) > 66) {
    drawCamera.last = now;
    camera.render(state.telemetry.pose);
    $("camera-tag").textContent = f ? "rendered view (no frame for 2 s)" : "rendered view";
    $("camera-tag").dataset.source = "rendered";
  }
}

// ---- recording and replay ------------------------------------------------------------

function updateRecording(r) {
  state.recording = r;
  const b = $("record");
  b.dataset.on = String(!!r.on);
  b.textContent = r.on ? "■ Stop recording" : "● Record";
  $("record-status").dataset.failed = String(!!r.error);
  const file = r.file ? r.file.split("/").pop() : null;
  $("record-status").textContent = r.error
    ? `recording FAILED: ${r.error}`
    : r.on
    ? `${file} · ${r.written} msgs${r.dropped ? ` · ${r.dropped} dropped` : ""}`
    : file ? `saved ${file} (${r.written} msgs)` : `not recording (to ${r.dir})`;
  $("record-status").title = r.file || r.dir || "";
}

$("record").onclick = () => {
  if (!state.youControl) {
    hint("Take control first to record.", true);
    return;
  }
  send({ type: "record", on: !(state.recording && state.recording.on) });
};

// A replay: the replay bar instead of driving; the server streams the recording.
function setupReplay() {
  const r = state.replay;
  $("replay-bar").hidden = !r;
  document.body.dataset.replay = String(!!r);
  if (!r) return;
  $("record").closest(".record-row").style.display = "none";
  for (const id of ["take-control", "release-control", "estop"]) $(id).disabled = true;
  $("title").textContent = `REPLAY · ${r.file.split("/").pop()} · ${$("title").textContent}`;
  $("control-hint").textContent = "A replay: nothing is sent to any robot. K plays and pauses, J and L step 5 s.";
  $("replay-seek").max = r.duration.toFixed(2);
  setPill("link-state", "replay", r.cut ? "replay (file cut short)" : "replay");
  updateControl();
}

function updateReplay(s) {
  state.replayStatus = s;
  $("replay-play").textContent = s.playing ? "❚❚" : "▶";
  if (!state.seeking) $("replay-seek").value = s.t.toFixed(2);
  $("replay-time").textContent = `${s.t.toFixed(1)} / ${s.duration.toFixed(1)} s`;
  if (document.activeElement !== $("replay-speed")) $("replay-speed").value = String(s.speed);
}

function replaySeek(t) {
  // The trail starts over from where the replay goes.
  map.trail = [];
  send({ type: "replay", seek: t });
}
$("replay-play").onclick = () => send({ type: "replay", play: !(state.replayStatus && state.replayStatus.playing) });
$("replay-seek").oninput = () => (state.seeking = true);
$("replay-seek").onchange = () => {
  state.seeking = false;
  replaySeek(parseFloat($("replay-seek").value));
};
$("replay-speed").onchange = () => send({ type: "replay", speed: parseFloat($("replay-speed").value) });
window.addEventListener("keydown", (e) => {
  if (!state.replay || e.target instanceof HTMLInputElement) return;
  const s = state.replayStatus;
  if (e.code === "KeyK") $("replay-play").click();
  else if (s && (e.code === "KeyJ" || e.code === "KeyL")) replaySeek(Math.max(0, s.t + (e.code === "KeyL" ? 5 : -5)));
});

$("take-control").onclick = () => send(TOKEN ? { type: "take_control", token: TOKEN } : { type: "take_control" });
$("release-control").onclick = () => send({ type: "release_control" });
$("estop").onclick = () => estop();
$("estop-reset").onclick = () => send(TOKEN ? { type: "estop_reset", token: TOKEN } : { type: "estop_reset" });
$("assist").onchange = () => send({ type: "mode", mode: $("assist").checked ? "assist" : "manual" });
$("speed").oninput = () => ($("speed-val").textContent = `${parseFloat($("speed").value).toFixed(2)} m/s`);

// ---- map interaction -----------------------------------------------------------------

function toggleFollow(on) {
  map.follow = on ?? !map.follow;
  $("follow").setAttribute("aria-pressed", String(map.follow));
}
$("zoom-in").onclick = () => map.zoom(1.25);
$("zoom-out").onclick = () => map.zoom(0.8);
$("zoom-fit").onclick = () => {
  toggleFollow(false);
  map.fit();
};
$("follow").onclick = () => toggleFollow();
const canvas = $("map");
canvas.addEventListener("wheel", (e) => {
  e.preventDefault();
  const r = canvas.getBoundingClientRect();
  map.zoom(e.deltaY < 0 ? 1.15 : 1 / 1.15, map.follow ? null : [e.clientX - r.left, e.clientY - r.top]);
}, { passive: false });
let drag = null;
canvas.addEventListener("pointerdown", (e) => {
  drag = [e.clientX, e.clientY];
  canvas.setPointerCapture(e.pointerId);
});
canvas.addEventListener("pointermove", (e) => {
  if (!drag) return;
  map.pan(e.clientX - drag[0], e.clientY - drag[1]);
  drag = [e.clientX, e.clientY];
  $("follow").setAttribute("aria-pressed", "false");
});
canvas.addEventListener("pointerup", () => (drag = null));
// Double-click: a goal for auto mode, planned in physics on the server.
canvas.addEventListener("dblclick", (e) => {
  const r = canvas.getBoundingClientRect();
  const [x, y] = map.toWorld(e.clientX - r.left, e.clientY - r.top);
  if (!state.youControl) {
    hint("take control first to send the robot somewhere", true);
    return;
  }
  send({ type: "goal", x, y });
});
$("cancel-goal").onclick = () => send({ type: "cancel_goal" });
$("adrc").onchange = () => send({ type: "adrc", enabled: $("adrc").checked });

// The last minute of α1..3 (top, 0 to 1.5) and β1..3 (bottom, ±0.3): x, y, θ in three colours.
// The Terrain card: the label, a bar per known terrain's score, the window's state.
function updateTerrain(msg) {
  const tag = $("terrain-label");
  tag.textContent = msg.label || "—";
  tag.style.background = msg.label ? terrainColour(msg.label) : "";
  tag.style.color = msg.label ? "#111" : "";
  tag.dataset.label = msg.label || "";
  const rows = Object.entries(msg.scores || {}).map(([name, p]) =>
    `<div class="meter" data-terrain="${name}"><label>${name}</label><div class="bar"><i style="width:${(100 * p).toFixed(0)}%;background:${terrainColour(name)}"></i></div><span class="mono">${(100 * p).toFixed(0)} %</span></div>`);
  $("terrain-scores").innerHTML = rows.join("");
  const w = $("terrain-window");
  w.dataset.window = msg.window;
  if (msg.window === "filling") {
    w.textContent = `Window filling: ${msg.have} of ${msg.need} samples. Drive and turn to name the ground.`;
  } else if (msg.window === "degenerate") {
    w.textContent = msg.label
      ? "Standing still: holding the last label until the robot moves again."
      : "Standing still: drive and turn to name the ground.";
  } else if (msg.label === "unfamiliar") {
    w.textContent = `Unlike every known terrain (distance ${msg.distance.toFixed(1)} > ${msg.threshold.toFixed(1)}): new ground, a transition, or a fault.`;
  } else {
    w.textContent = `From the last ${msg.need} samples · distance to known ${msg.distance.toFixed(1)}.`;
  }
}

function drawSlip() {
  const cv = $("slip-plot"), ctx = cv.getContext("2d");
  const dpr = window.devicePixelRatio || 1;
  const w = cv.clientWidth, h = cv.clientHeight, half = h / 2;
  if (cv.width !== Math.round(w * dpr) || cv.height !== Math.round(h * dpr)) {
    cv.width = Math.round(w * dpr);
    cv.height = Math.round(h * dpr);
  }
  ctx.setTransform(dpr, 0, 0, dpr, 0, 0);
  ctx.clearRect(0, 0, w, h);
  ctx.fillStyle = "rgba(255,255,255,0.04)";
  ctx.fillRect(0, 0, w, half - 2);
  ctx.fillRect(0, half + 2, w, half - 2);
  ctx.font = "10px system-ui, sans-serif";
  ctx.fillStyle = "#8a96a3";
  ctx.fillText("α 1.0", 2, half - 2 - (1.0 / 1.5) * (half - 4) + 3);
  ctx.fillText("β 0", 2, half + 2 + (half - 4) / 2 + 3);
  const pts = state.slip;
  if (pts.length < 2) return;
  // The last minute, or all of it while there is less (so a fresh plot is not a sliver).
  const t1 = pts[pts.length - 1][0], span = Math.min(60000, Math.max(10000, t1 - pts[0][0]));
  const x = (t) => w - ((t1 - t) / span) * w;
  const colours = ["#ff8c69", "#7bd88f", "#6cb6ff"];
  for (let k = 0; k < 3; k++) {
    for (const [which, lo, hi, top] of [[1, 0, 1.5, 0], [2, -0.3, 0.3, half + 2]]) {
      ctx.beginPath();
      pts.forEach((p, n) => {
        const v = Math.min(hi, Math.max(lo, p[which][k]));
        const y = top + (half - 4) * (1 - (v - lo) / (hi - lo));
        n ? ctx.lineTo(x(p[0]), y) : ctx.moveTo(x(p[0]), y);
      });
      ctx.strokeStyle = colours[k];
      ctx.lineWidth = 1.5;
      ctx.stroke();
    }
  }
}
window.addEventListener("resize", () => map.resize());

// ---- frame loop ----------------------------------------------------------------------

function frame() {
  const age = state.lastTelemetryAt ? performance.now() - state.lastTelemetryAt : null;
  if (state.telemetry && age != null) {
    // A replay shows the age the robot's data had when it was recorded.
    const total = Math.round((state.replay ? 0 : age) + (state.telemetry.age_ms || 0));
    const el = $("age");
    el.textContent = `age ${total} ms`;
    el.dataset.state = total < 250 ? "ok" : total < 1000 ? "stale" : "lost";
  }
  const p = state.prediction, t = state.telemetry;
  $("pred-age").textContent = p && p.t != null && t ? `from the state of ${Math.max(0, Math.round((t.t - p.t) * 1000))} ms ago${predictionStale() ? " (not current)" : ""}` : "";
  $("echo").textContent = state.echoMs != null ? `command → robot ${Math.round(state.echoMs)} ms` : "command → robot —";
  const bat = t && t.battery;
  const pct = bat && typeof bat.percent === "number" ? bat.percent : null;
  const volts = bat && typeof bat.voltage === "number" ? bat.voltage : null;
  $("battery").hidden = pct == null && volts == null;
  if (pct != null || volts != null) {
    $("battery").textContent = `battery ${pct != null ? `${Math.round(pct)} %` : ""}${pct != null && volts != null ? " · " : ""}${volts != null ? `${volts.toFixed(1)} V` : ""}`;
    $("battery").dataset.state = pct == null ? "ok" : pct < 15 ? "lost" : pct < 30 ? "stale" : "ok";
  }
  const rtt = t && t.rtt_ms;
  $("delay").hidden = rtt == null;
  if (rtt != null) {
    $("delay").textContent = `delay ${(rtt / 2).toFixed(rtt < 20 ? 1 : 0)} ms`;
    $("delay").dataset.state = rtt / 2 < 75 ? "ok" : rtt / 2 < 150 ? "stale" : "lost";
  }
  $("pad-state").textContent = state.pad ? `browser gamepad: ${state.pad.id.slice(0, 40)}${state.pad.vibrationActuator ? " (rumble)" : ""}` : "browser gamepad: none (hold LB to drive when one is connected)";
  map.setPrediction(state.prediction, predictionStale());
  updateAlert();
  drawCamera();
  sound.tick();
  map.draw();
  requestAnimationFrame(frame);
}

map.resize();
setInterval(tickDrive, 50);
updateControl();
connect();
requestAnimationFrame(frame);
