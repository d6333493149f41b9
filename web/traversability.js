// The traversability network's verdict on the metre straight ahead (seed 4.6), one
// `traversability` message per depth frame: the "ahead" gauge under the camera view
// (clear or blocked, the network's probability against its threshold, what physics says of
// the same drive, a marker when the two disagree), grey "no depth" once no verdict has come
// for STALE_MS, grey "can't see ahead" when the image was unusable (too few returns); the
// map tints the ground it judged (map.js drawTraversability).

import { $, state } from "./state.js";
import { map } from "./views.js";

// Verdicts come about 10 times a second (one per depth frame).
export const STALE_MS = 1500;

// What the page knows (window.tracksight.traversability): the last message, when it came
// (page clock), how many came, whether the gauge shows them as stale.
export const traversability = {
  last: null,
  at: null,
  count: 0,
  stale: true,
  receive: onTraversability,
  update: updateAhead,
};

export function onTraversability(msg, now = performance.now()) {
  traversability.last = msg;
  traversability.at = now;
  traversability.count++;
  $("ahead").title = `Network: ${Math.round(msg.probability * 100)}% that the robot gets 1 m straight ahead ` +
    `(threshold ${Math.round(msg.threshold * 100)}%), ${msg.inference_ms.toFixed(1)} ms per frame, ` +
    `${msg.frames} frames judged, ${msg.dropped} skipped`;
  updateAhead(now);
}

const physicsText = (m) =>
  m.physics === "blocked" && m.physics_failure ? `physics: blocked (${m.physics_failure.replaceAll("_", " ")})` : `physics: ${m.physics}`;

function set(id, text) {
  const el = $(id);
  if (el.textContent !== text) el.textContent = text;
}

// The gauge and the map's tint as of `now`; a replay keeps its last verdict while paused.
export function updateAhead(now = performance.now()) {
  const tr = traversability;
  const m = tr.last;
  tr.stale = !m || (!state.replay && now - tr.at > STALE_MS);
  const gauge = $("ahead");
  // An image that returned almost nothing (pressed against a wall, blinded) judges nothing:
  // greyed out, no tint on the map.
  const blind = !tr.stale && m.usable === false;
  map.setTraversability(tr.stale || blind ? null : m);
  if (blind) {
    gauge.dataset.state = "unusable";
    set("ahead-verdict", "Can't see ahead");
    set("ahead-pct", "—");
    set("ahead-physics", `depth image unusable: ${Math.round(m.returns * 100)} % of it returned · ${physicsText(m)}`);
    $("ahead-bar").style.width = "0";
    $("ahead-disagree").hidden = true;
    return;
  }
  if (tr.stale) {
    gauge.dataset.state = "stale";
    set("ahead-verdict", "no depth");
    set("ahead-pct", "—");
    set("ahead-physics", m ? `no verdict for ${((now - tr.at) / 1000).toFixed(1)} s` : "waiting for the depth camera");
    $("ahead-bar").style.width = "0";
    $("ahead-disagree").hidden = true;
    return;
  }
  const pct = Math.round(m.probability * 100);
  gauge.dataset.state = m.traversable ? "clear" : "blocked";
  set("ahead-verdict", m.traversable ? "Clear ahead" : "Blocked ahead");
  set("ahead-pct", `${pct}%`);
  set("ahead-physics", physicsText(m));
  $("ahead-bar").style.width = `${pct}%`;
  $("ahead-threshold").style.left = `${Math.round(m.threshold * 100)}%`;
  $("ahead-disagree").hidden = m.agree !== false;
}
