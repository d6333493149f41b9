// The dashboard's cards drawn from what the server reports: telemetry (commanded and
// measured motion, tracks, pose, ground, station gamepad, robot link pill), the attitude
// dial, the map legend, the Terrain card, the Slip card's plot and the recording status.

import { MATERIAL_COLOURS, terrainColour, inside } from "./map.js";
import { $, LIVE_ONLY, deg, fix, state } from "./state.js";
import { map } from "./views.js";
import { TINT_STOPS } from "./relief.js";
import { BELOW_COLOUR, OBSTACLE_RGB, OBSTACLE_STEP_M, UNSEEN } from "./livemap.js";
import { setPill, updateControl } from "./status.js";
import { MIN_SCORE, terrainVerdict, unfamiliarReason } from "./terrainlabel.js";

function bar(id, value, max) {
  const f = Math.max(-1, Math.min(1, value / max));
  const el = $(id);
  el.style.left = f >= 0 ? "50%" : `${50 + f * 50}%`;
  el.style.width = `${Math.abs(f) * 50}%`;
}

export function updatePanels(t) {
  const lim = state.robot ? state.robot.limits : { max_linear_mps: 1, max_angular_rps: 1, max_roll_rad: 0.6, max_pitch_rad: 0.6 };
  $("cmd-v").textContent = `${fix(t.cmd.v)} m/s`;
  $("cmd-w").textContent = `${fix(t.cmd.w)} rad/s`;
  bar("cmd-v-bar", t.cmd.v, lim.max_linear_mps);
  bar("cmd-w-bar", t.cmd.w, lim.max_angular_rps);
  const src = $("cmd-source");
  src.textContent = { idle: "idle", operator: "operator", assist: "assisted", assist_wait: "assist: checking", auto: "auto (plan)", deadman: "deadman stop", estop: "e-stop", robot_estop: "robot e-stop (robot side)", link_lost: "link lost", unsupervised: "operator not answering: stopped", held_off: "let go of every control to drive" }[t.cmd_source] || t.cmd_source;
  if (document.activeElement !== $("assist")) $("assist").checked = t.mode === "assist";
  src.dataset.source = t.cmd_source;
  $("meas-v").textContent = `${fix(t.twist.v)} m/s`;
  $("meas-w").textContent = `${fix(t.twist.w)} rad/s`;
  bar("meas-v-bar", t.twist.v, lim.max_linear_mps);
  bar("meas-w-bar", t.twist.w, lim.max_angular_rps);
  // Over the ground, from the poses: tracks that turn while the robot is pinned or dug in
  // read as motion on the encoders, not here.
  const gv = t.ground ? t.ground.v : null;
  $("ground-v").textContent = gv == null ? "ground —" : `ground ${fix(gv)} m/s`;
  const tracks = Math.max(Math.abs(t.track_mps[0]), Math.abs(t.track_mps[1]));
  $("slipping").hidden = !(t.ground && tracks > 0.1 && Math.abs(gv) < 0.25 * tracks && Math.abs(t.ground.w) < 0.2);
  $("tracks").textContent = `tracks ${fix(t.track_mps[0])}/${fix(t.track_mps[1])}`;
  $("roll").textContent = `${fix(deg(t.pose.roll), 1)}°`;
  $("pitch").textContent = `${fix(deg(t.pose.pitch), 1)}°`;
  $("pose-x").textContent = `${fix(t.pose.x)} m`;
  $("pose-y").textContent = `${fix(t.pose.y)} m`;
  $("pose-z").textContent = `${fix(t.pose.z)} m`;
  $("pose-yaw").textContent = `${fix(deg(t.pose.yaw), 1)}°`;
  // Where the pose comes from, where the link says (a ROS robot's /tf): odometry drifts.
  $("pose-source").hidden = !t.pose_source;
  if (t.pose_source) $("pose-source").textContent = `pose: ${t.pose_source}`;
  const g = t.gamepad;
  $("station-pad").textContent = g && g.connected
    ? `station gamepad: ${g.name || "connected"}${g.battery ? ` (${g.battery})` : ""}${g.in_control ? " · in control" : ""}`
    : "station gamepad: none";
  if (state.terrain) $("material").textContent = `ground: ${materialAt(state.terrain, t.pose.x, t.pose.y)}`;
  drawAttitude(t.pose.roll, t.pose.pitch, lim);
  const link = t.link;
  if (state.replay) setPill("link-state", "replay", `replay · robot was ${link === "ok" ? "live" : link}`);
  else if (t.link_error && link !== "lost") setPill("link-state", "lost", "robot: link error");
  else setPill("link-state", link === "ok" ? "ok" : link === "lost" ? "lost" : "stale", `robot: ${link === "ok" ? "live" : link}`);
  updateControl();
}

