// What the page says about the session: the status pills (server, robot link), the banner
// over the map (offline, danger now, e-stop, link problems, controls held off after a
// reset, pose jumps), the hint line under the controls, and the Control card (who is in
// control, the control buttons; a request for control is the top bar's, handover.js).

import { $, deg, state, TOKEN } from "./state.js";
import { assistText } from "./assist.js";
import { autoFailure } from "./modes.js";

export const UNREACHABLE =
  "Server unreachable: nothing this page shows is current and no command reaches the robot. The robot stops by its own watchdog within 500 ms of its last command.";

// Said while the robot's own e-stop or bumper is set (`--ros-robot-estop-topic`).
export const ROBOT_ESTOP =
  "ROBOT E-STOP (robot side): the robot's own e-stop or bumper is set. tracksight sends stops until it clears; then every control must rest before the robot drives.";

// Said while an input held through a reset or a regain of control is held off (drive.js).
export const RELEASED = "Released: let go of every control to drive";

export function setPill(id, s, text) {
  const el = $(id);
  el.dataset.state = s;
  el.textContent = text;
}

/// A client as people read it: you, the gamepad (client 0, the server's own), or its number.
export function who(id, name = id === state.controller ? state.controllerName : null) {
  if (id === state.clientId) return "you";
  if (name) return name;
  return id === 0 ? "the gamepad" : `client ${id}`;
}

function latchedBy() {
  return state.estopBy == null ? "" : ` by ${who(state.estopBy, state.estopByName)}`;
}

// Cards whose data is old are greyed and say how old: the robot's (Motion, Attitude) once
// its latest measurement is over a second old, the Prediction card while a command is in
// force and the prediction does not judge it. `robotAgeMs`: the measurement's age now.
export const ROBOT_STALE_MS = 1000;
export function markStale(robotAgeMs, predictionStale) {
  const robotOld = !state.replay && (robotAgeMs == null || robotAgeMs > ROBOT_STALE_MS || !state.connected);
  const t = state.telemetry;
  const moving = t && (Math.abs(t.cmd.v) > 1e-3 || Math.abs(t.cmd.w) > 1e-3);
  const predOld = !state.replay && (robotOld || (moving && predictionStale));
  const age = (ms) => (ms == null ? "no data" : `${(ms / 1000).toFixed(1)} s old`);
  for (const card of document.querySelectorAll(".card[data-live]")) {
    const old = card.dataset.live === "robot" ? robotOld : predOld;
    card.dataset.stale = String(!!old);
    const h = card.querySelector(".card-h");
    if (!h) continue;
    if (!old) delete h.dataset.age;
    else if (card.dataset.live === "robot") h.dataset.age = `robot data ${age(robotAgeMs)}`;
    else h.dataset.age = robotOld ? `robot data ${age(robotAgeMs)}` : "not current";
  }
}

// Assist's pill in the top bar: hidden unless assist is on, loud while it acts.
export function showAssist(t) {
  const text = state.replay ? null : assistText(t);
  const pill = $("assist-state");
  pill.hidden = !text;
  if (text) setPill("assist-state", t.cmd_source.startsWith("assist") ? "acting" : "ok", text);
}

