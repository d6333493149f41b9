// Predictions and alerts: the Prediction card (verdict, compute time, lead, a safer
// command; withdrawn when stale), the map's alert glow and the alert box, whether a
// prediction is still current, and the parking-sensor beeps and browser-pad rumble as a
// failure comes closer.

import { $, fix, state } from "./state.js";
import { map } from "./views.js";
import { rumbleBrowserPad } from "./drive.js";
import { NOW_S, callFails, describe, phrase, predictionCurrent } from "./headline.js";
import { ROBOT_STALE_MS } from "./status.js";

// A prediction is current while it is fresh and for the command still in force.
export function predictionStale() {
  return !predictionCurrent(state.prediction, state.telemetry, performance.now() - state.predictionAt, !!state.replay);
}

// How long the predictor may be silent (ms) before its last verdict is withdrawn: it
// answers at 10 Hz, and at once when the command changes.
export const WITHDRAW_MS = 1500;

// Why nobody can vouch for the verdict on show any more, or null: the server is gone, the
// robot's data is old, or the predictor has gone quiet. A verdict so stale is withdrawn
// ("no current prediction"), never kept greyed (DESIGN.md, Safety invariants).
export function withdrawnWhy() {
  if (state.replay || !state.prediction) return null;
  if (!state.connected) return "the server is unreachable";
  const t = state.telemetry;
  const robotAgeMs = t && state.lastTelemetryAt ? performance.now() - state.lastTelemetryAt + (t.age_ms || 0) : Infinity;
  if (robotAgeMs > ROBOT_STALE_MS) return "no current data from the robot";
  const quiet = performance.now() - state.predictionAt;
  if (quiet > WITHDRAW_MS) return `the predictor has not answered for ${(quiet / 1000).toFixed(1)} s`;
  return null;
}

// The frame loop's look: a verdict that went stale since it was shown is withdrawn now.
export function withdrawStaleVerdict() {
  if (!state.verdictWithdrawn && withdrawnWhy()) updatePrediction();
}

export function updatePrediction() {
  const withdrawn = withdrawnWhy() != null;
  state.verdictWithdrawn = withdrawn;
  const p = withdrawn ? null : state.prediction;
  map.setPrediction(p, predictionStale());
  const el = $("pred-verdict");
  if (withdrawn) {
    el.textContent = "no current prediction";
    el.dataset.verdict = "unknown";
  } else if (p && p.verdict === "unknown" && p.reason === "unmapped" && p.failure) {
    // The path enters ground the live map has not seen: not judged there.
    const t = p.failure.t;
    el.textContent = t <= NOW_S
      ? "UNMAPPED ground here: the map has not seen it"
      : `UNMAPPED ground ahead in ${t.toFixed(1)} s: the map has not seen it`;
    el.dataset.verdict = "unmapped";
  } else if (p && callFails(p)) {
    // One verdict per moment: the server's call (the ensemble's share, with hysteresis),
    // the same the banner, the map and the rumble show.
    const c = p.call;
    const kind = c ? c.verdict : p.verdict;
    const ttf = c ? c.time_to_failure : p.failure.t;
    const contact = p.failure && p.failure.kind === kind ? p.failure.contact : null;
    el.textContent = `${phrase({ kind, contact })} in ${ttf == null ? "?" : ttf.toFixed(1)} s${c && c.clearing ? " (clearing)" : ""}`;
    el.dataset.verdict = "fail";
  } else if (!p || (p.call ? p.call.verdict : p.verdict) === "unknown") {
    const why = p && p.reason === "no_ground" ? "no ground" : "over budget";
    el.textContent = p && p.trajectory && p.trajectory.length ? `unknown (${why})` : "no prediction";
    el.dataset.verdict = "unknown";
  } else {
    el.textContent = `safe for ${p.horizon_s.toFixed(0)} s`;
    el.dataset.verdict = "ok";
  }
  const note = (!withdrawn && p && p.call && p.call.note) || "";
  $("pred-note").textContent = note;
  $("pred-note").hidden = !note;
  $("pred-ms").textContent = p && p.compute_ms != null ? `${p.compute_ms.toFixed(1)} ms` : "—";
  const e = p && p.ensemble;
  $("pred-futures").textContent = e
    ? `${e.n}${e.n < e.requested ? ` of ${e.requested}` : ""} simulated futures: ${e.failed ? `${Math.round(e.failure_share * 100)} % fail` : "none fails"}`
    : "";
  $("pred-futures").dataset.safe = e ? String(e.safe) : "";
  const ms = (x) => (x < 10 ? x.toFixed(1) : Math.round(x).toString());
  $("pred-lead").textContent = p && p.lead_s > 0
    ? `from where the robot will be in ${ms(p.lead_s * 1000)} ms${p.delay_ms != null ? ` (link delay ${ms(p.delay_ms)} ms each way)` : ""}`
    : "";

  // The trust figure is about past predictions, checked: it stays when a verdict goes.
  updateTrust(state.prediction && state.prediction.trust);
  updateAdapted(state.prediction && state.prediction.adapted);

  const s = p && p.suggestion;
  $("pred-suggestion").textContent = s ? `safer: v ${fix(s.cmd.v)} m/s, ω ${fix(s.cmd.w)} rad/s` : "";
}

// A distance for people: centimetres under a metre.
const dist = (m) => (m < 1 ? `${Math.round(m * 100)} cm` : `${m.toFixed(1)} m`);
// A heading error in degrees, after a distance ("" when not measured).
const deg = (rad) => (rad == null ? "" : ` and ${Math.round((rad * 180) / Math.PI)}° of heading`);

