// The live elevation map (`serve --map live`, `prior+live`): what the robot's depth camera
// has seen, as the server streams it in `map_tiles` messages (every tile seen so far once,
// then at 2 Hz the tiles that changed). The cells are kept in one grid and drawn into one
// offscreen canvas, only the tiles of each message (and a rim around them, whose shading
// they change): seen ground in the shaded relief and contours of the terrain file's map
// (relief.js), ground never seen dark, ground a ray passed over but did not see a shade
// lighter, drops (the ground falls away there) hatched red, obstacles' faces (a step the
// robot cannot climb) light grey. Pure of the page: the map
// (map.js) draws the canvas where it belongs and the depth camera's field of view on it.

import { CONTOUR, INDEX_CONTOUR, niceStep, shade, tint } from "./relief.js";

// The wire's special heights (int16 mm).
export const UNKNOWN = -32768;
export const BELOW = -32767;
export const DROP = -32766;

// Ground never seen; ground under a ray but not seen; a drop's hatch (light, dark).
export const UNSEEN_RGB = [27, 31, 36]; // #1b1f24
export const BELOW_RGB = [37, 43, 51]; // #252b33
const DROP_RGB = [[176, 38, 38], [58, 12, 14]];
// An obstacle's face: a seen cell this much above its lowest seen neighbour, drawn light
// (the server's live world makes such a face a box: mapping::local's obstacle_step_m).
export const OBSTACLE_STEP_M = 0.12;
export const OBSTACLE_RGB = [201, 209, 218]; // #c9d1da, as the terrain file's obstacles' outline
const HATCH = 9; // hatch period (canvas pixels)
const HATCH_ON = 3;

// Contours follow the heights averaged over this many cells each side.
const SMOOTH = 2;
// Cells around a changed one whose drawing it changes (slopes and contours' averages over
// two cells each side).
const RIM = 2;
// Time a frame may spend drawing tiles (ms): a whole map's first message draws over a few
// frames rather than freezing the page.
const BUDGET_MS = 12;
// How long the first tiles wait for the terrain file's height range (it loads after
// `hello`, they come right after it) before they are drawn with a range of their own:
// else a whole prior would be drawn twice.
const SEED_WAIT_MS = 1500;

const hex = (rgb) => `#${rgb.map((c) => c.toString(16).padStart(2, "0")).join("")}`;
export const UNSEEN = hex(UNSEEN_RGB);
export const BELOW_COLOUR = hex(BELOW_RGB);

// Little-endian int16 from base64.
function decode(b64, n) {
  const s = atob(b64);
  const out = new Int16Array(n);
  for (let q = 0; q < n && 2 * q + 1 < s.length; q++) out[q] = ((s.charCodeAt(2 * q + 1) << 8) | s.charCodeAt(2 * q)) << 16 >> 16;
  return out;
}

export class LiveMap {
  constructor() {
    this.nx = 0;
    this.ny = 0;
    this.res = 0.05;
    this.origin = [0, 0];
    this.tile = 32;
    this.mm = null; // Int16Array, row-major from cell (0, 0), rows along +y
    this.canvas = null; // k pixels per cell, +y up (row 0 is the map's top, j = ny - 1)
    this.k = 2;
    this.dirty = new Map(); // "i,j" -> [i, j, w, h] still to draw
    this.hasData = null; // per tile: ever sent
    this.seedRange = null; // the terrain file's height range, for the same colours
    this.seeded = false; // whether the terrain file said its range (or has none)
    this.firstAt = null; // page time of the first message
    this.range = null; // heights the colours span (m)
    this.contourStep = null;
    this.dataLo = Infinity;
    this.dataHi = -Infinity;
    this.knownCells = 0;
    this.camera = null; // where the depth camera looked last
    this.at = null; // page time of the last message
    this.t = null; // its server time
    this.messages = 0;
  }

  // Cells seen so far, in m².
  get area() {
    return this.knownCells * this.res * this.res;
  }

