// How sure the Terrain card may sound: a label whose score is below MIN_SCORE is shown as
// uncertain ("asphalt?"), and the trail is not coloured by a guess. Terrains the model
// cannot tell apart (its `alike` groups, e.g. artificial turf and grass-gravel) are named
// together, "artificial-turf or grass-gravel", with their summed score. Pure: node tests it.

export const MIN_SCORE = 0.6;

// { label, name, sure, score } for a `terrain_class` message: `name` is what to call the
// ground (the label, or its alike terrains joined by "or"), `label` what to colour the
// trail by (the name; null when unsure or unnamed), `sure` whether to say it as fact.
export function terrainVerdict(msg, min = MIN_SCORE) {
  const label = msg && msg.label;
  if (!label) return { label: null, name: null, sure: false, score: null };
  if (label === "unfamiliar") return { label, name: label, sure: true, score: null };
  const alike = Array.isArray(msg.alike) && msg.alike.length > 1 ? msg.alike : [label];
  const name = alike.join(" or ");
  let score = typeof msg.score === "number" ? msg.score : null;
  if (score == null && msg.scores && typeof msg.scores[label] === "number") score = msg.scores[label];
  const sure = score == null || score >= min;
  return { label: sure ? name : null, name, sure, score };
}

// Why a label is unfamiliar, in words: ground steeper or more uneven than the model was
// trained on, or a motion unlike every known terrain's.
export function unfamiliarReason(msg) {
  const g = msg && msg.ground;
  if (g && g.max_slope_deg != null && g.slope_deg > g.max_slope_deg) {
    return `Steeper ground than the model was trained on (slope ${g.slope_deg.toFixed(1)}° > ${g.max_slope_deg.toFixed(1)}°): it does not guess.`;
  }
  if (g && g.max_unevenness != null && g.unevenness > g.max_unevenness) {
    return `More uneven ground than the model was trained on (${g.unevenness.toFixed(3)} > ${g.max_unevenness.toFixed(3)} rad): it does not guess.`;
  }
  const d = msg && typeof msg.distance === "number" ? msg.distance.toFixed(1) : "?";
  const t = msg && typeof msg.threshold === "number" ? msg.threshold.toFixed(1) : "?";
  return `Unlike every known terrain (distance ${d} > ${t}): new ground, a transition, or a fault.`;
}