function materialAt(t, x, y) {
  for (let k = t.regions.length - 1; k >= 0; k--) {
    const r = t.regions[k];
    if (inside(r.polygon, x, y)) return `${r.material} (μ ${r.friction})`;
  }
  return `default (μ ${t.friction})`;
}

function drawAttitude(roll, pitch, lim) {
  const c = $("attitude");
  const g = c.getContext("2d");
  const w = c.width, h = c.height, r = w / 2 - 4;
  g.clearRect(0, 0, w, h);
  g.save();
  g.translate(w / 2, h / 2);
  g.beginPath();
  g.arc(0, 0, r, 0, Math.PI * 2);
  g.clip();
  // Horizon: sky above, ground below; pitch moves it, roll turns it. Nose-down pitch
  // (REP 103 positive) shows more sky.
  const frac = Math.max(-1, Math.min(1, pitch / lim.max_pitch_rad));
  g.rotate(-roll);
  g.fillStyle = "#23435f";
  g.fillRect(-w, -h, 2 * w, 2 * h);
  g.fillStyle = "#5b4a33";
  g.fillRect(-w, frac * r, 2 * w, 2 * h);
  g.strokeStyle = "#e3e8ee";
  g.lineWidth = 1.5;
  g.beginPath();
  g.moveTo(-r, frac * r);
  g.lineTo(r, frac * r);
  g.stroke();
  g.restore();
  // Fixed robot symbol, coloured by how close to the limits it is.
  const worst = Math.max(Math.abs(roll) / lim.max_roll_rad, Math.abs(pitch) / lim.max_pitch_rad);
  const col = worst > 0.8 ? "#ff5252" : worst > 0.5 ? "#f2b63c" : "#3ecf6e";
  g.strokeStyle = col;
  g.lineWidth = 3;
  g.beginPath();
  g.moveTo(w / 2 - 30, h / 2);
  g.lineTo(w / 2 - 10, h / 2);
  g.moveTo(w / 2 + 10, h / 2);
  g.lineTo(w / 2 + 30, h / 2);
  g.stroke();
  g.beginPath();
  g.arc(w / 2, h / 2, r, 0, Math.PI * 2);
  g.strokeStyle = col;
  g.lineWidth = 2;
  g.stroke();
}