  // The world rectangle the canvas covers: [left, top] and metres per canvas pixel.
  get placement() {
    return { left: this.origin[0] - this.res / 2, top: this.origin[1] + (this.ny - 0.5) * this.res, mPerPx: this.res / this.k };
  }

  // [min_x, min_y, max_x, max_y] of the cells.
  get bounds() {
    const o = this.origin, r = this.res;
    return [o[0] - r / 2, o[1] - r / 2, o[0] + (this.nx - 0.5) * r, o[1] + (this.ny - 0.5) * r];
  }

  // The terrain file's height range: the live map takes its colours while it can.
  setSeed(range) {
    const ok = range && range[1] - range[0] >= 0.3;
    this.seedRange = ok ? [range[0], range[1]] : null;
    this.seeded = true;
    this.range = null; // recomputed (and everything redrawn) at the next render
  }

  allocate(msg) {
    const [nx, ny] = msg.size;
    this.nx = nx;
    this.ny = ny;
    this.res = msg.resolution;
    this.origin = [msg.origin[0], msg.origin[1]];
    this.tile = msg.tile || 32;
    this.mm = new Int16Array(nx * ny).fill(UNKNOWN);
    this.hasData = new Uint8Array(Math.ceil(nx / this.tile) * Math.ceil(ny / this.tile));
    // Pixels per cell: a sharp map without a huge canvas (a 600 x 600 grid: 1800 px).
    this.k = Math.max(2, Math.min(8, Math.round(1800 / Math.max(nx, ny))));
    if (!this.canvas) this.canvas = document.createElement("canvas");
    this.canvas.width = nx * this.k;
    this.canvas.height = ny * this.k;
    this.ctx = this.canvas.getContext("2d");
    this.clear();
  }

  // Everything unknown again (a `full` message lists every tile seen so far).
  clear() {
    this.mm.fill(UNKNOWN);
    this.hasData.fill(0);
    this.dirty.clear();
    this.dataLo = Infinity;
    this.dataHi = -Infinity;
    this.range = null;
    this.ctx.fillStyle = UNSEEN;
    this.ctx.fillRect(0, 0, this.canvas.width, this.canvas.height);
  }

  // One `map_tiles` message: its cells into the grid, its tiles to draw at the next render.
  apply(msg) {
    const [nx, ny] = msg.size;
    const same = this.mm && nx === this.nx && ny === this.ny && msg.resolution === this.res &&
      msg.origin[0] === this.origin[0] && msg.origin[1] === this.origin[1];
    if (!same) this.allocate(msg);
    else if (msg.full) this.clear();
    const T = this.tile, tx = Math.ceil(nx / T);
    for (const t of msg.tiles || []) {
      const w = Math.min(t.w, nx - t.i), h = Math.min(t.h, ny - t.j);
      if (w <= 0 || h <= 0) continue;
      const v = decode(t.mm, t.w * t.h);
      for (let jj = 0; jj < h; jj++) {
        const row = (t.j + jj) * nx + t.i;
        for (let ii = 0; ii < w; ii++) {
          const mm = v[jj * t.w + ii];
          this.mm[row + ii] = mm;
          if (mm > DROP) {
            const z = mm / 1000;
            if (z < this.dataLo) this.dataLo = z;
            if (z > this.dataHi) this.dataHi = z;
          }
        }
      }
      this.hasData[Math.floor(t.j / T) * tx + Math.floor(t.i / T)] = 1;
      this.dirty.set(`${t.i},${t.j}`, [t.i, t.j, w, h]);
    }
    this.knownCells = msg.known_cells ?? this.knownCells;
    if (msg.camera) this.camera = msg.camera;
    this.t = msg.t;
    this.at = performance.now();
    if (this.firstAt == null) this.firstAt = this.at;
    this.messages++;
  }

