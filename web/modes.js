// Modes, said (issue 43, item 6). From the server's `mode` message (the latest change:
// from, to, why, by whom, in words) and auto mode's live progress in telemetry:
//   - the announcement in the top bar: every change of mode for ANNOUNCE_S seconds of the
//     server's clock, one at a time (the newest replaces the one on show), on every page;
//     "you" on the page of whoever made it ("you took over with the keys");
//   - the Auto card: the distance to go and the seconds without progress, live;
//   - a failed drive in the banner (what happened, what to do) until the operator drives by
//     hand, a new change of mode comes, or FAILURE_S seconds pass;
//   - the assist box in auto mode: ticked when assist comes back after it.
// The words are modewords.js's.

import { $, state } from "./state.js";
import { map } from "./views.js";
import { HOW, SAY_STUCK_S, announcement, kindOf, progressText } from "./modewords.js";

export const ANNOUNCE_S = 6;
export const FAILURE_S = 60;

// The server's clock now, as this page reckons it from the latest telemetry.
function serverNow() {
  const t = state.telemetry;
  if (!t || t.t == null) return null;
  return t.t + (state.replay ? 0 : (performance.now() - state.lastTelemetryAt) / 1000);
}

export function onMode(msg) {
  const c = msg.change || null;
  if (c && (!state.modeChange || state.modeChange.seq !== c.seq)) {
    state.modeChangeHow = c.cause === "takeover" && c.by === state.clientId ? HOW[state.driveWith] : null;
  }
  state.modeChange = c;
  updateModes();
}

// The top bar's announcement, now (the frame loop calls it).
export function updateModes() {
  const el = $("mode-announce");
  const c = state.modeChange, now = serverNow();
  const age = c && now != null ? now - c.t : Infinity;
  const show = !state.replay && state.connected && age < ANNOUNCE_S;
  if (show) {
    const text = announcement(c, state.clientId, state.modeChangeHow);
    if (el.textContent !== text) el.textContent = text;
    el.dataset.kind = kindOf(c);
  }
  if (el.hidden === show) {
    el.hidden = !show;
    // The top bar's height changed: so did the map's.
    map.resize();
  }
}

// A failed drive, for the banner: "AUTO stopped: what happened — what to do", or null.
export function autoFailure() {
  const c = state.modeChange, plan = state.plan, now = serverNow();
  if (!c || (c.cause !== "failed" && c.cause !== "no_path") || now == null || state.replay) return null;
  if (now - c.t > FAILURE_S || state.failureSeen === c.seq) return null;
  if (!plan || (plan.status !== "failed" && plan.status !== "no_path")) return null;
  return `AUTO stopped: ${plan.message}${plan.advice ? ` — ${plan.advice}` : ""}`;
}

// Each telemetry message: the Auto card's progress, the assist box in auto mode, and a
// failure banner withdrawn once the operator drives by hand.
export function onTelemetryModes(t) {
  const plan = state.plan;
  const live = progressText(plan, t.progress);
  const el = $("plan-status");
  if (live) {
    const rest = plan.message.replace(/^driving: /, "");
    el.textContent = `${live} · ${rest}`;
  }
  el.dataset.stuck = String(!!live && t.progress.no_progress_s >= SAY_STUCK_S);
  // In auto mode the box says whether assist comes back when auto ends.
  if (t.mode === "auto" && document.activeElement !== $("assist")) $("assist").checked = t.resume_mode === "assist";
  const c = state.modeChange;
  const byHand = (t.cmd_source === "operator" || t.cmd_source === "assist" || t.cmd_source === "assist_wait")
    && (Math.abs(t.cmd_requested.v) > 0.05 || Math.abs(t.cmd_requested.w) > 0.05);
  if (c && byHand && state.failureSeen !== c.seq && autoFailure()) state.failureSeen = c.seq;
}

// The plan message: the Auto card's status (a failure with what to do).
export function onPlanModes(msg) {
  if (msg.status === "idle") return;
  $("plan-status").textContent = msg.advice ? `${msg.message} — ${msg.advice}` : msg.message;
}
