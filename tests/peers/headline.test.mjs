// The dashboard's alert headline (web/headline.js), run by node from `cargo test`
// (tests/web.rs). Loaded from its source as a module, as the browser loads it.
import assert from "node:assert/strict";
import { readFileSync } from "node:fs";
import { test } from "node:test";

const src = readFileSync(new URL("../../web/headline.js", import.meta.url), "utf8");
const headlineModule = await import(`data:text/javascript,${encodeURIComponent(src)}`);
const { describe, phrase } = headlineModule;

test("the present is said as the present, the belly on the ground as ground contact", () => {
  assert.match(describe("collision", "obstacle", 0.0), /IN CONTACT<\/b> with an obstacle now/);
  assert.match(describe("collision", "near", 0.0), /TOO CLOSE<\/b> to an obstacle now/);
  assert.match(describe("collision", "near", 1.2), /COLLISION<\/b> predicted in 1.2 s/);
  assert.match(describe("collision", "ground", 0.0), /BELLY ON THE GROUND<\/b> now/);
  assert.match(describe("tipover", null, 0.05), /TIPPED<\/b> past the limit now/);
  assert.match(describe("collision", "obstacle", 1.24), /COLLISION<\/b> predicted in 1.2 s/);
  assert.match(describe("collision", "ground", 2.0), /BELLY ON THE GROUND \(high centering\)<\/b> predicted in 2.0 s/);
  assert.doesNotMatch(describe("collision", "ground", 0.0), /COLLISION/);
});

test("a failure's phrase names the belly on the ground", () => {
  assert.equal(phrase({ kind: "collision", contact: "ground" }), "belly on the ground");
  assert.equal(phrase({ kind: "collision", contact: "obstacle" }), "collision");
  assert.equal(phrase({ kind: "off_map", contact: null }), "off map");
});

const assistSrc = readFileSync(new URL("../../web/assist.js", import.meta.url), "utf8");
const { assistText } = await import(`data:text/javascript,${encodeURIComponent(assistSrc)}`);

test("assist says what it does to the command", () => {
  const t = (cmd, op, source = "assist", mode = "assist") => ({ mode, cmd_source: source, cmd: { v: cmd[0], w: cmd[1] }, cmd_operator: { v: op[0], w: op[1] } });
  assert.equal(assistText(t([0.2, 0], [0.5, 0])), "ASSIST: slowing to 40 %");
  assert.equal(assistText(t([0.2, -0.4], [0.5, 0])), "ASSIST: slowing to 40 %, steering right");
  assert.equal(assistText(t([0.5, 0.3], [0.5, 0])), "ASSIST: steering left");
  assert.equal(assistText(t([0, 0], [0.5, 0])), "ASSIST: stopping, back out to get clear");
  assert.equal(assistText(t([0, 0], [-0.3, 0])), "ASSIST: stopping");
  assert.equal(assistText(t([-0.3, 0], [-0.3, 0.4])), "ASSIST: backing out straight");
  assert.equal(assistText(t([0.5, 0], [0.5, 0], "operator")), "ASSIST on: your command is safe");
  assert.equal(assistText(t([0.5, 0], [0.5, 0], "operator", "manual")), null);
  assert.equal(assistText(t([0, 0], [0.5, 0], "assist_wait")), "ASSIST: checking your command, holding still");
  assert.equal(assistText(t([0.3, 0], [0.5, 0], "assist_wait")), "ASSIST: checking your command, holding the last safe one");
});

test("a prediction is current while fresh and of the command in force; in auto, of one close to it", () => {
  const { predictionCurrent, FRESH_MS } = headlineModule;
  const p = { cmd: { v: 0.4, w: 0.1 } };
  const manual = { mode: "manual", cmd_operator: { v: 0.4, w: 0.1 } };
  assert.equal(predictionCurrent(p, manual, 100), true);
  assert.equal(predictionCurrent(p, manual, FRESH_MS + 1), false);
  assert.equal(predictionCurrent(p, manual, FRESH_MS + 1, true), true, "a replay's clock is the recording's");
  assert.equal(predictionCurrent(p, { ...manual, cmd_operator: { v: 0.45, w: 0.1 } }, 100), false);
  const auto = { mode: "auto", cmd_operator: { v: 0.45, w: 0.25 } };
  assert.equal(predictionCurrent(p, auto, 100), true);
  assert.equal(predictionCurrent(p, { ...auto, cmd_operator: { v: 0.0, w: 0.1 } }, 100), false);
  assert.equal(predictionCurrent(null, manual, 0), false);
  // A prediction from a state newer than the telemetry on show is ahead of it, not stale.
  const ahead = { t: 5.02, cmd: { v: 0.3, w: 0 } };
  assert.equal(predictionCurrent(ahead, { ...manual, t: 5.0 }, 10), true);
  assert.equal(predictionCurrent(ahead, { ...manual, t: 5.1 }, 10), false);
});

const terrainSrc = readFileSync(new URL("../../web/terrainlabel.js", import.meta.url), "utf8");
const { terrainVerdict, unfamiliarReason } = await import(`data:text/javascript,${encodeURIComponent(terrainSrc)}`);

test("a terrain label below 60 % is a question, not a colour", () => {
  const msg = (label, score) => ({ label, scores: { asphalt: score, vinyl: 1 - score } });
  assert.deepEqual(terrainVerdict(msg("asphalt", 0.9)), { label: "asphalt", name: "asphalt", sure: true, score: 0.9 });
  assert.deepEqual(terrainVerdict(msg("asphalt", 0.55)), { label: null, name: "asphalt", sure: false, score: 0.55 });
  assert.equal(terrainVerdict({ label: "unfamiliar", scores: { asphalt: 0.3 } }).label, "unfamiliar");
  assert.equal(terrainVerdict({ label: null, scores: {} }).label, null);
});

test("terrains the model cannot tell apart are named together with their summed score", () => {
  const pair = ["artificial-turf", "grass-gravel"];
  const msg = { label: "grass-gravel", alike: pair, score: 0.85, scores: { "artificial-turf": 0.4, "grass-gravel": 0.45, asphalt: 0.15 } };
  assert.deepEqual(terrainVerdict(msg), { label: "artificial-turf or grass-gravel", name: "artificial-turf or grass-gravel", sure: true, score: 0.85 });
  // Alone, grass-gravel's 45 % would be a question; the pair's 85 % is not.
  assert.equal(terrainVerdict({ ...msg, alike: undefined, score: undefined }).sure, false);
  assert.equal(terrainVerdict({ ...msg, score: 0.5 }).label, null);
  assert.equal(terrainVerdict({ ...msg, score: 0.5 }).name, "artificial-turf or grass-gravel");
});

test("an unfamiliar label says whether the ground or the motion was unlike training", () => {
  const ground = { slope_deg: 9.2, unevenness: 0.01, max_slope_deg: 4.1, max_unevenness: 0.045 };
  assert.match(unfamiliarReason({ ground, distance: 0.5, threshold: 2 }), /Steeper ground .*9\.2° > 4\.1°/);
  const bumpy = { ...ground, slope_deg: 1, unevenness: 0.08 };
  assert.match(unfamiliarReason({ ground: bumpy }), /More uneven ground .*0\.080 > 0\.045/);
  assert.match(unfamiliarReason({ ground: { ...ground, slope_deg: 1 }, distance: 3.2, threshold: 2.1 }), /Unlike every known terrain \(distance 3\.2 > 2\.1\)/);
  assert.match(unfamiliarReason({ distance: 3.2, threshold: 2.1 }), /distance 3\.2/);
});
