// The dashboard: one WebSocket to the server (reconnecting by itself), the map, the
// panels, and driving by keyboard, on-screen joystick or gamepad. This module wires the
// others: it dispatches each server message to the part of the page it is for, hooks up
// the buttons, and runs the frame loop. Who owns what:
//   state.js      the shared `state` and small helpers ($, deg, fix)
//   views.js      the map, joystick and rendered-camera objects
//   connection.js the websocket: connect, reconnect, send, token, server watchdog
//   status.js     pills, banner, hint line, the Control card
//   drive.js      keys, joystick, browser gamepad, 20 Hz commands, rumble, e-stop
//   mapinput.js   zoom, pan, follow, double-click goal
//   alerts.js     predictions, alerts, beeps
//   panels.js     telemetry, attitude, legend, terrain, slip and recording cards
//   camerafeed.js the Camera card
//   livemap.js    the live map's tiles (drawn by map.js), its status line in panels.js
//   traversability.js the "ahead" gauge (the network's verdict on 1 m ahead), the map's tint
//   replay.js     replay mode and its controls
//   layout.js     what folds away on small screens
//   mission.js    a mission's bar and results card (`serve --mission`)
//   modes.js      each change of mode announced in the top bar; auto's progress and failure
//   handover.js   a request for control: the top bar's notice and countdown; the name shown

import { $, deg, state } from "./state.js";
import { map, camera } from "./views.js";
import { installMission, onMission } from "./mission.js";
import { onMode, onPlanModes, onTelemetryModes, updateModes } from "./modes.js";
import { TOKEN, connect, send, watchServer } from "./connection.js";
import { banner, hint, markStale, showAssist, updateControl } from "./status.js";
import { terrainVerdict } from "./terrainlabel.js";
import { estop, installDriveKeys, markMoment, startDriving, typing } from "./drive.js";
import { installMapControls } from "./mapinput.js";
import { predictionStale, sound, updateAlert, updatePrediction, withdrawStaleVerdict, withdrawnWhy } from "./alerts.js";
import { drawSlip, renderLegend, updateMapStatus, updatePanels, updateRecording, updateTerrain } from "./panels.js";
import { depthAvailable, drawCamera, fetchFrame } from "./camerafeed.js";
import { installReplayControls, setupReplay, updateReplay } from "./replay.js";
import { installLayout } from "./layout.js";
import { onTraversability, traversability, updateAhead } from "./traversability.js";
import { installHandover, onControlRequest, resetHandover, updateHandover } from "./handover.js";

// For scripts and the browser tests: where a world point is on screen, what the page knows.
window.tracksight = { map, state, traversability };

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
      if (state.session && msg.session && msg.session !== state.session) {
        // Another run of the server: nothing from the old one is true any more.
        map.trail = [];
        state.prediction = null;
        state.alert = null;
        state.echoMs = null;
        state.telemetry = null;
        state.restartNotice = performance.now() + 8000;
      }
      state.session = msg.session || null;
      resetHandover();
      state.hello = msg;
      state.clientId = msg.client_id;
      state.needsToken = !!msg.needs_token;
      state.robot = msg.robot;
      map.setRobot(msg.robot);
      // The map the predictor uses: the terrain file, or the live one the robot sees.
      map.setMode(msg.map);
      updateMapStatus();
      $("title").textContent = `${msg.robot.name} on ${msg.terrain.name} · ${msg.server}`;
      $("att-limit").textContent = `safety limits: roll ±${deg(msg.robot.limits.max_roll_rad).toFixed(0)}°, pitch ±${deg(msg.robot.limits.max_pitch_rad).toFixed(0)}° (pitch > 0 is nose down)`;
      $("speed").max = msg.robot.limits.max_linear_mps;
      if (state.terrainName !== msg.terrain.name) loadTerrain(msg.terrain.name).catch((e) => banner(String(e)));
      else if (state.terrain) renderLegend(state.terrain);
      state.replay = msg.replay || null;
      sendName();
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
      state.controllerName = msg.controller_name;
      state.estop = msg.estop;
      state.estopBy = msg.estop_by;
      state.estopByName = msg.estop_by_name;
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
      showAssist(msg);
      onTelemetryModes(msg);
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
      map.setTerrainLabel(terrainVerdict(msg).label);
      updateTerrain(msg);
      break;
    case "plan":
      state.plan = msg;
      map.setPlan(msg);
      $("plan-tag").textContent = msg.status.replace("_", " ");
      $("plan-tag").dataset.status = msg.status;
      onPlanModes(msg);
      break;
    case "control":
      state.youControl = msg.you;
      state.controller = msg.controller;
      state.controllerName = msg.controller_name;
      state.estop = msg.estop;
      state.estopBy = msg.estop_by;
      state.estopByName = msg.estop_by_name;
      state.requestFrom = msg.request_from;
      state.requestFromName = msg.request_from_name;
      // Control changed hands by an answer (handed over, refused): said once.
      if (msg.reason && msg.reason !== state.lastReason && msg.controller != null) hint(msg.reason);
      state.lastReason = msg.reason;
      // Control changed hands without anyone asking (a controller that stopped answering).
      if (msg.reason && msg.controller == null) hint(msg.reason, true);
      onControlRequest(msg);
      updateControl();
      break;
    case "mode":
      onMode(msg);
      break;
    case "error":
      hint(`${msg.code}: ${msg.message}`, true);
      break;
    case "camera":
      fetchFrame(msg);
      break;
    case "map_tiles":
      map.setMapTiles(msg);
      updateMapStatus();
      if (msg.camera) depthAvailable();
      break;
    case "traversability":
      onTraversability(msg);
      break;
    case "mission":
      onMission(msg);
      break;
    case "mark":
      if (msg.source === "the gamepad") {
        // The station's gamepad marked it (its X): every dashboard says so.
        hint(`The station's gamepad marked ${msg.t.toFixed(1)} s: ${msg.recorded ? "in the recording" : "not recorded (recording is off)"}.`, !msg.recorded);
        break;
      }
      // Our mark, as the server wrote it.
      state.marks = (state.marks || 0) + 1;
      hint(`Marked at ${msg.t.toFixed(1)} s${msg.note ? ` ("${msg.note}")` : ""}: ${msg.recorded ? "in the recording" : "not recorded (recording is off)"}.`, !msg.recorded);
      break;
  }
}


