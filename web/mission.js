// A mission (`serve --mission`): the bar over the map (condition, clock, found, collisions,
// failures; start and stop) and, when a trial ends, the results card beside the seed's
// Table 7.1 with a 0-5 rating and a comment.

import { $, state } from "./state.js";
import { send } from "./connection.js";
import { map } from "./views.js";

// The seed's Table 7.1: (mean, sd) for its traditional and proposed architectures.
const SEED = {
  time: [[168, 58], [81, 43]],
  collisions: [[2.5, 0.5], [0, 0]],
  failures: [[1.33, 1.03], [0, 0]],
};

const clock = (s) => {
  if (s == null || !isFinite(s)) return "—";
  const r = Math.round(s);
  return `${Math.floor(r / 60)}:${String(r % 60).padStart(2, "0")}`;
};
let shownResult = null;

export function onMission(msg) {
  state.mission = msg;
  map.setMission(msg);
  const bar = $("mission-bar");
  bar.hidden = false;
  const t = msg.trial;
  const running = t && t.end == null;
  $("mission-name").textContent = msg.name;
  $("mission-idle").hidden = running;
  $("mission-live").hidden = !running;
  if (t) {
    const found = t.objects.filter((o) => o.found_s != null).length;
    $("mission-condition").textContent = t.condition;
    $("mission-clock").textContent = `${clock(t.t)} / ${clock(t.time_limit_s)}`;
    $("mission-found").textContent = `found ${found}/${t.objects.length}`;
    $("mission-collisions").textContent = `collisions ${t.collisions}`;
    $("mission-failures").textContent = `failures ${t.failures}`;
    bar.dataset.condition = t.condition;
  }
  if (msg.result && msg.result.id !== shownResult) {
    shownResult = msg.result.id;
    showResult(msg.result);
  }
}

function showResult(r) {
  const pair = ([m, sd], digits = 2) => `${m.toFixed(digits)} (${sd.toFixed(digits)})`;
  const rows = [
    ["time to find all", r.found === r.objects ? clock(r.time_s) : `not all found (${clock(r.time_s)})`, `${clock(SEED.time[0][0])} (${SEED.time[0][1]} s)`, `${clock(SEED.time[1][0])} (${SEED.time[1][1]} s)`],
    ["objects found", `${r.found} of ${r.objects}`, "3 of 3", "3 of 3"],
    ["collisions", String(r.collisions), pair(SEED.collisions[0]), pair(SEED.collisions[1])],
    ["failures (reset to start)", String(r.failures), pair(SEED.failures[0]), pair(SEED.failures[1])],
  ];
  const table = $("mission-table");
  table.replaceChildren();
  const head = document.createElement("tr");
  for (const h of ["", `this trial (${r.condition})`, "seed: traditional", "seed: proposed"]) {
    const th = document.createElement("th");
    th.textContent = h;
    head.append(th);
  }
  table.append(head);
  for (const row of rows) {
    const tr = document.createElement("tr");
    for (const cell of row) {
      const td = document.createElement("td");
      td.textContent = cell;
      tr.append(td);
    }
    table.append(tr);
  }
  $("mission-result-title").textContent = `Trial over: ${r.end === "all_found" ? "all objects found" : r.end === "time_up" ? "time is up" : "stopped"}`;
  $("mission-rating").value = "";
  $("mission-comment").value = "";
  $("mission-rated").hidden = true;
  $("mission-result").dataset.trial = r.id || "";
  $("mission-result").hidden = false;
}

export function installMission() {
  $("mission-start").onclick = () => {
    if (!state.youControl) {
      $("mission-note").textContent = "Take control first.";
      return;
    }
    $("mission-note").textContent = "";
    send({ type: "mission_start", condition: $("mission-select").value });
  };
  $("mission-stop").onclick = () => send({ type: "mission_stop" });
  $("mission-close").onclick = () => ($("mission-result").hidden = true);
  $("mission-rate").onclick = () => {
    const rating = parseFloat($("mission-rating").value);
    if (!(rating >= 0 && rating <= 5)) {
      $("mission-rated").hidden = false;
      $("mission-rated").textContent = "Choose a rating from 0 to 5.";
      return;
    }
    const comment = $("mission-comment").value.trim();
    send({ type: "mission_rate", trial: $("mission-result").dataset.trial, rating, comment: comment || null });
    $("mission-rated").hidden = false;
    $("mission-rated").textContent = "Thank you: your rating is saved with the trial.";
  };
}
