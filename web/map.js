// The top-down topographic map: shaded relief, contour lines, material regions, obstacles,
// a scale bar, the robot and its trail. The terrain layer is rendered once into an
// offscreen canvas; each frame only transforms it and draws what moves. With a live map
// (`serve --map live`, `prior+live`) the ground is what the robot's depth camera saw
// (livemap.js, redrawn tile by tile as the server streams them), with the camera's field
// of view over it; `prior+live` keeps the terrain file's regions and obstacles on top.

import { callFails, phrase } from "./headline.js";
import { MATERIAL_COLOURS, baseOf } from "./basemap.js";
import { niceStep } from "./relief.js";
import { LiveMap, UNSEEN } from "./livemap.js";

export { MATERIAL_COLOURS };


// Whether (x, y) is inside the polygon [[x, y], ...] (even-odd rule).
export function inside(poly, x, y) {
  let c = false;
  for (let i = 0, j = poly.length - 1; i < poly.length; j = i++) {
    const [xi, yi] = poly[i], [xj, yj] = poly[j];
    if (yi > y !== yj > y && x < ((xj - xi) * (y - yi)) / (yj - yi) + xi) c = !c;
  }
  return c;
}

// Metres across the shorter side of the view when it first closes in on the robot.
export const CLOSE_M = 12;

// Objects of interest (a mission's), as the map and the camera draw them.
export const OBJECT_COLOURS = { human: "#e8a33d", fire: "#e8452c", medicine: "#f4f4f4" };

export class TerrainMap {
  constructor(canvas) {
    this.canvas = canvas;
    this.ctx = canvas.getContext("2d");
    this.terrain = null;
    this.base = null;
    this.view = { cx: 0, cy: 0, scale: 20 };
    this.follow = true;
    this.trail = [];
    this.robot = null;
    this.robotDims = { length: 0.41, width: 0.3, track: 0.07 };
    // "prior" (the terrain file), "live" or "prior+live" (hello.map); `live` its LiveMap.
    this.mode = "prior";
    this.live = null;
  }

  // The map the server's predictor uses (hello.map): a live one is drawn from `map_tiles`.
  setMode(mode) {
    mode = mode || "prior";
    if (mode === this.mode && (mode === "prior") === !this.live) return;
    this.mode = mode;
    this.live = mode === "prior" ? null : this.live || new LiveMap();
    if (this.live && this.terrain) this.live.setSeed(this.terrain.height_range);
    if (this.terrain) this.renderBase();
  }

  // A `map_tiles` message: its tiles are drawn at the next frame.
  setMapTiles(msg) {
    if (!this.live) this.setMode(this.mode === "prior" ? "live" : this.mode);
    this.live.apply(msg);
  }

  setTerrain(t) {
    this.terrain = t;
    this.heights = t.heights_mm.map((h) => h / 1000);
    this.trail = [];
    if (this.live) this.live.setSeed(t.height_range);
    this.renderBase();
    this.fit();
    // Once the robot shows up, the view closes in on it (a useful zoom, following).
    this.closeInPending = true;
  }

  setRobot(desc) {
    this.robotDims = { length: desc.chassis.length_m, width: desc.chassis.width_m, track: desc.tracks.width_m };
  }

  // The terrain file's picture (basemap.js), rendered again when the terrain or the mode
  // changes.
  renderBase() {
    const r = baseOf(this.terrain, this.heights, this.mode);
    this.base = r.base;
    this.contourStep = r.contourStep;
    if (r.pxPerM) this.basePxPerM = r.pxPerM;
  }

  resize() {
    const dpr = window.devicePixelRatio || 1;
    const r = this.canvas.getBoundingClientRect();
    this.canvas.width = Math.max(1, Math.round(r.width * dpr));
    this.canvas.height = Math.max(1, Math.round(r.height * dpr));
    this.dpr = dpr;
  }

