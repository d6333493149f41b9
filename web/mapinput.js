// Working the map: zoom (buttons, wheel), pan by dragging, follow the robot or not, fit,
// and a double-click to send the robot to a goal (planned on the server); Cancel goal.

import { $, state } from "./state.js";
import { map } from "./views.js";
import { send } from "./connection.js";
import { hint } from "./status.js";

export function toggleFollow(on) {
  map.follow = on ?? !map.follow;
  $("follow").setAttribute("aria-pressed", String(map.follow));
}

export function installMapControls() {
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
}
