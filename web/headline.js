// The alert's headline: it speaks of the present ("in contact with an obstacle") when the
// failure is now, of the future ("collision predicted in 1.2 s") otherwise. It says the
// server's call as it is: the one rule with hysteresis (server/runtime/verdict.rs) keeps
// a verdict steady, for the card, the map, the banner and the rumble alike, so the page
// holds nothing of its own. Pure: no DOM, so node can test it (tests/peers/headline.test.mjs).

// A failure this close is happening now, not predicted.
export const NOW_S = 0.15;

// What to call a failure: kind and, for a collision, what the hull touches.
export function name(kind, contact) {
  if (kind === "collision") return contact === "ground" ? "BELLY ON THE GROUND" : "COLLISION";
  return { tipover: "TIP-OVER", stuck: "STUCK", off_map: "OFF MAP" }[kind] || String(kind).toUpperCase();
}

// A failure as a phrase: "collision", "belly on the ground", "off map".
export function phrase(f) {
  return f.kind === "collision" && f.contact === "ground" ? "belly on the ground" : f.kind.replace("_", " ");
}

// The headline's text for a failure `kind` (`contact` for a collision) `ttf` s away.
export function describe(kind, contact, ttf) {
  if (ttf != null && ttf <= NOW_S) {
    if (kind === "collision") {
      if (contact === "ground") return "<b>BELLY ON THE GROUND</b> now: the hull rests on the terrain (high centering)";
      if (contact === "near") return "<b>TOO CLOSE</b> to an obstacle now: within the safety margin";
      return "<b>IN CONTACT</b> with an obstacle now";
    }
    if (kind === "tipover") return "<b>TIPPED</b> past the limit now";
    if (kind === "stuck") return "<b>STUCK</b> now: commanded but not moving";
    if (kind === "off_map") return "<b>OFF THE MAP</b> now";
  }
  const what = kind === "collision" && contact === "ground" ? "BELLY ON THE GROUND (high centering)" : name(kind, contact);
  return `<b>${what}</b> predicted in ${ttf == null ? "?" : ttf.toFixed(1)} s`;
}

// Whether prediction `p`'s verdict of the moment is a failure: the server's call (the
// ensemble's share with hysteresis) where it sends one, else the nominal verdict.
export function callFails(p) {
  const v = p.call ? p.call.verdict : p.verdict;
  return v !== "ok" && v !== "unknown" && (p.call != null || p.failure != null);
}

// A prediction older than this (ms, page clock) no longer judges what the robot does.
export const FRESH_MS = 600;

// Whether prediction `p` judges what telemetry `t` says is in force, `ageMs` after it came:
// fresh, and of the command in force. In auto mode the follower's command changes at every
// measurement, so a fresh prediction of a command close to it (0.1 m/s, 0.3 rad/s) still
// judges the drive; otherwise it must be of the operator's command exactly. In a replay the
// recording decides what is current, not this page's clock.
export function predictionCurrent(p, t, ageMs, replay = false) {
  if (!p || !t || !p.cmd) return false;
  if (!replay && ageMs > FRESH_MS) return false;
  // Telemetry goes out at 30 Hz, a prediction as soon as it is made: one that started from
  // a state newer than the telemetry on show is ahead of it, not stale.
  if (p.t != null && t.t != null && p.t > t.t) return true;
  const judged = t.cmd_operator || t.cmd;
  const dv = Math.abs(p.cmd.v - judged.v), dw = Math.abs(p.cmd.w - judged.w);
  if (t.mode === "auto") return dv <= 0.1 && dw <= 0.3;
  return dv <= 1e-6 && dw <= 1e-6;
}