  fit() {
    const b = this.terrain ? this.terrain.bounds : this.live && this.live.mm ? this.live.bounds : null;
    if (!b) return;
    const [x0, y0, x1, y1] = b;
    const w = this.canvas.width / this.dpr, h = this.canvas.height / this.dpr;
    this.view.cx = (x0 + x1) / 2;
    this.view.cy = (y0 + y1) / 2;
    this.view.scale = 0.94 * Math.min(w / (x1 - x0), h / (y1 - y0));
  }

  zoom(f, at) {
    const v = this.view;
    const s = Math.min(400, Math.max(2, v.scale * f));
    if (at) {
      const [wx, wy] = this.toWorld(at[0], at[1]);
      v.cx = wx - (wx - v.cx) * (v.scale / s);
      v.cy = wy - (wy - v.cy) * (v.scale / s);
    }
    v.scale = s;
  }

  toScreen(x, y) {
    const w = this.canvas.width / this.dpr, h = this.canvas.height / this.dpr;
    return [w / 2 + (x - this.view.cx) * this.view.scale, h / 2 - (y - this.view.cy) * this.view.scale];
  }

  toWorld(sx, sy) {
    const w = this.canvas.width / this.dpr, h = this.canvas.height / this.dpr;
    return [this.view.cx + (sx - w / 2) / this.view.scale, this.view.cy - (sy - h / 2) / this.view.scale];
  }

  pan(dx, dy) {
    this.view.cx -= dx / this.view.scale;
    this.view.cy += dy / this.view.scale;
    this.follow = false;
  }

  // The terrain the classifier names now: the trail from here on takes its colour.
  setTerrainLabel(label) {
    this.terrainLabel = label || null;
  }

  // `jumped`: the pose jumped here (an odometry reset): the trail breaks instead of joining.
  setPose(pose, jumped = false) {
    this.robot = pose;
    const last = this.trail[this.trail.length - 1];
    if (jumped || !last || Math.hypot(pose.x - last[0], pose.y - last[1]) > 0.03) {
      this.trail.push([pose.x, pose.y, this.terrainLabel || null, jumped]);
      if (this.trail.length > 4000) this.trail.splice(0, 1000);
    }
  }

  draw() {
    const ctx = this.ctx;
    const dpr = this.dpr || 1;
    ctx.setTransform(dpr, 0, 0, dpr, 0, 0);
    const w = this.canvas.width / dpr, h = this.canvas.height / dpr;
    ctx.fillStyle = "#0c0f12";
    ctx.fillRect(0, 0, w, h);
    const live = this.live && this.live.mm ? this.live : null;
    if (!this.terrain && !live) return;
    if (this.closeInPending && this.robot) this.closeIn(w, h);
    if (this.follow && this.robot) this.keepInView(w, h);
    ctx.imageSmoothingEnabled = true;
    if (live) {
      // Only the tiles that came since the last frame are drawn into it.
      live.render();
      const { left, top, mPerPx } = live.placement;
      const [lx, ly] = this.toScreen(left, top);
      const f = mPerPx * this.view.scale;
      ctx.drawImage(live.canvas, lx, ly, live.canvas.width * f, live.canvas.height * f);
    }
    const t = this.terrain;
    if (this.live && !live) {
      // Live, and no tile yet: all of it unseen.
      const [ux, uy] = this.toScreen(t.bounds[0], t.bounds[3]);
      ctx.fillStyle = UNSEEN;
      ctx.fillRect(ux, uy, (t.bounds[2] - t.bounds[0]) * this.view.scale, (t.bounds[3] - t.bounds[1]) * this.view.scale);
    }
    if (this.base) {
      const [sx, sy] = this.toScreen(t.origin[0], t.origin[1] + (t.ny - 1) * t.resolution);
      const scale = this.view.scale / this.basePxPerM;
      ctx.drawImage(this.base, sx, sy, this.base.width * scale, this.base.height * scale);
    }
    ctx.strokeStyle = "rgba(255,255,255,0.25)";
    ctx.lineWidth = 1;
    const b = t ? t.bounds : live.bounds;
    const [bx0, by0] = this.toScreen(b[0], b[3]);
    ctx.strokeRect(bx0, by0, (b[2] - b[0]) * this.view.scale, (b[3] - b[1]) * this.view.scale);

    if (live) this.drawFov(ctx, live.camera);
    this.drawTrail(ctx);
    this.drawPlan(ctx);
    this.drawTraversability(ctx);
    this.drawPrediction(ctx);
    this.drawMission(ctx);
    this.drawRobot(ctx);
    this.drawScale(ctx, w, h);
  }