export function renderLegend(t) {
  const used = [...new Set(t.regions.map((r) => r.material))];
  const live = map.mode !== "prior";
  // A live map shows what the robot saw: the terrain file's materials and obstacles only
  // with its prior.
  const rows = map.mode === "live" ? [] : used.map((m) => {
    const f = t.regions.find((r) => r.material === m).friction;
    return `<div><i style="background:${MATERIAL_COLOURS[m] || "#888"}"></i>${m} <span class="small" title="friction coefficient: how well the tracks grip">grip μ ${f}</span></div>`;
  });
  if (map.mode !== "live") rows.push(`<div><i style="background:#9aa3ad"></i>default <span class="small" title="friction coefficient: how well the tracks grip">grip μ ${t.friction}</span></div>`);
  if (t.obstacles.length && map.mode !== "live") rows.push(`<div><i style="background:#2b2f36;border:1px solid #c9d1da"></i>obstacle</div>`);
  if (live) {
    const relief = `linear-gradient(90deg, ${TINT_STOPS.map(([f, c]) => `rgb(${c.join(",")}) ${f * 100}%`).join(", ")})`;
    // With a prior every cell is known from the start: nothing is drawn unseen.
    rows.push(`<div><i style="background:${relief}"></i>${map.mode === "live" ? "seen ground" : "ground"} (low → high)</div>`);
    if (map.mode === "live") {
      rows.push(
        `<div><i style="background:rgb(${OBSTACLE_RGB.join(",")})"></i>obstacle face: a step over ${OBSTACLE_STEP_M * 100} cm</div>`,
        `<div><i style="background:${UNSEEN};border:1px solid #3a444f"></i>not seen yet</div>`,
        `<div><i style="background:${BELOW_COLOUR};border:1px solid #3a444f"></i>looked over, not seen</div>`,
      );
    }
    rows.push(
      `<div><i class="swatch-drop"></i>drop: the ground falls away</div>`,
      `<div><i class="swatch-fov"></i>depth camera's view</div>`,
    );
  }
  const what = map.mode === "live" ? " · live map" : map.mode === "prior+live" ? " · prior + live map" : "";
  // A real robot with no terrain file: the live map alone, which follows it (no extent).
  const head = t.name === LIVE_ONLY
    ? "live map only: nothing known beyond what the robot has seen"
    : `${t.name} · ${(t.bounds[2] - t.bounds[0]).toFixed(1)} × ${(t.bounds[3] - t.bounds[1]).toFixed(1)} m${what}`;
  $("legend").innerHTML = `<div class="small">${head}</div>` + rows.join("") + MARKS;
  $("legend").title = `World: ${(state.hello && state.hello.world) || t.name}. Click to show or hide the legend`;
}

// The legend's last line opens the Map key card (what the marks over the ground mean):
// in the side column, so that the legend over the map stays small at every size.
const MARKS = `<div class="legend-marks-toggle" role="button" tabindex="0">what the marks mean ›</div>`;

// The live map's status line on the map: that it is live, how much it has seen, whether
// its updates (2 Hz) still come. Hidden with the terrain file's map.
export function updateMapStatus(now = performance.now()) {
  const el = $("map-status");
  const live = map.live;
  if (!live) {
    el.hidden = true;
    return;
  }
  el.hidden = false;
  const m2 = live.area;
  const area = m2 < 100 ? m2.toFixed(1) : Math.round(m2).toString();
  const what = map.mode === "prior+live" ? `live map over the prior: ${area} m² known` : `live map: ${area} m² seen`;
  const age = live.at == null ? null : (now - live.at) / 1000;
  const stale = age != null && age > 2 && !state.replay;
  const text = live.at == null ? "live map: waiting for the first tiles" : stale ? `${what} · no update for ${Math.floor(age)} s` : what;
  if (el.textContent !== text) el.textContent = text;
  el.dataset.state = live.at == null ? "waiting" : stale ? "stale" : "ok";
}

export function updateRecording(r) {
  state.recording = r;
  const b = $("record");
  b.dataset.on = String(!!r.on);
  b.textContent = r.on ? "■ Stop recording" : "● Record";
  $("record-status").dataset.failed = String(!!r.error);
  const file = r.file ? r.file.split("/").pop() : null;
  $("record-status").textContent = r.error
    ? `recording FAILED: ${r.error}`
    : r.on
    ? `${file} · ${r.written} msgs${r.dropped ? ` · ${r.dropped} dropped` : ""}`
    : file ? `saved ${file} (${r.written} msgs)` : `not recording (to ${r.dir})`;
  $("record-status").title = r.file || r.dir || "";
  const tag = $("record-tag");
  tag.textContent = r.error ? "FAILED" : r.on ? "● REC" : "off";
  tag.dataset.on = String(!!r.on);
}