  // The heights the colours span: the terrain file's range if it has one (the colours of
  // the prior map), widened with room to spare when the map sees beyond it, so that the
  // colours change (and the whole map is redrawn) seldom. True if it changed.
  updateRange() {
    const have = this.dataLo <= this.dataHi;
    let r = this.range || this.seedRange || (have ? [this.dataLo, this.dataHi] : null);
    if (!r) return false;
    if (have && (this.dataLo < r[0] - 0.02 || this.dataHi > r[1] + 0.02 || !this.range)) {
      const out = this.dataLo < r[0] - 0.02 || this.dataHi > r[1] + 0.02;
      const pad = out ? Math.max(0.2, 0.15 * (r[1] - r[0])) : 0;
      r = [Math.min(r[0], this.dataLo - (this.dataLo < r[0] ? pad : 0)), Math.max(r[1], this.dataHi + (this.dataHi > r[1] ? pad : 0))];
    }
    // Never less than half a metre: a flat patch is not painted from darkest to lightest.
    if (r[1] - r[0] < 0.5) {
      const m = (r[0] + r[1]) / 2;
      r = [m - 0.25, m + 0.25];
    }
    if (this.range && r[0] === this.range[0] && r[1] === this.range[1]) return false;
    this.range = r;
    this.contourStep = niceStep(r[1] - r[0], 14);
    return true;
  }

  // Draws what changed since the last call (within a frame's budget; the rest next frame).
  render() {
    if (!this.mm) return;
    if (!this.seeded && performance.now() - this.firstAt < SEED_WAIT_MS) return;
    if (this.updateRange()) {
      // New colours: every tile with anything in it again (the canvas keeps the old ones
      // until each is redrawn).
      const T = this.tile, tx = Math.ceil(this.nx / T);
      for (let q = 0; q < this.hasData.length; q++) {
        if (!this.hasData[q]) continue;
        const i = (q % tx) * T, j = Math.floor(q / tx) * T;
        this.dirty.set(`${i},${j}`, [i, j, Math.min(T, this.nx - i), Math.min(T, this.ny - j)]);
      }
    }
    if (!this.dirty.size) return;
    const start = performance.now();
    for (const [key, [i, j, w, h]] of this.dirty) {
      this.dirty.delete(key);
      this.drawCells(i, j, w, h);
      if (performance.now() - start > BUDGET_MS) break;
    }
  }

  // Whether everything that came is drawn.
  get drawn() {
    return !!this.mm && this.dirty.size === 0;
  }

  // The height of cell (i, j) in m, or null if it is not seen or off the grid.
  z(i, j) {
    if (i < 0 || j < 0 || i >= this.nx || j >= this.ny) return null;
    const v = this.mm[j * this.nx + i];
    return v > DROP ? v / 1000 : null;
  }

  // A seen cell's colour: tint by height, shaded by the slope (over two cells each side
  // where seen, else one: the depth camera's noise is a centimetre or two).
  cellColour(i, j, z) {
    const low = Math.min(...[[1, 0], [-1, 0], [0, 1], [0, -1]].map(([di, dj]) => this.z(i + di, j + dj) ?? z));
    if (z - low >= OBSTACLE_STEP_M) return OBSTACLE_RGB;
    const slope = (di, dj) => {
      for (const d of [2, 1]) {
        const p = this.z(i + di * d, j + dj * d), m = this.z(i - di * d, j - dj * d);
        if (p != null && m != null) return (p - m) / (2 * d * this.res);
        if (d === 1 && (p != null || m != null)) return ((p ?? z) - (m ?? z)) / this.res;
      }
      return 0;
    };
    const dzdx = slope(1, 0);
    const dzdy = slope(0, 1);
    const [lo, hi] = this.range || [z - 0.25, z + 0.25];
    const c = tint((z - lo) / Math.max(hi - lo, 1e-6));
    const s = shade(dzdx, dzdy);
    return [Math.min(255, c[0] * s), Math.min(255, c[1] * s), Math.min(255, c[2] * s)];
  }