  // A mission's start, and the objects the camera has shown (found ones ticked).
  setMission(msg) {
    this.mission = msg;
  }

  drawMission(ctx) {
    const m = this.mission;
    if (!m) return;
    const [sx, sy] = this.toScreen(m.start[0], m.start[1]);
    ctx.strokeStyle = "rgba(255,255,255,0.7)";
    ctx.lineWidth = 1.5;
    ctx.strokeRect(sx - 6, sy - 6, 12, 12);
    const objects = (m.trial && m.trial.objects) || [];
    for (const o of objects) {
      if (!o.seen) continue;
      const [x, y] = this.toScreen(o.x, o.y);
      ctx.beginPath();
      ctx.arc(x, y, 8, 0, Math.PI * 2);
      ctx.fillStyle = OBJECT_COLOURS[o.kind] || "#fff";
      ctx.fill();
      ctx.strokeStyle = o.found_s != null ? "#7CFC9A" : "#111";
      ctx.lineWidth = o.found_s != null ? 3 : 1.5;
      ctx.stroke();
      ctx.fillStyle = "#fff";
      ctx.font = "11px sans-serif";
      ctx.fillText(`${o.kind}${o.found_s != null ? " ✓" : ""}`, x + 10, y + 4);
    }
  }

  // The depth camera's field of view where it looked last (the latest `map_tiles`): a
  // translucent wedge from its nearest to its farthest depth.
  drawFov(ctx, cam) {
    if (!cam || !cam.range) return;
    const [x, y] = this.toScreen(cam.x, cam.y);
    const s = this.view.scale;
    const [near, far] = cam.range;
    const a0 = -cam.yaw - cam.hfov / 2, a1 = -cam.yaw + cam.hfov / 2; // the screen's y is down
    ctx.save();
    ctx.beginPath();
    ctx.arc(x, y, far * s, a0, a1);
    ctx.arc(x, y, near * s, a1, a0, true);
    ctx.closePath();
    const g = ctx.createRadialGradient(x, y, near * s, x, y, far * s);
    g.addColorStop(0, "rgba(110,200,255,0.20)");
    g.addColorStop(1, "rgba(110,200,255,0.07)");
    ctx.fillStyle = g;
    ctx.fill();
    ctx.strokeStyle = "rgba(130,210,255,0.7)";
    ctx.lineWidth = 1.2;
    ctx.setLineDash([5, 4]);
    ctx.stroke();
    ctx.restore();
  }

  // The robot in the middle, about CLOSE_M metres across the shorter side of the view
  // (never zoomed out past the whole map): large enough to read, far enough to look ahead.
  closeIn(w, h) {
    this.closeInPending = false;
    if (!this.follow) return;
    const fitScale = this.view.scale;
    this.view.cx = this.robot.x;
    this.view.cy = this.robot.y;
    this.view.scale = Math.max(fitScale, Math.min(w, h) / CLOSE_M);
  }

  // Soft follow: recentre only when the robot leaves the middle 60 % of the view.
  keepInView(w, h) {
    const [x, y] = this.toScreen(this.robot.x, this.robot.y);
    if (x < 0.2 * w || x > 0.8 * w || y < 0.2 * h || y > 0.8 * h) {
      const k = 0.15; // glide rather than jump
      this.view.cx += (this.robot.x - this.view.cx) * k;
      this.view.cy += (this.robot.y - this.view.cy) * k;
    }
  }

  // The latest `plan` message: waypoints and goal of auto mode.
  setPlan(plan) {
    this.plan = plan;
  }

