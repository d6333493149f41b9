// The Camera card: fetching the robot's own frames when its link sends them (one at a
// time), and drawing the newest, or the view rendered from the terrain when there is none.

import { $, state } from "./state.js";
import { camera } from "./views.js";
import { TOKEN } from "./connection.js";

let fetching = false;
export async function fetchFrame(msg) {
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

// The depth camera's image instead of the picture, when the operator asks (the button
// shows once the robot sends depth: a live map).
const depthButton = $("camera-depth");
let depthFrame = null;
let depthFetching = false;
depthButton?.addEventListener("click", () => {
  const on = depthButton.getAttribute("aria-pressed") !== "true";
  depthButton.setAttribute("aria-pressed", String(on));
  depthFrame = null;
});

/// Called with each map_tiles message: the robot sends depth, so the button is offered.
export function depthAvailable() {
  if (depthButton) depthButton.hidden = false;
}

async function fetchDepth() {
  if (depthFetching) return;
  depthFetching = true;
  try {
    const r = await fetch(`/api/depth.png${TOKEN ? `?token=${encodeURIComponent(TOKEN)}` : ""}`, { cache: "no-store" });
    if (r.ok) depthFrame = { img: await createImageBitmap(await r.blob()), at: performance.now() };
  } catch {
    // an image that does not come is retried at the next frame
  } finally {
    depthFetching = false;
  }
}

export function drawCamera() {
  const cv = $("camera-view");
  const f = state.camera;
  const now = performance.now();
  if (depthButton && depthButton.getAttribute("aria-pressed") === "true") {
    if (!depthFrame || now - depthFrame.at > 200) fetchDepth();
    const ctx = cv.getContext("2d");
    if (depthFrame) {
      ctx.imageSmoothingEnabled = false;
      ctx.drawImage(depthFrame.img, 0, 0, cv.width, cv.height);
    }
    $("camera-tag").textContent = depthFrame ? "depth · near red, far blue" : "depth · waiting";
    $("camera-tag").dataset.source = "depth";
    return;
  }
  if (f && now - f.at < 2000) {
    cv.getContext("2d").drawImage(f.img, 0, 0, cv.width, cv.height);
    $("camera-tag").textContent = `robot camera · ${Math.round(f.age_ms + now - f.at)} ms old`;
    $("camera-tag").dataset.source = "robot";
  } else if (state.telemetry && now - (drawCamera.last || 0) > 66) {
    drawCamera.last = now;
    camera.render(state.telemetry.pose, (state.mission && state.mission.objects) || []);
    $("camera-tag").textContent = f ? "rendered view (no frame for 2 s)" : "rendered view";
    $("camera-tag").dataset.source = "rendered";
  }
}