  // Redraws cells [i, i + w) x [j, j + h) and the rim around them whose look they change.
  drawCells(i, j, w, h) {
    const { nx, ny, k, mm } = this;
    const i0 = Math.max(0, i - RIM), j0 = Math.max(0, j - RIM);
    const i1 = Math.min(nx, i + w + RIM), j1 = Math.min(ny, j + h + RIM);
    // Colours of the cells drawn and one more around (pixels blend with their neighbours).
    const ci0 = Math.max(0, i0 - 1), cj0 = Math.max(0, j0 - 1);
    const ci1 = Math.min(nx, i1 + 1), cj1 = Math.min(ny, j1 + 1);
    const cw = ci1 - ci0, ch = cj1 - cj0;
    const col = new Float32Array(cw * ch * 3);
    const seen = new Uint8Array(cw * ch);
    for (let b = cj0; b < cj1; b++) {
      for (let a = ci0; a < ci1; a++) {
        const z = this.z(a, b);
        if (z == null) continue;
        const q = (b - cj0) * cw + (a - ci0);
        seen[q] = 1;
        col.set(this.cellColour(a, b, z), q * 3);
      }
    }
    // Pixels: a pixel takes its cell's kind; a seen one blends the seen cells around it.
    const pw = (i1 - i0) * k, ph = (j1 - j0) * k;
    const img = this.ctx.createImageData(pw, ph);
    const d = img.data;
    const gy0 = (ny - j1) * k, gx0 = i0 * k;
    for (let py = 0; py < ph; py++) {
      const gy = gy0 + py;
      const jc = ny - 1 - Math.floor(gy / k); // the pixel's cell row
      const jf = (ny * k - gy - 0.5) / k - 0.5; // its position in cell rows
      const jA = Math.floor(jf), fy = jf - jA;
      for (let px = 0; px < pw; px++) {
        const gx = gx0 + px;
        const ic = Math.floor(gx / k);
        const v = mm[jc * nx + ic];
        const p = (py * pw + px) * 4;
        let r, g, bl;
        if (v > DROP) {
          const u = (gx + 0.5) / k - 0.5;
          const iA = Math.floor(u), fx = u - iA;
          let sw = 0;
          r = g = bl = 0;
          for (let dj = 0; dj < 2; dj++) {
            const cb = jA + dj - cj0;
            if (cb < 0 || cb >= ch) continue;
            const wy = dj ? fy : 1 - fy;
            for (let di = 0; di < 2; di++) {
              const ca = iA + di - ci0;
              if (ca < 0 || ca >= cw) continue;
              const q = cb * cw + ca;
              if (!seen[q]) continue;
              const wt = wy * (di ? fx : 1 - fx);
              r += col[q * 3] * wt;
              g += col[q * 3 + 1] * wt;
              bl += col[q * 3 + 2] * wt;
              sw += wt;
            }
          }
          if (sw > 0) {
            r /= sw;
            g /= sw;
            bl /= sw;
          } else {
            const q = (jc - cj0) * cw + (ic - ci0);
            [r, g, bl] = [col[q * 3], col[q * 3 + 1], col[q * 3 + 2]];
          }
        } else if (v === DROP) {
          [r, g, bl] = DROP_RGB[(gx + gy) % HATCH < HATCH_ON ? 0 : 1];
        } else {
          [r, g, bl] = v === BELOW ? BELOW_RGB : UNSEEN_RGB;
        }
        d[p] = r;
        d[p + 1] = g;
        d[p + 2] = bl;
        d[p + 3] = 255;
      }
    }
    const ctx = this.ctx;
    ctx.putImageData(img, gx0, gy0);
    this.drawContours(i0, j0, i1, j1);
  }