  drawPlan(ctx) {
    const p = this.plan;
    if (!p || !p.goal) return;
    const active = p.status === "planning" || p.status === "driving";
    ctx.save();
    ctx.globalAlpha = active ? 1 : 0.45;
    if (p.waypoints && p.waypoints.length) {
      const pts = this.robot && active ? [[this.robot.x, this.robot.y], ...p.waypoints.slice(p.next || 0)] : p.waypoints;
      ctx.beginPath();
      pts.forEach((q, n) => {
        const [a, b] = this.toScreen(q[0], q[1]);
        n ? ctx.lineTo(a, b) : ctx.moveTo(a, b);
      });
      ctx.strokeStyle = "rgba(170,140,255,0.9)";
      ctx.lineWidth = 2;
      ctx.setLineDash([2, 5]);
      ctx.stroke();
      ctx.setLineDash([]);
      ctx.fillStyle = "rgba(170,140,255,0.95)";
      p.waypoints.forEach((q, n) => {
        const [a, b] = this.toScreen(q[0], q[1]);
        ctx.beginPath();
        ctx.arc(a, b, n < (p.next || 0) ? 2 : 3.5, 0, 2 * Math.PI);
        ctx.fill();
      });
    }
    // The goal: a flag, red when there is no way there.
    const [gx, gy] = this.toScreen(p.goal[0], p.goal[1]);
    const bad = p.status === "no_path" || p.status === "failed";
    ctx.strokeStyle = ctx.fillStyle = bad ? "#ff6b6b" : "#c9b8ff";
    ctx.lineWidth = 2;
    ctx.beginPath();
    ctx.moveTo(gx, gy);
    ctx.lineTo(gx, gy - 18);
    ctx.stroke();
    ctx.beginPath();
    ctx.moveTo(gx, gy - 18);
    ctx.lineTo(gx + 12, gy - 14);
    ctx.lineTo(gx, gy - 10);
    ctx.fill();
    ctx.font = "12px system-ui, sans-serif";
    ctx.fillText(p.status.replace("_", " "), gx + 14, gy - 4);
    ctx.restore();
  }

  // The latest current `traversability` message (null when none is current): the ground
  // it judged is tinted under the robot and its path.
  setTraversability(msg) {
    this.traversability = msg;
  }

  // The footprint swept 1 m ahead, translucent green when the network says traversable,
  // red when not, outlined amber when physics disagrees. `footprintDrawn`: its corners on
  // the canvas (CSS pixels) as last drawn, for the tests.
  drawTraversability(ctx) {
    const m = this.traversability;
    this.footprintDrawn = null;
    if (!m || !m.footprint || m.footprint.length < 3) return;
    const pts = m.footprint.map(([x, y]) => this.toScreen(x, y));
    ctx.save();
    ctx.beginPath();
    pts.forEach(([a, b], n) => (n ? ctx.lineTo(a, b) : ctx.moveTo(a, b)));
    ctx.closePath();
    ctx.fillStyle = m.traversable ? "rgba(62,207,110,0.30)" : "rgba(255,82,82,0.34)";
    ctx.fill();
    if (m.agree === false) {
      ctx.setLineDash([6, 4]);
      ctx.strokeStyle = "#f2b63c";
      ctx.lineWidth = 2.5;
    } else {
      ctx.strokeStyle = m.traversable ? "rgba(62,207,110,0.75)" : "rgba(255,82,82,0.8)";
      ctx.lineWidth = 1.2;
    }
    ctx.stroke();
    ctx.restore();
    this.footprintDrawn = pts;
  }

  // The latest prediction: { p, stale }. p is the websocket `prediction` message.
  setPrediction(p, stale) {
    this.prediction = p;
    this.predictionStale = stale;
  }

