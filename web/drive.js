// Driving: the keyboard (W A S D, arrows, Space to stop, Esc for the e-stop, and the map's
// zoom and follow keys, whatever has focus), the on-screen joystick, a gamepad plugged into
// this browser (and its rumble), and the commands sent at 20 Hz while this page is in
// control and the operator is driving. When they stop, the server's deadman stops the robot.
// An input held through an e-stop, its reset or a regain of control counts only once it
// has been let go (see holdOff).

import { $, state } from "./state.js";
import { map, joystick } from "./views.js";
import { send } from "./connection.js";
import { RELEASED, UNREACHABLE, banner, hint, restoreHint, updateControl } from "./status.js";
import { toggleFollow } from "./mapinput.js";

// The e-stop, from the button or Esc wherever the focus is. Without a server it cannot be
// sent: say so and what that means, never fail silently.
export function estop() {
  stopEverything();
  if (!(state.ws && state.ws.readyState === WebSocket.OPEN)) {
    hint(UNREACHABLE, true);
    banner(UNREACHABLE);
    return;
  }
  send({ type: "estop" });
}

const DRIVE_KEYS = { KeyW: [1, 0], ArrowUp: [1, 0], KeyS: [-1, 0], ArrowDown: [-1, 0], KeyA: [0, 1], ArrowLeft: [0, 1], KeyD: [0, -1], ArrowRight: [0, -1] };

// A reset never moves the robot (DESIGN.md, Safety invariants). After an e-stop, its
// reset, taking control (any time this page was not in control), Space, or a lost pointer
// or focus, each input is held off: its commands count again only once it has been back at
// rest. Until then the page sends stops and says why.
const SOURCES = ["keys", "stick", "pad"];

function holdOff() {
  for (const s of SOURCES) state.heldOff.add(s);
}

// Space, Esc, a lost pointer, the window or page losing focus: every input to zero now,
// and each held off until it is at rest (a key still held keeps repeating its keydown).
export function stopEverything() {
  state.keys.clear();
  joystick.release();
  holdOff();
}

// What each input asks for now: [v, w] in [-1, 1], whether it asks to drive (`on`) and
// whether it is at rest (a browser pad's stick counts whether or not its deadman is held).
function inputs() {
  let v = 0, w = 0, on = false;
  for (const k of state.keys) {
    const d = DRIVE_KEYS[k];
    if (d) {
      v += d[0];
      w += d[1];
      on = true;
    }
  }
  const pad = browserPad();
  return {
    keys: { v, w, on, rest: !on },
    stick: { v: joystick.y, w: -joystick.x, on: joystick.active, rest: joystick.x === 0 && joystick.y === 0 },
    pad: { v: pad ? pad.v : 0, w: pad ? pad.w : 0, on: !!(pad && pad.armed), rest: !pad || (pad.v === 0 && pad.w === 0) },
  };
}

// The command the inputs give (the joystick over the keys, an armed pad over both), from
// the inputs that count: `active` when one of them asks to drive, `held` when one is held
// off and not at rest.
function driveInput() {
  const inp = inputs();
  let v = 0, w = 0, active = false, held = false;
  for (const s of SOURCES) {
    const i = inp[s];
    if (state.heldOff.has(s)) {
      if (!i.rest) {
        held = true;
        continue;
      }
      state.heldOff.delete(s);
    }
    if (i.on) [v, w, active, state.driveWith] = [i.v, i.w, true, s];
  }
  const vmax = parseFloat($("speed").value);
  const wmax = state.robot ? Math.min(state.robot.limits.max_angular_rps, 0.4 + vmax) : 1;
  return { v: Math.max(-1, Math.min(1, v)) * vmax, w: Math.max(-1, Math.min(1, w)) * wmax, active, held };
}

function tickDrive() {
  const now = performance.now();
  // Nothing held through a latch or a regain of control counts until it is let go.
  if (state.estop || !state.youControl) holdOff();
  const d = driveInput();
  const released = d.held && !d.active && state.youControl && !state.estop && !state.replay;
  if (released !== state.released) {
    state.released = released;
    if (!released) restoreHint();
    updateControl();
  }
  if (d.active || d.held) {
    if (state.replay) {
      hint("This is a replay: nothing is sent to any robot.", true);
      return;
    }
    if (!state.youControl) {
      hint("Take control first to drive (button above).", true);
      return;
    }
  }
  if (d.active) {
    state.lastDriveAt = now;
    sendCmd(d.v, d.w);
  } else if (d.held) {
    // Held off: a stop every tick, and why (once the latch is reset).
    state.lastDriveAt = now;
    sendCmd(0, 0);
    if (released) hint(`${RELEASED}: nothing moves until each control is back at rest.`, true);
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
  // X (the standard mapping's button 2) marks the moment, once per press.
  const x = !!(p.buttons[2] && p.buttons[2].pressed);
  if (x && !state.padMarkHeld) markMoment();
  state.padMarkHeld = x;
  return { armed, v: -shapeAxis(p.axes[1] || 0), w: -shapeAxis(p.axes[0] || 0) };
}

// "Mark this moment" (the Control card's button, M, a gamepad's X): an event in the
// recording and the trial's log, for the debrief; the server answers with `mark`.
export function markMoment() {
  if (!state.replay) send({ type: "mark" });
}

export function rumbleBrowserPad(level) {
  const p = state.pad;
  const now = performance.now();
  if (!p || !p.vibrationActuator || level <= 0 || !state.youControl || now - state.padRumbleAt < 160) return;
  state.padRumbleAt = now;
  p.vibrationActuator.playEffect("dual-rumble", { duration: 150, strongMagnitude: level, weakMagnitude: level / 2 }).catch(() => {});
}

// Sends the driving input 20 times a second (see tickDrive).
export function startDriving() {
  setInterval(tickDrive, 50);
}

// Where typing is what the key means (text fields): only Esc acts there.
export function typing(t) {
  if (t instanceof HTMLTextAreaElement || (t && t.isContentEditable)) return true;
  return t instanceof HTMLInputElement && !["checkbox", "radio", "range", "button", "submit"].includes(t.type);
}

// Driving keys, Space (stop) and Esc (e-stop) work whatever has focus: a checkbox, a
// slider or a button never swallows them (capture phase, default prevented).
export function installDriveKeys() {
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
      stopEverything();
      if (state.youControl) sendCmd(0, 0);
      e.preventDefault();
    } else if (e.key === "+" || e.key === "=") map.zoom(1.25);
    else if (e.key === "-") map.zoom(0.8);
    else if (e.key === "0") {
      map.follow = false;
      map.fit();
    } else if (e.key === "f") toggleFollow();
  }, { capture: true });
  window.addEventListener("keyup", (e) => state.keys.delete(e.code));
  window.addEventListener("blur", stopEverything);
  document.addEventListener("visibilitychange", () => {
    if (document.visibilityState === "hidden") stopEverything();
  });
  joystick.onlost = stopEverything;
}