// The Terrain card: the label, a bar per known terrain's score, the window's state.
export function updateTerrain(msg) {
  const tag = $("terrain-label");
  const v = terrainVerdict(msg);
  // An uncertain label is a question, not a colour: "asphalt?" on no background.
  tag.textContent = v.name ? `${v.name}${v.sure ? "" : "?"}` : "—";
  tag.style.background = v.name && v.sure ? terrainColour(v.name) : "";
  tag.style.color = msg.label && v.sure ? "#111" : "";
  tag.dataset.label = msg.label || "";
  tag.dataset.uncertain = String(!!msg.label && !v.sure);
  const rows = Object.entries(msg.scores || {}).map(([name, p]) =>
    `<div class="meter" data-terrain="${name}"><label>${name}</label><div class="bar"><i style="width:${(100 * p).toFixed(0)}%;background:${terrainColour(name)}"></i></div><span class="mono">${(100 * p).toFixed(0)} %</span></div>`);
  $("terrain-scores").innerHTML = rows.join("");
  const w = $("terrain-window");
  w.dataset.window = msg.window;
  if (msg.window === "filling") {
    w.textContent = `Window filling: ${msg.have} of ${msg.need} samples. Drive and turn to name the ground.`;
  } else if (msg.window === "degenerate") {
    w.textContent = msg.label
      ? "Standing still: holding the last label until the robot moves again."
      : "Standing still: drive and turn to name the ground.";
  } else if (msg.label === "unfamiliar") {
    w.textContent = unfamiliarReason(msg);
  } else if (!v.sure) {
    w.textContent = `Uncertain: ${v.name} at ${(100 * v.score).toFixed(0)} % (under ${(100 * MIN_SCORE).toFixed(0)} %), so the trail is not coloured by it.`;
  } else {
    // The label's own score: alike terrains count as one ground, so it can differ from
    // its bar.
    const against = v.score != null ? ` · ${(100 * v.score).toFixed(0)} % against the other grounds` : "";
    const together = v.name !== msg.label ? " (the robot's motion does not tell these apart)" : "";
    w.textContent = `From the last ${msg.need} samples${against}${together} · distance to known ${msg.distance.toFixed(1)}.`;
  }
}

// The last minute of α1..3 (top, 0 to 1.5) and β1..3 (bottom, ±0.3): x, y, θ in three colours.
export function drawSlip() {
  const cv = $("slip-plot"), ctx = cv.getContext("2d");
  const dpr = window.devicePixelRatio || 1;
  const w = cv.clientWidth, h = cv.clientHeight, half = h / 2;
  if (cv.width !== Math.round(w * dpr) || cv.height !== Math.round(h * dpr)) {
    cv.width = Math.round(w * dpr);
    cv.height = Math.round(h * dpr);
  }
  ctx.setTransform(dpr, 0, 0, dpr, 0, 0);
  ctx.clearRect(0, 0, w, h);
  ctx.fillStyle = "rgba(255,255,255,0.04)";
  ctx.fillRect(0, 0, w, half - 2);
  ctx.fillRect(0, half + 2, w, half - 2);
  ctx.font = "10px system-ui, sans-serif";
  ctx.fillStyle = "#8a96a3";
  ctx.fillText("α 1.0", 2, half - 2 - (1.0 / 1.5) * (half - 4) + 3);
  ctx.fillText("β 0", 2, half + 2 + (half - 4) / 2 + 3);
  const pts = state.slip;
  if (pts.length < 2) return;
  // The last minute, or all of it while there is less (so a fresh plot is not a sliver).
  const t1 = pts[pts.length - 1][0], span = Math.min(60000, Math.max(10000, t1 - pts[0][0]));
  const x = (t) => w - ((t1 - t) / span) * w;
  const colours = ["#ff8c69", "#7bd88f", "#6cb6ff"];
  for (let k = 0; k < 3; k++) {
    for (const [which, lo, hi, top] of [[1, 0, 1.5, 0], [2, -0.3, 0.3, half + 2]]) {
      ctx.beginPath();
      pts.forEach((p, n) => {
        const v = Math.min(hi, Math.max(lo, p[which][k]));
        const y = top + (half - 4) * (1 - (v - lo) / (hi - lo));
        n ? ctx.lineTo(x(p[0]), y) : ctx.moveTo(x(p[0]), y);
      });
      ctx.strokeStyle = colours[k];
      ctx.lineWidth = 1.5;
      ctx.stroke();
    }
  }
}
