// How sure the Terrain card may sound: a label whose score is below MIN_SCORE is shown as
// uncertain ("asphalt?"), and the trail is not coloured by a guess. Pure: node tests it.

export const MIN_SCORE = 0.6;

// { label, sure, score } for a `terrain_class` message: `label` is what to colour the
// trail by (null when unsure or unnamed), `sure` whether to say it as fact.
export function terrainVerdict(msg, min = MIN_SCORE) {
  const label = msg && msg.label;
  if (!label) return { label: null, sure: false, score: null };
  if (label === "unfamiliar") return { label, sure: true, score: null };
  const score = msg.scores && typeof msg.scores[label] === "number" ? msg.scores[label] : null;
  const sure = score == null || score >= min;
  return { label: sure ? label : null, sure, score };
}
