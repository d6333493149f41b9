// The Camera card: the robot's own camera frames when its link sends them (robot-ws), else
// a view rendered here from the terrain and the robot's pose, from where its camera sits:
// a height-field ray caster (one ray per screen column, nearest ground first, each column
// filled up to where the ground hides what is behind), with the ground coloured by its
// material and shaded by its slope, obstacles raised as blocks, and the sky above the
// horizon the robot's pitch and roll tilt.

import { MATERIAL_COLOURS, OBJECT_COLOURS, inside } from "./map.js";

// Width and height (m) an object shows to the camera.
const OBJECT_SIZE = { human: [0.9, 0.3], fire: [0.6, 0.6], medicine: [0.35, 0.25] };

const hex = (c) => [1, 3, 5].map((k) => parseInt(c.slice(k, k + 2), 16));

export class CameraView {
  constructor(canvas) {
    this.canvas = canvas;
    this.ctx = canvas.getContext("2d");
    this.grid = null;
    // The camera: on the chassis' front, looking ahead (m, rad).
    this.mount = { forward: 0.15, up: 0.35, fov: (70 * Math.PI) / 180, far: 25 };
  }

  // Heights with obstacles raised, and a colour per cell, once per terrain.
  setTerrain(t) {
    const { nx, ny, resolution: r, origin } = t;
    const h = Float32Array.from(t.heights_mm, (v) => v / 1000);
    const col = new Uint8ClampedArray(nx * ny * 3);
    const base = hex("#8a8f80");
    const regions = t.regions.map((g) => ({ poly: g.polygon, c: hex(MATERIAL_COLOURS[g.material] || "#888888") }));
    for (let j = 0; j < ny; j++) {
      for (let i = 0; i < nx; i++) {
        const x = origin[0] + i * r, y = origin[1] + j * r;
        let c = base;
        for (let k = regions.length - 1; k >= 0; k--) {
          if (inside(regions[k].poly, x, y)) {
            c = regions[k].c;
            break;
          }
        }
        col.set(c, (j * nx + i) * 3);
      }
    }
    const blocks = new Uint8Array(nx * ny);
    for (const o of t.obstacles) {
      const [cx, cy, cz] = o.center, [sx, sy, sz] = o.size;
      const cos = Math.cos(o.yaw), sin = Math.sin(o.yaw), reach = Math.hypot(sx, sy) / 2;
      for (let j = Math.max(0, Math.floor((cy - reach - origin[1]) / r)); j < Math.min(ny, Math.ceil((cy + reach - origin[1]) / r) + 1); j++) {
        for (let i = Math.max(0, Math.floor((cx - reach - origin[0]) / r)); i < Math.min(nx, Math.ceil((cx + reach - origin[0]) / r) + 1); i++) {
          const dx = origin[0] + i * r - cx, dy = origin[1] + j * r - cy;
          const u = dx * cos + dy * sin, v = -dx * sin + dy * cos;
          if (Math.abs(u) <= sx / 2 && Math.abs(v) <= sy / 2) {
            h[j * nx + i] = Math.max(h[j * nx + i], cz + sz / 2);
            blocks[j * nx + i] = 1;
          }
        }
      }
    }
    this.grid = { nx, ny, r, origin, h, col, blocks };
  }

  // Height and colour at a world point (nearest cell), or null off the map.
  sample(x, y) {
    const g = this.grid;
    const i = Math.round((x - g.origin[0]) / g.r), j = Math.round((y - g.origin[1]) / g.r);
    if (i < 0 || j < 0 || i >= g.nx || j >= g.ny) return null;
    return j * g.nx + i;
  }

