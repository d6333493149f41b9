// Replaying a recording: the page in replay mode (the replay bar instead of driving and
// recording), the bar's play/pause, seek and speed, the K, J and L keys, and the replay
// status the server streams.

import { $, state } from "./state.js";
import { map } from "./views.js";
import { send } from "./connection.js";
import { setPill, updateControl } from "./status.js";

// A replay: the replay bar instead of driving; the server streams the recording.
export function setupReplay() {
  const r = state.replay;
  $("replay-bar").hidden = !r;
  document.body.dataset.replay = String(!!r);
  if (!r) return;
  $("record").closest(".record-row").style.display = "none";
  for (const id of ["take-control", "release-control", "estop"]) $(id).disabled = true;
  $("title").textContent = `REPLAY · ${r.file.split("/").pop()} · ${$("title").textContent}`;
  $("control-hint").textContent = "A replay: nothing is sent to any robot. K plays and pauses, J and L step 5 s.";
  $("replay-seek").max = r.duration.toFixed(2);
  setPill("link-state", "replay", r.cut ? "replay (file cut short)" : "replay");
  updateControl();
}

export function updateReplay(s) {
  state.replayStatus = s;
  $("replay-play").textContent = s.playing ? "❚❚" : "▶";
  if (!state.seeking) $("replay-seek").value = s.t.toFixed(2);
  $("replay-time").textContent = `${s.t.toFixed(1)} / ${s.duration.toFixed(1)} s`;
  if (document.activeElement !== $("replay-speed")) $("replay-speed").value = String(s.speed);
}

function replaySeek(t) {
  // The trail starts over from where the replay goes.
  map.trail = [];
  send({ type: "replay", seek: t });
}

export function installReplayControls() {
  $("replay-play").onclick = () => send({ type: "replay", play: !(state.replayStatus && state.replayStatus.playing) });
  $("replay-seek").oninput = () => (state.seeking = true);
  $("replay-seek").onchange = () => {
    state.seeking = false;
    replaySeek(parseFloat($("replay-seek").value));
  };
  $("replay-speed").onchange = () => send({ type: "replay", speed: parseFloat($("replay-speed").value) });
  window.addEventListener("keydown", (e) => {
    if (!state.replay || e.target instanceof HTMLInputElement) return;
    const s = state.replayStatus;
    if (e.code === "KeyK") $("replay-play").click();
    else if (s && (e.code === "KeyJ" || e.code === "KeyL")) replaySeek(Math.max(0, s.t + (e.code === "KeyL" ? 5 : -5)));
  });
}
