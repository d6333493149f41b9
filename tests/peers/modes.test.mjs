// The words of a change of mode and of auto mode's progress (web/modewords.js), run by node
// from `cargo test` (tests/web.rs). Loaded from its source as a module, as the browser does.
import assert from "node:assert/strict";
import { readFileSync } from "node:fs";
import { test } from "node:test";

const src = readFileSync(new URL("../../web/modewords.js", import.meta.url), "utf8");
const { announcement, kindOf, progressText, HOW } = await import(`data:text/javascript,${encodeURIComponent(src)}`);

const takeover = {
  seq: 3, t: 10, from: "auto", to: "assist", cause: "takeover", by: 4, by_name: null,
  text: "AUTO ended: client 4 took over · assist back on", actor: "client 4",
};

test("the page of whoever made the change says you, and how it took over", () => {
  assert.equal(announcement(takeover, 4, HOW.keys), "AUTO ended: you took over with the keys · assist back on");
  assert.equal(announcement(takeover, 4, null), "AUTO ended: you took over · assist back on");
  // Every other page names who did it.
  assert.equal(announcement(takeover, 5, HOW.keys), "AUTO ended: client 4 took over · assist back on");
  // A change nobody made (an arrival) reads the same everywhere.
  const arrived = { ...takeover, cause: "arrived", by: null, actor: null, text: "AUTO ended: arrived at (1.0, 2.0)" };
  assert.equal(announcement(arrived, 4, HOW.keys), arrived.text);
  assert.equal(announcement(null, 4), null);
});

test("each kind of change has its colour", () => {
  assert.equal(kindOf(takeover), "ended");
  assert.equal(kindOf({ from: "manual", to: "auto", cause: "goal" }), "auto");
  assert.equal(kindOf({ from: "auto", to: "manual", cause: "no_path" }), "failed");
  assert.equal(kindOf({ from: "manual", to: "assist", cause: "chosen" }), "assist-on");
  assert.equal(kindOf({ from: "assist", to: "manual", cause: "chosen" }), "assist-off");
});

test("auto's progress is live: the distance to go, and the seconds without progress", () => {
  const plan = { status: "driving", message: "driving: 15 waypoints · planning 12 ms" };
  assert.equal(progressText(plan, { to_go_m: 8.62, no_progress_s: 0.3, limit_s: 8 }), "driving: 8.6 m to go");
  assert.equal(progressText(plan, { to_go_m: 6.04, no_progress_s: 7.9, limit_s: 8 }),
    "driving: 6.0 m to go · no progress for 7 s (AUTO stops at 8 s)");
  assert.equal(progressText({ ...plan, status: "failed" }, { to_go_m: 6, no_progress_s: 8, limit_s: 8 }), null);
  assert.equal(progressText(plan, null), null);
});