  render(pose, objects = []) {
    const c = this.canvas, g = this.grid, ctx = this.ctx;
    const w = c.width, hgt = c.height;
    if (!g || !pose) return;
    const img = ctx.createImageData(w, hgt);
    const d = img.data;
    // How far each pixel's ground is (m): objects hide behind nearer ground.
    const depth = new Float32Array(w * hgt).fill(Infinity);
    const { forward, up, fov, far } = this.mount;
    const cx = pose.x + forward * Math.cos(pose.yaw), cy = pose.y + forward * Math.sin(pose.yaw);
    const camZ = (pose.z || 0) + up;
    const focal = w / 2 / Math.tan(fov / 2);
    // Pitch > 0 is nose down (REP 103): the horizon moves up.
    const horizon = hgt / 2 - Math.tan(pose.pitch || 0) * focal;
    const roll = pose.roll || 0;
    for (let col = 0; col < w; col++) {
      const a = pose.yaw + Math.atan((w / 2 - col) / focal);
      const dx = Math.cos(a), dy = Math.sin(a);
      const tiltCol = horizon + Math.tan(roll) * (col - w / 2);
      let ybuf = hgt;
      let z = 0.2;
      let dz = g.r * 0.5;
      while (z < far && ybuf > 0) {
        const k = this.sample(cx + dx * z, cy + dy * z);
        if (k == null) break;
        const sy = Math.floor(((camZ - g.h[k]) / z) * focal + tiltCol);
        if (sy < ybuf) {
          // Shade: darker with distance, lit from the upper left by the local slope.
          const kx = this.sample(cx + dx * z + g.r, cy + dy * z);
          const slope = kx == null ? 0 : (g.h[kx] - g.h[k]) / g.r;
          const fog = Math.min(1, z / far);
          const light = g.blocks[k] ? 0.55 : Math.max(0.5, Math.min(1.3, 1 - slope * 2));
          const base = g.blocks[k] ? [70, 74, 80] : [g.col[k * 3], g.col[k * 3 + 1], g.col[k * 3 + 2]];
          const rgb = base.map((v, n) => v * light * (1 - fog) + [150, 170, 190][n] * fog);
          for (let y = Math.max(0, sy); y < ybuf; y++) {
            const p = (y * w + col) * 4;
            d[p] = rgb[0];
            d[p + 1] = rgb[1];
            d[p + 2] = rgb[2];
            d[p + 3] = 255;
            depth[y * w + col] = z;
          }
          ybuf = Math.max(0, sy);
        }
        z += dz;
        dz *= 1.012;
      }
      // Sky above what the ground hides.
      for (let y = 0; y < ybuf; y++) {
        const p = (y * w + col) * 4;
        const f = Math.max(0, Math.min(1, y / Math.max(1, tiltCol)));
        d[p] = 95 + 60 * f;
        d[p + 1] = 130 + 45 * f;
        d[p + 2] = 175 + 20 * f;
        d[p + 3] = 255;
      }
    }
    // Objects of interest: upright boxes on the ground, in their colours, behind what is
    // nearer.
    for (const o of objects) {
      const dx = o.x - cx, dy = o.y - cy;
      const fwd = dx * Math.cos(pose.yaw) + dy * Math.sin(pose.yaw);
      const side = -dx * Math.sin(pose.yaw) + dy * Math.cos(pose.yaw);
      if (fwd < 0.3 || fwd > far) continue;
      const k = this.sample(o.x, o.y);
      if (k == null) continue;
      const size = OBJECT_SIZE[o.kind] || [0.4, 0.4];
      const col0 = Math.round(w / 2 - ((side + size[0] / 2) / fwd) * focal);
      const col1 = Math.round(w / 2 - ((side - size[0] / 2) / fwd) * focal);
      const tilt = horizon + Math.tan(roll) * ((col0 + col1) / 2 - w / 2);
      const row1 = Math.round(((camZ - g.h[k]) / fwd) * focal + tilt);
      const row0 = Math.round(((camZ - g.h[k] - size[1]) / fwd) * focal + tilt);
      const rgb = hex(OBJECT_COLOURS[o.kind] || "#ffffff");
      for (let col = Math.max(0, col0); col <= Math.min(w - 1, col1); col++) {
        for (let y = Math.max(0, row0); y <= Math.min(hgt - 1, row1); y++) {
          if (depth[y * w + col] < fwd - 0.2) continue;
          const p = (y * w + col) * 4;
          const edge = col === col0 || col === col1 || y === row0;
          d[p] = edge ? 20 : rgb[0];
          d[p + 1] = edge ? 20 : rgb[1];
          d[p + 2] = edge ? 20 : rgb[2];
          d[p + 3] = 255;
        }
      }
    }
    ctx.putImageData(img, 0, 0);
  }
}