  // The ensemble's envelope: a band across the futures' spread (at least the robot's
  // width), widened by the model's own error as the trust figure measures it, green where
  // every future is still safe, shading to red with the share that have failed by then.
  drawEnvelope(ctx, e) {
    if (!e || !e.envelope || e.envelope.length < 2 || this.predictionStale) return;
    const half = this.robotDims.width / 2;
    const edge = (q, side) => {
      const w = half + (q.model_m || 0);
      const d = side > 0 ? Math.max(q.left, 0) + w : Math.min(q.right, 0) - w;
      return this.toScreen(q.x - Math.sin(q.yaw) * d, q.y + Math.cos(q.yaw) * d);
    };
    const env = e.envelope;
    for (let k = 1; k < env.length; k++) {
      const a = env[k - 1], b = env[k];
      const share = Math.min(1, Math.max(0, b.failed));
      const r = Math.round(62 + (255 - 62) * share), g = Math.round(207 - (207 - 77) * share), bl = Math.round(110 - (110 - 77) * share);
      ctx.beginPath();
      const pts = [edge(a, 1), edge(b, 1), edge(b, -1), edge(a, -1)];
      pts.forEach(([x, y], n) => (n ? ctx.lineTo(x, y) : ctx.moveTo(x, y)));
      ctx.closePath();
      ctx.fillStyle = `rgba(${r},${g},${bl},${0.16 + 0.22 * share})`;
      ctx.fill();
    }
  }

  path(ctx, traj) {
    ctx.beginPath();
    traj.forEach((q, n) => {
      const [a, b] = this.toScreen(q.x, q.y);
      n ? ctx.lineTo(a, b) : ctx.moveTo(a, b);
    });
  }

  // What the path's colour means, on the canvas (`data-path`), for assistive tools and
  // tests; written only when it changes, not every frame.
  saysPath(what) {
    if (this.canvas.dataset.path !== what) this.canvas.dataset.path = what;
  }