// ---- wiring ----------------------------------------------------------------------------

watchServer();
installDriveKeys();
$("record").onclick = () => {
  if (!state.youControl) {
    hint("Take control first to record.", true);
    return;
  }
  send({ type: "record", on: !(state.recording && state.recording.on) });
};
installReplayControls();
$("take-control").onclick = () => {
  const type = $("take-control").dataset.action === "request" ? "request_control" : "take_control";
  send(TOKEN ? { type, token: TOKEN } : { type });
};
installHandover();
$("release-control").onclick = () => send({ type: "release_control" });
$("estop").onclick = () => estop();
// The operator's name: remembered by this browser, given to the server at every session.
const NAME_KEY = "tracksight.name";
function sendName() {
  const name = (localStorage.getItem(NAME_KEY) || "").trim();
  if (name && !state.replay) send({ type: "name", name });
}
$("operator-name").value = localStorage.getItem(NAME_KEY) || "";
$("operator-name").onchange = () => {
  localStorage.setItem(NAME_KEY, $("operator-name").value.trim().slice(0, 32));
  sendName();
};
$("mark").onclick = markMoment;
// M marks the moment wherever focus is, except while typing (a name, a note).
window.addEventListener("keydown", (e) => {
  if (e.code === "KeyM" && !e.repeat && !e.ctrlKey && !e.metaKey && !e.altKey && !typing(e.target)) markMoment();
});
$("estop-reset").onclick = () => send(TOKEN ? { type: "estop_reset", token: TOKEN } : { type: "estop_reset" });
$("assist").onchange = () => send({ type: "mode", mode: $("assist").checked ? "assist" : "manual" });
$("speed").oninput = () => ($("speed-val").textContent = `${parseFloat($("speed").value).toFixed(2)} m/s`);
installMapControls();
installLayout();
installMission();
$("adrc").onchange = () => send({ type: "adrc", enabled: $("adrc").checked });
window.addEventListener("resize", () => map.resize());
// The map's own size changes without the window's too (a notice in the top bar).
new ResizeObserver(() => map.resize()).observe($("map"));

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
  withdrawStaleVerdict();
  const withdrawn = withdrawnWhy();
  $("pred-age").textContent = withdrawn ? `withdrawn: ${withdrawn}`
    : p && p.t != null && t ? `from the state of ${Math.max(0, Math.round((t.t - p.t) * 1000))} ms ago${predictionStale() ? " (not current)" : ""}` : "";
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
  map.setPrediction(withdrawn ? null : state.prediction, predictionStale());
  markStale(state.telemetry && age != null ? age + (state.telemetry.age_ms || 0) : null, predictionStale());
  updateAlert();
  updateModes();
  updateMapStatus();
  updateAhead();
  updateHandover();
  drawCamera();
  sound.tick();
  map.draw();
  requestAnimationFrame(frame);
}

map.resize();
startDriving();
updateControl();
connect(handle);
requestAnimationFrame(frame);
