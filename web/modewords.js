// The words of a change of mode and of auto mode's progress (modes.js shows them). Pure: no
// DOM, no imports, so node tests it (tests/peers/modes.test.mjs).

// Seconds without progress before the Auto card says so.
export const SAY_STUCK_S = 1.5;

export const HOW = { keys: "the keys", stick: "the joystick", pad: "the browser gamepad" };

// The change `c` as the page of client `me` says it; `how`: what that page drove with when
// it took over ("the keys").
export function announcement(c, me, how) {
  if (!c) return null;
  let text = c.text;
  if (c.actor && c.by != null && c.by === me) {
    text = text.replace(c.actor, "you");
    if (c.cause === "takeover" && how) text = text.replace("you took over", `you took over with ${how}`);
  }
  return text;
}

// What kind of change, for its colour: auto on, auto ended, a failure, assist on or off.
export function kindOf(c) {
  if (c.cause === "failed" || c.cause === "no_path") return "failed";
  if (c.to === "auto") return "auto";
  if (c.from === "auto") return "ended";
  return c.to === "assist" ? "assist-on" : "assist-off";
}

// The Auto card's live line while auto drives (`plan`: the plan message, `p`: telemetry's
// progress), or null.
export function progressText(plan, p) {
  if (!plan || plan.status !== "driving" || !p) return null;
  const stuck = p.no_progress_s >= SAY_STUCK_S
    ? ` · no progress for ${Math.floor(p.no_progress_s)} s (AUTO stops at ${Math.round(p.limit_s)} s)`
    : "";
  return `driving: ${p.to_go_m.toFixed(1)} m to go${stuck}`;
}