  // Contours over cells [i0, i1) x [j0, j1), by marching squares between cell centres,
  // where all four corners are seen; clipped to those cells' pixels. Of the heights
  // averaged over SMOOTH cells each side: the camera's centimetre of noise would draw a
  // line along a level as a scribble.
  drawContours(i0, j0, i1, j1) {
    const step = this.contourStep;
    if (!step || !this.range) return;
    const { nx, ny, k } = this;
    const ctx = this.ctx;
    const X = (a) => (a + 0.5) * k, Y = (b) => (ny - b - 0.5) * k;
    // Smoothed heights of the squares' corners: cells [si0, si1) x [sj0, sj1).
    const si0 = Math.max(0, i0 - 1), sj0 = Math.max(0, j0 - 1), si1 = Math.min(nx, i1 + 1), sj1 = Math.min(ny, j1 + 1);
    const sw = si1 - si0;
    const sm = new Float32Array(sw * (sj1 - sj0)).fill(NaN);
    for (let b = sj0; b < sj1; b++) {
      for (let a = si0; a < si1; a++) {
        if (this.z(a, b) == null) continue;
        let sum = 0, n = 0;
        for (let db = -SMOOTH; db <= SMOOTH; db++) {
          for (let da = -SMOOTH; da <= SMOOTH; da++) {
            const z = this.z(a + da, b + db);
            if (z != null) {
              sum += z;
              n++;
            }
          }
        }
        sm[(b - sj0) * sw + (a - si0)] = sum / n;
      }
    }
    const zs = (a, b) => {
      const v = sm[(b - sj0) * sw + (a - si0)];
      return Number.isNaN(v) ? null : v;
    };
    const paths = [new Path2D(), new Path2D()]; // plain, index
    for (let b = Math.max(0, j0 - 1); b < Math.min(ny - 1, j1); b++) {
      for (let a = Math.max(0, i0 - 1); a < Math.min(nx - 1, i1); a++) {
        const h00 = zs(a, b), h10 = zs(a + 1, b), h11 = zs(a + 1, b + 1), h01 = zs(a, b + 1);
        if (h00 == null || h10 == null || h11 == null || h01 == null) continue;
        const lo = Math.min(h00, h10, h11, h01), hi = Math.max(h00, h10, h11, h01);
        for (let c = Math.ceil(lo / step); c * step <= hi; c++) {
          const level = c * step;
          const pts = [];
          const edge = (ha, hb, xa, ya, xb, yb) => {
            if ((ha < level) !== (hb < level)) {
              const f = (level - ha) / (hb - ha);
              pts.push([xa + (xb - xa) * f, ya + (yb - ya) * f]);
            }
          };
          edge(h00, h10, a, b, a + 1, b);
          edge(h10, h11, a + 1, b, a + 1, b + 1);
          edge(h11, h01, a + 1, b + 1, a, b + 1);
          edge(h01, h00, a, b + 1, a, b);
          const path = paths[c % 5 === 0 ? 1 : 0];
          for (let q = 0; q + 1 < pts.length; q += 2) {
            path.moveTo(X(pts[q][0]), Y(pts[q][1]));
            path.lineTo(X(pts[q + 1][0]), Y(pts[q + 1][1]));
          }
        }
      }
    }
    ctx.save();
    ctx.beginPath();
    ctx.rect(i0 * k, (ny - j1) * k, (i1 - i0) * k, (j1 - j0) * k);
    ctx.clip();
    ctx.lineCap = "round";
    for (const [path, style] of [[paths[0], CONTOUR], [paths[1], INDEX_CONTOUR]]) {
      ctx.strokeStyle = style.colour;
      ctx.lineWidth = style.width * Math.max(1, k / 3);
      ctx.stroke(path);
    }
    ctx.restore();
  }

  // The cell at world (x, y): its int16 value, or null off the grid (for tests, tooltips).
  cellAt(x, y) {
    if (!this.mm) return null;
    const i = Math.round((x - this.origin[0]) / this.res), j = Math.round((y - this.origin[1]) / this.res);
    if (i < 0 || j < 0 || i >= this.nx || j >= this.ny) return null;
    return this.mm[j * this.nx + i];
  }

  // The drawn colour [r, g, b] at world (x, y) on the offscreen canvas, or null off it.
  pixelAt(x, y) {
    if (!this.canvas) return null;
    const { left, top, mPerPx } = this.placement;
    const px = Math.floor((x - left) / mPerPx), py = Math.floor((top - y) / mPerPx);
    if (px < 0 || py < 0 || px >= this.canvas.width || py >= this.canvas.height) return null;
    return Array.from(this.ctx.getImageData(px, py, 1, 1).data.slice(0, 3));
  }
}