// The trust figure: how far 3 s predictions landed from where the robot went (the 95th
// percentile over the last minute); amber when the model does not match the robot.
export function updateTrust(trust) {
  const el = $("pred-trust");
  const e = trust && trust.errors;
  if (!e || !e.n || e.p95_3s_m == null) {
    el.dataset.trust = "none";
    el.textContent = "accuracy: not yet measured (each prediction is checked 3 s later)";
    return;
  }
  const within = `3 s predictions land within ${dist(e.p95_3s_m)}`;
  el.dataset.trust = trust.mismatch ? "mismatch" : "ok";
  el.textContent = trust.mismatch
    ? `${within}: the model does not match this robot; calibrate`
    : `${within} (median ${dist(e.median_3s_m)}${deg(e.median_3s_heading_rad)}, ${e.n} checked)`;
  el.title = `Predictions checked against where the robot went, over the last ${Math.round(trust.window_s)} s (${e.n}; ` +
    `${trust.replayed} replayed under the commands really given): median / 95th percentile ` +
    `${dist(e.median_1s_m)} / ${dist(e.p95_1s_m)} at 1 s, ${dist(e.median_2s_m)} / ${dist(e.p95_2s_m)} at 2 s, ` +
    `${dist(e.median_3s_m)} / ${dist(e.p95_3s_m)} at 3 s.` +
    (trust.mismatch ? " Calibrate: record a drive and run tracksight calibrate (docs/calibration.md)." : "");
  // With adaptation: the same predictions by the model as it was, before / after.
  const u = trust.unadapted;
  if (u && u.n && u.median_3s_m != null) {
    el.textContent += ` · without adaptation: median ${dist(u.median_3s_m)}${deg(u.median_3s_heading_rad)}, within ${dist(u.p95_3s_m)}`;
    el.title += ` Without online adaptation, ${u.n} of them: median / 95th percentile at 3 s ` +
      `${dist(u.median_3s_m)} / ${dist(u.p95_3s_m)}.`;
  }
}

// What online adaptation learnt of the robot: how much of its commands it makes, on
// which ground (serve --adapt; absent when off).
export function updateAdapted(a) {
  const el = $("pred-adapted");
  if (!a) {
    el.hidden = true;
    el.dataset.adapted = "off";
    return;
  }
  el.hidden = false;
  const ground = a.material === "ground" ? "this ground" : a.material;
  const pct = (x) => `${Math.round(x * 100)} %`;
  const n = a.turns + a.drives;
  if (!a.ready) {
    el.dataset.adapted = "learning";
    el.textContent = `learning this robot's response on ${ground} (${n} held commands so far)`;
    return;
  }
  el.dataset.adapted = "ready";
  const said = [];
  if (a.turn_ratio != null) said.push(`turns at ${pct(a.turn_ratio)} of the commanded rate`);
  if (a.forward_ratio != null && Math.abs(a.forward_ratio - 1) >= 0.05) {
    said.push(`drives at ${pct(a.forward_ratio)} of the commanded speed`);
  }
  el.textContent = `adapted to this robot: ${said.join(", ") || "responds as the model"} on ${ground}`;
  el.title = `Learnt from ${a.turns} turns and ${a.drives} drives of held commands on ${ground}. ` +
    `The model is told ${pct(a.point_turn_gain)} of a point turn's yaw rate and ` +
    `${pct(a.arc_gains[1])} of an arc's (0.3 m/s, 0.4 rad/s) so that it moves as the robot did` +
    `${a.resets ? `; forgotten ${a.resets} time(s) on a pose jump or a new connection` : ""}.`;
}

export function updateAlert() {
  const a = state.alert;
  const wrap = $("map-wrap");
  const level = a && a.kind && a.kind !== "unknown" && !predictionStale() ? a.level : 0;
  wrap.style.setProperty("--alert", level.toFixed(2));
  wrap.dataset.alert = level >= 0.6 ? "high" : level > 0 ? "low" : "none";
  const box = $("alert");
  const failure = state.prediction && state.prediction.failure;
  const contact = failure && failure.kind === (a && a.kind) ? failure.contact : null;
  // The server's call as it is: one verdict, the card's (verdict.rs holds it steady).
  const shown = level > 0 ? { kind: a.kind, level, contact, ttf: a.time_to_failure } : null;
  if (shown) {
    box.hidden = false;
    const s = state.prediction && state.prediction.suggestion;
    const t = state.telemetry;
    const op = t ? t.cmd_operator || t.cmd : { v: 0, w: 0 };
    const hintText = s ? ` · safer: ${s.cmd.w > op.w + 0.05 ? "steer left" : s.cmd.w < op.w - 0.05 ? "steer right" : s.cmd.v <= 0 ? "stop or back off" : "slow down"}` : "";
    box.dataset.kind = shown.kind;
    const odds = a && a.probability != null && a.kind === shown.kind ? ` in ${Math.round(a.probability * 100)} % of futures` : "";
    box.innerHTML = `${describe(shown.kind, shown.contact, shown.ttf)}${odds}${hintText}<i style="width:${Math.round(shown.level * 100)}%"></i>`;
  } else {
    box.hidden = true;
  }
  sound.level = $("sound").checked ? level : 0;
  rumbleBrowserPad(level);
}

// Parking-sensor style beeps: faster as the failure comes closer. Off until asked for.
export const sound = {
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
