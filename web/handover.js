// Hand-over requests (issue 43, item 8): a notice in the top bar, in view whatever the
// cards' scroll. The controller asked sees who asks, a countdown and Give control / Keep
// control; the one who asked sees that it waits, for whom and how long; anyone else sees
// who asks whom. The countdown is the server's (`request_expires_in_s` in each `control`
// message), so every page counts down to the same moment; unanswered, the server refuses
// the request by itself. How a request ended is said to its two parties for 8 s.
// Also here: the name this page goes by, when another operator already had the one given.

import { $, state } from "./state.js";
import { send } from "./connection.js";
import { who } from "./status.js";

// How long the end of a request stays said (ms).
const END_SHOWN_MS = 8000;
// Under this many seconds left, the countdown turns urgent.
const URGENT_S = 10;

const secs = (s) => (Number.isInteger(s) ? `${s} s` : `${s.toFixed(1)} s`);

// A new session: nothing pending is known until its first `control`.
export function resetHandover() {
  state.request = null;
  state.handoverEnd = null;
}

// A `control` message: the pending request and its deadline on this page's clock, and, when
// a request this page was party to just ended, what to say about it.
export function onControlRequest(msg) {
  const prev = state.request;
  const now = msg.request_from != null && msg.controller != null
    ? { from: msg.request_from, fromName: msg.request_from_name, to: msg.controller }
    : null;
  state.requestTimeoutS = msg.request_timeout_s;
  if (now) {
    state.requestDeadlineAt = performance.now() + 1000 * (msg.request_expires_in_s ?? msg.request_timeout_s ?? 0);
    state.handoverEnd = null;
  }
  const e = msg.request_ended;
  if (prev && (!now || now.from !== prev.from) && e && e.from === prev.from) {
    const text = endText(e, msg);
    if (text) {
      const good = e.outcome === "handed_over" || (e.to === state.clientId && e.outcome !== "withdrawn");
      state.handoverEnd = { text, good, until: performance.now() + END_SHOWN_MS };
    }
  }
  // The buttons answer once per request.
  if (!now || !prev || now.from !== prev.from) {
    $("handover-give").disabled = false;
    $("handover-keep").disabled = false;
  }
  state.request = now;
  showName(msg.you_name);
}

// What the end of a request says to the one who asked and to the controller asked (nothing
// to anyone else).
function endText(e, msg) {
  const me = state.clientId;
  const from = who(e.from, e.from_name), to = who(e.to, e.to_name);
  const timeout = secs(msg.request_timeout_s);
  if (e.from === me) {
    switch (e.outcome) {
      case "handed_over": return `${to} handed control to you`;
      case "refused": return `${to} kept control: your request was refused`;
      case "expired": return `Your request expired after ${timeout} unanswered: ${to} kept control`;
      case "replaced": return `Your request was replaced by ${who(msg.request_from, msg.request_from_name)}'s, which ${to} is asked now`;
      case "controller_left": return `Your request ended: ${to} left control, nobody is in control now`;
      default: return null;
    }
  }
  if (e.to === me) {
    switch (e.outcome) {
      case "handed_over": return `You handed control to ${from}`;
      case "refused": return `You kept control: ${from}'s request was refused`;
      case "expired": return `${from}'s request expired after ${timeout} unanswered: you kept control`;
      case "withdrawn": return `${from} disconnected: the request is withdrawn`;
      default: return null;
    }
  }
  return null;
}

function setText(el, text) {
  if (el.textContent !== text) el.textContent = text;
}

// The notice as of now (each frame: the countdown).
export function updateHandover() {
  const n = $("handover");
  const r = state.connected && !state.replay ? state.request : null;
  const me = state.clientId;
  let kind = null, text = "", count = "", left = null;
  if (r) {
    left = Math.max(0, (state.requestDeadlineAt - performance.now()) / 1000);
    count = ` · ${Math.ceil(left)} s`;
    if (r.to === me && state.youControl) {
      kind = "asked";
      text = `${who(r.from, r.fromName)} asks for control`;
    } else if (r.from === me) {
      kind = "waiting";
      text = `You asked for control: waiting for ${who(r.to)} to answer`;
    } else {
      kind = "watching";
      text = `${who(r.from, r.fromName)} asks ${who(r.to)} for control`;
    }
  } else if (state.handoverEnd && performance.now() < state.handoverEnd.until && state.connected) {
    kind = state.handoverEnd.good ? "ended" : "ended-bad";
    text = state.handoverEnd.text;
  }
  n.hidden = !kind;
  if (!kind) return;
  if (n.dataset.kind !== kind) n.dataset.kind = kind;
  setText($("handover-text"), text);
  setText($("handover-count"), count);
  $("handover-count").hidden = !count;
  $("handover-buttons").hidden = kind !== "asked";
  const urgent = left != null && left < URGENT_S;
  if (n.dataset.urgent !== String(urgent)) n.dataset.urgent = String(urgent);
  const share = left == null || !state.requestTimeoutS ? 0 : Math.min(1, left / state.requestTimeoutS);
  $("handover-bar").style.width = `${(100 * share).toFixed(1)}%`;
}

// The name this page goes by, said under the name field when it is not the one given.
function showName(name) {
  const note = $("name-note");
  const given = $("operator-name").value.trim();
  const differs = !!name && !!given && name !== given;
  note.hidden = !differs;
  if (differs) setText(note, `Another operator goes by "${given}": you are shown as "${name}"`);
}

export function installHandover() {
  const answer = (accept) => {
    $("handover-give").disabled = true;
    $("handover-keep").disabled = true;
    send({ type: "answer_control", accept });
  };
  $("handover-give").onclick = () => answer(true);
  $("handover-keep").onclick = () => answer(false);
}
