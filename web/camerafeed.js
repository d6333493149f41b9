// The Camera card: fetching the robot's own frames when its link sends them (one at a
// time, of the camera shown), and drawing the newest, or the view rendered from the terrain
// when there is none. With a rear camera (frames named "rear": the embedded robot renders
// one), the card shows it while the robot reverses, mirrored like a car's reversing camera
// and labelled "REAR camera", and the front view again when it drives forward; the operator
// can pin either with the toggle on the picture.

import { $, LIVE_ONLY, state } from "./state.js";
import { camera } from "./views.js";
import { TOKEN } from "./connection.js";

// A camera whose last frame is older than this is gone (its frames no longer drawn, the
// rear camera no longer offered).
const FRAME_FRESH_MS = 2000;
// Driving backwards (m/s, commanded or measured) below this shows the rear camera, forwards
// above the opposite shows the front one; between the two the card keeps what it shows.
const REVERSING_MPS = 0.05;

// Per camera name: the latest note {seq, age_ms, at (page clock)} and the frame drawn
// {img, at, age_ms}.
const notes = {};
const frames = {};
const fetching = new Set();
let shown = "front"; // the camera the card shows, by the rule or the operator's pin
let reversing = false; // the last clear direction of travel: backwards
let pin = "auto"; // "auto" | "front" | "rear"

async function fetchCamera(name, seq) {
  if (fetching.has(name)) return; // one at a time: a slow page skips frames instead of queueing them
  fetching.add(name);
  try {
    const q = `camera=${encodeURIComponent(name)}&seq=${seq}${TOKEN ? `&token=${encodeURIComponent(TOKEN)}` : ""}`;
    const r = await fetch(`/api/camera.jpg?${q}`, { cache: "no-store" });
    if (r.ok) {
      const age = Number(r.headers.get("x-frame-age-ms") || (notes[name] && notes[name].age_ms) || 0);
      const bmp = await createImageBitmap(await r.blob());
      frames[name] = { img: bmp, at: performance.now(), age_ms: age };
      if (name === "front") state.camera = frames[name];
    }
  } catch {
    // a frame that does not decode is skipped
  } finally {
    fetching.delete(name);
  }
}

/// Called with each `camera` note: the shown camera's new frame is fetched.
export function fetchFrame(msg) {
  const name = msg.camera || "front";
  notes[name] = { seq: msg.seq, age_ms: msg.age_ms, at: performance.now() };
  if (name === shown) fetchCamera(name, msg.seq);
}

const fresh = (name, now) => notes[name] && now - notes[name].at < FRAME_FRESH_MS;

// The operator's toggle: auto (the rear camera while reversing), front, rear, auto, ...
const pick = $("camera-pick");
const PICK_TITLE = {
  auto: "Camera: auto, the rear camera while reversing (click to pin the front camera)",
  front: "Camera: pinned to the front (click to pin the rear camera)",
  rear: "Camera: pinned to the rear, mirrored (click for auto)",
};
pick?.addEventListener("click", () => {
  pin = { auto: "front", front: "rear", rear: "auto" }[pin];
  pick.textContent = pin;
  pick.title = PICK_TITLE[pin];
  pick.setAttribute("aria-pressed", String(pin !== "auto"));
});

// Which camera to show: the pin, else the rear one while reversing (if there is one).
function choose(now) {
  const t = state.telemetry;
  if (t) {
    const cmd = (t.cmd && t.cmd.v) || 0, meas = (t.twist && t.twist.v) || 0;
    // The command says where the robot is going; the measured motion when it says nothing.
    const v = Math.abs(cmd) > REVERSING_MPS ? cmd : meas;
    if (v < -REVERSING_MPS) reversing = true;
    else if (v > REVERSING_MPS) reversing = false;
  }
  const rear = fresh("rear", now);
  if (pick) {
    pick.hidden = !rear && pin === "auto";
  }
  if (pin !== "auto") return pin;
  return rear && reversing ? "rear" : "front";
}

// The first of `texts` that fits in the tag without being cut (the card is narrow on a
// phone); looked at again only when the texts or the tag's room change.
function label(tag, texts, source) {
  tag.dataset.source = source;
  if (texts.length === 1) {
    tag.textContent = texts[0];
    delete tag.dataset.fit;
    return;
  }
  const key = `${texts.join("|")}@${tag.parentElement.clientWidth}`;
  if (tag.dataset.fit === key) return;
  tag.dataset.fit = key;
  for (const t of texts) {
    tag.textContent = t;
    if (tag.scrollWidth <= tag.clientWidth + 0.5) break;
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
  const tag = $("camera-tag");
  const now = performance.now();
  const want = choose(now);
  if (want !== shown) {
    shown = want;
    // The newest frame of the camera now shown, without waiting for its next note.
    if (notes[want]) fetchCamera(want, notes[want].seq);
    cv.setAttribute("aria-label", want === "rear" ? "The view from the robot's rear camera, mirrored" : "The view from the robot's camera");
  }
  if (depthButton && depthButton.getAttribute("aria-pressed") === "true") {
    if (!depthFrame || now - depthFrame.at > 200) fetchDepth();
    const ctx = cv.getContext("2d");
    if (depthFrame) {
      ctx.imageSmoothingEnabled = false;
      ctx.drawImage(depthFrame.img, 0, 0, cv.width, cv.height);
    }
    label(tag, [depthFrame ? "depth · near red, far blue" : "depth · waiting"], "depth");
    return;
  }
  if (shown === "rear") {
    const f = frames.rear;
    const ctx = cv.getContext("2d");
    if (f && now - f.at < FRAME_FRESH_MS) {
      // Mirrored, as a car's reversing camera: what is on the robot's left shows on the left.
      ctx.save();
      ctx.imageSmoothingEnabled = true;
      ctx.setTransform(-1, 0, 0, 1, cv.width, 0);
      ctx.drawImage(f.img, 0, 0, cv.width, cv.height);
      ctx.restore();
      const age = Math.round((f.age_ms + now - f.at) / 100) * 100;
      label(tag, [`REAR camera · mirrored · ${age} ms old`, "REAR camera · mirrored", "REAR · mirrored", "REAR"], "rear");
    } else {
      ctx.fillStyle = "#0c0f12";
      ctx.fillRect(0, 0, cv.width, cv.height);
      const said = fresh("rear", now) ? ["REAR camera · waiting", "REAR · waiting", "REAR"] : ["REAR camera · no frame for 2 s", "REAR · no frame", "REAR"];
      label(tag, said, "rear");
    }
    return;
  }
  const f = frames.front;
  if (f && now - f.at < FRAME_FRESH_MS) {
    cv.getContext("2d").drawImage(f.img, 0, 0, cv.width, cv.height);
    label(tag, [`robot camera · ${Math.round(f.age_ms + now - f.at)} ms old`], "robot");
  } else if (state.terrain && state.terrain.name === LIVE_ONLY) {
    // No terrain file: nothing to render the view from, and an invented one would lie.
    const ctx = cv.getContext("2d");
    ctx.fillStyle = "#0c0f12";
    ctx.fillRect(0, 0, cv.width, cv.height);
    label(tag, [f ? "no frame for 2 s" : "no camera image from the robot", "no camera image"], "rear");
  } else if (state.telemetry && now - (drawCamera.last || 0) > 66) {
    drawCamera.last = now;
    camera.render(state.telemetry.pose, (state.mission && state.mission.objects) || []);
    label(tag, [f ? "rendered view (no frame for 2 s)" : "rendered view"], "rendered");
  }
}