  drawPrediction(ctx) {
    const p = this.prediction;
    if (!p || !p.trajectory || p.trajectory.length < 2) {
      this.saysPath("none");
      return;
    }
    ctx.save();
    ctx.lineJoin = ctx.lineCap = "round";
    if (this.predictionStale) ctx.globalAlpha = 0.35;
    // The suggested safe command as a ghost path.
    if (p.suggestion && p.suggestion.trajectory && !this.predictionStale) {
      this.path(ctx, p.suggestion.trajectory);
      ctx.setLineDash([7, 6]);
      ctx.strokeStyle = "rgba(120,220,255,0.9)";
      ctx.lineWidth = 3;
      ctx.stroke();
      ctx.setLineDash([]);
      const end = p.suggestion.trajectory[p.suggestion.trajectory.length - 1];
      const [ex, ey] = this.toScreen(end.x, end.y);
      ctx.fillStyle = "rgba(120,220,255,0.95)";
      ctx.font = "12px system-ui, sans-serif";
      ctx.fillText("safer", ex + 6, ey - 6);
    }
    this.drawEnvelope(ctx, p.ensemble);
    // The verdict of the moment (the server's call), as the card and the banner say it.
    const failed = callFails(p);
    // A path into ground the live map has not seen: as judged (green) up to where it
    // enters it, amber and dashed after.
    const unmapped = p.verdict === "unknown" && p.reason === "unmapped" && p.failure ? p.failure : null;
    const stale = this.predictionStale;
    const colour = stale ? "#9aa3ad" : failed ? "#ff4d4d" : p.verdict === "unknown" && !unmapped ? "#f2b63c" : "#3ecf6e";
    this.saysPath(stale ? "stale" : failed ? "fail" : p.verdict === "unknown" && !unmapped ? "unknown" : "ok");
    const amber = stale ? "#9aa3ad" : "#f2b63c";
    const split = unmapped ? p.trajectory.filter((q) => q.t <= unmapped.t + 1e-9).length : p.trajectory.length;
    const seen = p.trajectory.slice(0, split);
    const unseen = unmapped ? p.trajectory.slice(Math.max(0, split - 1)) : [];
    if (seen.length >= 2) {
      this.path(ctx, seen);
      ctx.strokeStyle = "rgba(0,0,0,0.55)";
      ctx.lineWidth = 7;
      ctx.stroke();
      ctx.strokeStyle = colour;
      ctx.lineWidth = 4;
      ctx.stroke();
    }
    if (unseen.length >= 2) {
      this.path(ctx, unseen);
      ctx.strokeStyle = "rgba(0,0,0,0.45)";
      ctx.lineWidth = 7;
      ctx.stroke();
      ctx.setLineDash([9, 7]);
      ctx.strokeStyle = amber;
      ctx.lineWidth = 4;
      ctx.stroke();
      ctx.setLineDash([]);
    }
    // Ticks every second along the path.
    for (const q of p.trajectory) {
      if (Math.abs(q.t - Math.round(q.t)) < 1e-6 && q.t > 0) {
        const [a, b] = this.toScreen(q.x, q.y);
        ctx.beginPath();
        ctx.arc(a, b, 3, 0, Math.PI * 2);
        ctx.fillStyle = unmapped && q.t > unmapped.t ? amber : colour;
        ctx.fill();
      }
    }
    if (unmapped && !stale) {
      // Where it enters unseen ground: a bar across the path and how soon.
      const q = p.trajectory[Math.max(0, split - 1)];
      const [x, y] = this.toScreen(q.x, q.y);
      ctx.save();
      ctx.translate(x, y);
      ctx.rotate(-q.yaw);
      ctx.strokeStyle = "rgba(0,0,0,0.6)";
      ctx.lineWidth = 6;
      ctx.beginPath();
      ctx.moveTo(0, -10);
      ctx.lineTo(0, 10);
      ctx.stroke();
      ctx.strokeStyle = amber;
      ctx.lineWidth = 3;
      ctx.stroke();
      ctx.restore();
      // The label on the far side of the bar from the robot, clear of its icon.
      const label = unmapped.t <= 0.15 ? "unmapped ground here" : `unmapped in ${unmapped.t.toFixed(1)} s`;
      ctx.font = "bold 12px system-ui, sans-serif";
      const lw = ctx.measureText(label).width + 12;
      const [rx, ry] = this.toScreen(p.trajectory[0].x, p.trajectory[0].y);
      const dist = Math.hypot(x - rx, y - ry);
      const [ux, uy] = dist > 1 ? [(x - rx) / dist, (y - ry) / dist] : [1, 0];
      const ax = x + ux * 18, ay = y + uy * 18;
      const bx = ux >= 0 ? ax : ax - lw, by = ay - 10 + uy * 8;
      ctx.fillStyle = "rgba(30,22,6,0.85)";
      ctx.fillRect(bx, by, lw, 19);
      ctx.fillStyle = "#ffd98a";
      ctx.fillText(label, bx + 6, by + 14);
    }
    // The failure's marker where this prediction fails; a call held through its clearing
    // (no failure in this prediction) keeps the path red without one.
    if (failed && p.failure) {
      const f = p.failure;
      const [x, y] = this.toScreen(f.x, f.y);
      ctx.beginPath();
      ctx.arc(x, y, 11, 0, Math.PI * 2);
      ctx.fillStyle = "rgba(255,77,77,0.25)";
      ctx.fill();
      ctx.lineWidth = 2.5;
      ctx.strokeStyle = "#ff4d4d";
      ctx.stroke();
      ctx.beginPath();
      ctx.moveTo(x - 6, y - 6);
      ctx.lineTo(x + 6, y + 6);
      ctx.moveTo(x + 6, y - 6);
      ctx.lineTo(x - 6, y + 6);
      ctx.stroke();
      const label = `${phrase(f)} in ${f.t.toFixed(1)} s`;
      ctx.font = "bold 13px system-ui, sans-serif";
      const w = ctx.measureText(label).width;
      ctx.fillStyle = "rgba(20,10,10,0.85)";
      ctx.fillRect(x + 14, y - 22, w + 12, 20);
      ctx.fillStyle = "#ffb3b3";
      ctx.fillText(label, x + 20, y - 8);
    }
    ctx.restore();
  }