export function updateControl() {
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
    st.textContent = `Watching: ${who(state.controller)} is in control${mode === "auto" ? " · AUTO" : mode === "assist" ? " · ASSIST" : ""}`;
    st.dataset.role = "other";
  } else {
    st.textContent = "Watching: nobody is in control";
    st.dataset.role = "viewer";
  }
  // Nobody is offered what they cannot use: taking control while another holds it, or
  // resetting a latch only the controller (or, with nobody in control, someone with the
  // token or on the server's own machine) may reset.
  // While another holds control, the button asks for it instead (the controller answers).
  const heldByOther = state.controller != null && !state.youControl;
  const asked = heldByOther && state.requestFrom === state.clientId;
  take.dataset.action = heldByOther ? "request" : "take";
  take.textContent = heldByOther ? (asked ? "Asked…" : "Ask for control") : "Take control";
  take.disabled = !state.connected || state.youControl || asked || !!state.replay;
  take.title = heldByOther ? `${who(state.controller)} is in control: ask, and they hand over or refuse` : "";
  // The request itself, its countdown and the controller's answers: the top bar's notice
  // (handover.js).
  if (asked) st.textContent = `Asked for control: waiting for ${who(state.controller)} to answer`;
  rel.disabled = !state.youControl;
  $("estop").disabled = !!state.replay;
  $("estop").dataset.latched = String(state.estop);
  $("estop").textContent = state.estop ? "E-STOP LATCHED" : "E-STOP";
  const mayReset = state.youControl || (state.controller == null && (!state.needsToken || !!TOKEN));
  $("estop-reset").hidden = !state.estop || !mayReset || !!state.replay;
  document.body.dataset.offline = String(!state.connected && !state.replay);
  $("estop").dataset.offline = String(!state.connected && !state.replay);
  if (!state.connected && !state.replay) {
    banner(UNREACHABLE);
    setPill("link-state", "stale", "robot: unknown (no server)");
  } else if (dangerNow()) banner(dangerNow());
  else if (state.estop) banner(`E-stop latched${latchedBy()}: the robot is held stopped until ${state.youControl || state.controller == null ? "reset" : `${who(state.controller)} resets it`}`);
  else if (state.telemetry && state.telemetry.robot_estop && !state.replay) banner(ROBOT_ESTOP);
  else if (state.telemetry && state.telemetry.link === "lost" && !state.replay) banner("Robot out of reach: the link is lost, commands have stopped, and the robot is told to stop when it is back");
  else if (state.telemetry && state.telemetry.link_error && !state.replay) banner(`Robot link problem: ${state.telemetry.link_error}`);
  else if (state.released) banner(`${RELEASED}. After a reset, taking control or a stop, nothing moves until each control is back at rest.`);
  else if (drivingBlind()) banner(drivingBlind());
  else if (autoFailure()) banner(autoFailure());
  else if (state.restartNotice && performance.now() < state.restartNotice) banner(RESTARTED);
  else if (state.jumpNotice && performance.now() < state.jumpNotice.until) banner(`Pose jump: ${state.jumpNotice.text}. The trail is broken there and the estimators start again.`);
  else banner(null);
}

// Driving into ground the live map has not seen, within 1.5 s: there the prediction judges
// nothing. Reversing is worse (the camera looks ahead): said first, in capitals.
export function drivingBlind() {
  const p = state.prediction, t = state.telemetry;
  if (!p || !t || state.replay || !state.youControl || state.verdictWithdrawn) return null;
  if (!(p.verdict === "unknown" && p.reason === "unmapped" && p.failure && p.failure.t <= 1.5)) return null;
  const cmd = t.cmd_operator || t.cmd;
  if (Math.abs(cmd.v) < 0.02) return null;
  const when = p.failure.t <= 0.15 ? "here" : `in ${p.failure.t.toFixed(1)} s`;
  return cmd.v < 0
    ? `DRIVING BLIND IN REVERSE: the ground behind has not been seen (${when}); the camera looks ahead`
    : `Driving blind: the ground ahead has not been seen (${when})`;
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

// Said for 8 s after the page reconnects to another run of the server.
export const RESTARTED = "The server restarted: a new session. The trail was cleared and every figure starts again";

export function banner(text) {
  const b = $("banner");
  b.hidden = !text;
  if (text) b.textContent = text;
}

// How to drive, as the hint line says it when nothing else is to say (index.html says the
// same before the page runs).
export const DRIVE_HINT = "Drive with W A S D or the arrows, or the joystick. Space stops; Esc is the e-stop.";

export function hint(text, warn = false) {
  const h = $("control-hint");
  h.textContent = text;
  h.classList.toggle("warn", warn);
  clearTimeout(hint.timer);
  hint.timer = setTimeout(restoreHint, 4000);
}

// The hint line back to how to drive, now (what a hint goes back to after 4 s).
export function restoreHint() {
  clearTimeout(hint.timer);
  const h = $("control-hint");
  h.textContent = DRIVE_HINT;
  h.classList.remove("warn");
}
