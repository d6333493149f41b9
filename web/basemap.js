// The terrain file's picture under the map, rendered once into an offscreen canvas: shaded
// relief, contour lines, material regions and obstacles at a fixed pixels-per-cell, y
// flipped (map.js transforms it each frame and draws what moves over it).

import { CONTOUR, INDEX_CONTOUR, niceStep, shade, tint } from "./relief.js";

export const MATERIAL_COLOURS = {
  asphalt: "#4b4f55",
  concrete: "#9aa0a6",
  vinyl: "#c8ad7f",
  "artificial-turf": "#2f9e4f",
  "grass-gravel": "#8f9b55",
  gravel: "#a29a8c",
  mud: "#7a5632",
  tarp: "#4a6fa5",
};

// Relief, contours, regions and obstacles at a fixed pixels-per-cell, y flipped. With a
// live map: nothing of the terrain file (the robot knows only what it saw), or with
// `prior+live` its regions and obstacles alone, over the live map.
// Returns the picture (`base`, null on a live map), its contour interval (m, or null) and
// its scale (`pxPerM`, null on a live map).
export function baseOf(terrain, heights, mode) {
  const h = (i, j) => heights[j * terrain.nx + i];
  if (mode === "live") return { base: null, contourStep: null, pxPerM: null };
  const overlayOnly = mode === "prior+live";
  const t = terrain;
  const { nx, ny, resolution: res } = t;
  const k = Math.max(2, Math.min(8, Math.round(1400 / Math.max(nx, ny))));
  const W = (nx - 1) * k + 1, H = (ny - 1) * k + 1;
  const base = document.createElement("canvas");
  base.width = W;
  base.height = H;
  const g = base.getContext("2d");
  const [lo, hi] = t.height_range;
  const span = Math.max(hi - lo, 1e-6);

  // Shaded relief at grid resolution, then scaled up smoothly.
  const relief = document.createElement("canvas");
  relief.width = nx;
  relief.height = ny;
  const rg = relief.getContext("2d");
  const img = rg.createImageData(nx, ny);
  for (let j = 0; j < ny && !overlayOnly; j++) {
    for (let i = 0; i < nx; i++) {
      const dzdx = (h(Math.min(i + 1, nx - 1), j) - h(Math.max(i - 1, 0), j)) / (2 * res);
      const dzdy = (h(i, Math.min(j + 1, ny - 1)) - h(i, Math.max(j - 1, 0))) / (2 * res);
      const c = tint((h(i, j) - lo) / span);
      const s = shade(dzdx, dzdy);
      const p = ((ny - 1 - j) * nx + i) * 4;
      img.data[p] = Math.min(255, c[0] * s);
      img.data[p + 1] = Math.min(255, c[1] * s);
      img.data[p + 2] = Math.min(255, c[2] * s);
      img.data[p + 3] = 255;
    }
  }
  rg.putImageData(img, 0, 0);
  g.imageSmoothingEnabled = true;
  if (!overlayOnly) g.drawImage(relief, 0, 0, W, H);

  const px = (x) => ((x - t.origin[0]) / res) * k;
  const py = (y) => H - 1 - ((y - t.origin[1]) / res) * k;

  // Material regions: a translucent wash and a dashed outline.
  for (const r of t.regions) {
    g.beginPath();
    r.polygon.forEach(([x, y], n) => (n ? g.lineTo(px(x), py(y)) : g.moveTo(px(x), py(y))));
    g.closePath();
    const col = MATERIAL_COLOURS[r.material] || "#888";
    g.globalAlpha = 0.28;
    g.fillStyle = col;
    g.fill();
    g.globalAlpha = 0.9;
    g.setLineDash([6, 4]);
    g.lineWidth = 1.5;
    g.strokeStyle = col;
    g.stroke();
    g.setLineDash([]);
    g.globalAlpha = 1;
  }

  // Contours by marching squares; every fifth line is an index contour.
  const contourStep = hi - lo < 0.01 || overlayOnly ? null : niceStep(span, 14);
  const first = contourStep ? Math.ceil(lo / contourStep) : 1;
  const last = contourStep ? Math.floor(hi / contourStep) : 0;
  for (let c = first; c <= last; c++) {
    const level = c * contourStep;
    const index = c % 5 === 0;
    const style = index ? INDEX_CONTOUR : CONTOUR;
    g.strokeStyle = style.colour;
    g.lineWidth = style.width;
    g.beginPath();
    for (let j = 0; j < ny - 1; j++) {
      for (let i = 0; i < nx - 1; i++) {
        const a = h(i, j), b = h(i + 1, j), cc = h(i + 1, j + 1), d = h(i, j + 1);
        const pts = [];
        const edge = (h1, h2, x1, y1, x2, y2) => {
          if ((h1 < level) !== (h2 < level)) {
            const f = (level - h1) / (h2 - h1);
            pts.push([x1 + (x2 - x1) * f, y1 + (y2 - y1) * f]);
          }
        };
        edge(a, b, i, j, i + 1, j);
        edge(b, cc, i + 1, j, i + 1, j + 1);
        edge(cc, d, i + 1, j + 1, i, j + 1);
        edge(d, a, i, j + 1, i, j);
        for (let q = 0; q + 1 < pts.length; q += 2) {
          g.moveTo(pts[q][0] * k, H - 1 - pts[q][1] * k);
          g.lineTo(pts[q + 1][0] * k, H - 1 - pts[q + 1][1] * k);
        }
      }
    }
    g.stroke();
  }

  // Obstacles: dark boxes with a light rim.
  for (const o of t.obstacles) {
    const [cx, cy] = o.center;
    const [sx, sy] = o.size;
    g.save();
    g.translate(px(cx), py(cy));
    g.rotate(-o.yaw);
    g.fillStyle = "#2b2f36";
    g.strokeStyle = "#c9d1da";
    g.lineWidth = 1;
    g.fillRect((-sx / 2 / res) * k, (-sy / 2 / res) * k, (sx / res) * k, (sy / res) * k);
    g.strokeRect((-sx / 2 / res) * k, (-sy / 2 / res) * k, (sx / res) * k, (sy / res) * k);
    g.restore();
  }
  return { base, contourStep, pxPerM: k / res };
}