  // The trail, each stretch coloured by the terrain the classifier named there.
  drawTrail(ctx) {
    if (this.trail.length < 2) return;
    ctx.lineWidth = 3;
    ctx.lineJoin = "round";
    ctx.lineCap = "round";
    let start = 0;
    for (let n = 1; n <= this.trail.length; n++) {
      if (n < this.trail.length && this.trail[n][2] === this.trail[start][2]) continue;
      ctx.beginPath();
      for (let k = start; k < Math.min(n + 1, this.trail.length); k++) {
        const [a, b] = this.toScreen(this.trail[k][0], this.trail[k][1]);
        k === start || this.trail[k][3] ? ctx.moveTo(a, b) : ctx.lineTo(a, b);
      }
      ctx.strokeStyle = terrainColour(this.trail[start][2]);
      ctx.stroke();
      start = n;
    }
  }

  drawRobot(ctx) {
    const p = this.robot;
    if (!p) return;
    const [x, y] = this.toScreen(p.x, p.y);
    const s = this.view.scale;
    let { length: L, width: W, track: T } = this.robotDims;
    // Never smaller than 18 px long, so that it stays visible on a big map.
    const boost = Math.max(1, 18 / (L * s));
    ctx.save();
    ctx.translate(x, y);
    ctx.rotate(-p.yaw);
    ctx.scale(s * boost, s * boost);
    ctx.lineWidth = 1.5 / (s * boost);
    // Halo for contrast on any ground.
    ctx.fillStyle = "rgba(0,0,0,0.35)";
    ctx.fillRect(-L / 2 - 0.03, -W / 2 - 0.03, L + 0.06, W + 0.06);
    ctx.fillStyle = "#1b1f24";
    ctx.fillRect(-L / 2, -W / 2, L, T);
    ctx.fillRect(-L / 2, W / 2 - T, L, T);
    ctx.fillStyle = "#f0a23b";
    ctx.fillRect(-L / 2 + 0.02, -W / 2 + T, L - 0.04, W - 2 * T);
    ctx.strokeStyle = "#fff";
    ctx.strokeRect(-L / 2, -W / 2, L, W);
    // Heading.
    ctx.beginPath();
    ctx.moveTo(L / 2 - 0.02, 0);
    ctx.lineTo(L / 2 - 0.12, -0.06);
    ctx.lineTo(L / 2 - 0.12, 0.06);
    ctx.closePath();
    ctx.fillStyle = "#fff";
    ctx.fill();
    ctx.restore();
  }

  drawScale(ctx, w, h) {
    const m = niceStep(140 / this.view.scale, 1);
    const len = m * this.view.scale;
    const x = 14, y = h - 18;
    ctx.fillStyle = "rgba(17,21,26,0.8)";
    ctx.fillRect(x - 6, y - 22, len + 74, 32);
    ctx.strokeStyle = "#e3e8ee";
    ctx.lineWidth = 2;
    ctx.beginPath();
    ctx.moveTo(x, y - 6);
    ctx.lineTo(x, y);
    ctx.lineTo(x + len, y);
    ctx.lineTo(x + len, y - 6);
    ctx.stroke();
    ctx.fillStyle = "#e3e8ee";
    ctx.font = "12px system-ui, sans-serif";
    ctx.fillText(`${m >= 1 ? m : m.toFixed(2)} m`, x + len + 8, y);
    ctx.fillStyle = "#8b97a4";
    const step = this.live ? this.live.contourStep : this.contourStep;
    ctx.fillText(step ? `contours every ${step} m` : this.live ? "live map" : "level ground: no contours", x, y - 10);
  }
}

// Colours of the terrain labels on the trail and in the Terrain card.
const TERRAIN_COLOURS = {
  asphalt: "#9aa3ad",
  vinyl: "#f0b429",
  "artificial-turf": "#3ccf6e",
  "grass-gravel": "#b07d4f",
  "artificial-turf or grass-gravel": "#7fa85a",
  unfamiliar: "#ff4fd8",
};

export function terrainColour(label) {
  if (!label) return "rgba(57,160,255,0.85)";
  if (TERRAIN_COLOURS[label]) return TERRAIN_COLOURS[label];
  let h = 0;
  for (const c of label) h = (h * 31 + c.charCodeAt(0)) % 360;
  return `hsl(${h}, 70%, 60%)`;
}
