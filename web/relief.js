// The topographic map's look, shared by the terrain file's map (map.js) and the live map
// (livemap.js): hypsometric tint, hillshade and contour styles, so that both read alike.
// Pure: no DOM.

export function niceStep(span, target) {
  const raw = span / target;
  const mag = Math.pow(10, Math.floor(Math.log10(raw)));
  for (const m of [1, 2, 2.5, 5, 10]) if (raw <= m * mag) return m * mag;
  return 10 * mag;
}

// Hypsometric tint from low (dark olive) to high (sand), as on a topographic map.
export const TINT_STOPS = [[0, [62, 84, 72]], [0.35, [104, 122, 86]], [0.7, [160, 150, 108]], [1, [206, 190, 150]]];

export function tint(f) {
  const stops = TINT_STOPS;
  if (!(f > 0)) return stops[0][1];
  for (let k = 1; k < stops.length; k++) {
    if (f <= stops[k][0]) {
      const [a, ca] = stops[k - 1], [b, cb] = stops[k];
      const t = (f - a) / (b - a);
      return ca.map((c, i) => c + (cb[i] - c) * t);
    }
  }
  return stops[stops.length - 1][1];
}

// Light from the north-west, 40 degrees up.
const LIGHT = [-0.55, 0.55, 0.63];
const LN = Math.hypot(...LIGHT);

// The brightness factor of ground with slopes dz/dx, dz/dy (0.45 in full shadow).
export function shade(dzdx, dzdy) {
  const nn = Math.hypot(dzdx, dzdy, 1);
  const s = Math.max(0, (-dzdx * LIGHT[0] - dzdy * LIGHT[1] + LIGHT[2]) / (nn * LN));
  return 0.45 + 0.75 * s;
}

// Contour lines: every fifth is an index contour.
export const CONTOUR = { colour: "rgba(40,26,10,0.38)", width: 0.8 };
export const INDEX_CONTOUR = { colour: "rgba(40,26,10,0.75)", width: 1.4 };
