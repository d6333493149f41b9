// The page's layout choices: the map legend folds away on short or narrow screens (and
// again when the screen turns or the window shrinks to one) and the
// research cards (terrain, slip, recording) start folded, so that the driving essentials
// fit without scrolling; what the operator opens or closes is remembered by this browser.

import { $ } from "./state.js";

// Room for the legend shown from the start.
export const roomy = () => innerHeight >= 700 && innerWidth > 900;

const KEY = "tracksight.cards";

function remembered() {
  try {
    return JSON.parse(localStorage.getItem(KEY) || "{}") || {};
  } catch {
    return {};
  }
}

export function installLayout() {
  const saved = remembered();
  for (const card of document.querySelectorAll("details.research")) {
    // Folded unless the operator opened it here before: driving comes first.
    const open = saved[card.id] ?? false;
    // Setting `open` fires a toggle of its own: only the operator's are remembered.
    if (open) card.dataset.auto = "true";
    card.open = open;
    card.addEventListener("toggle", () => {
      if (card.dataset.auto) {
        delete card.dataset.auto;
        return;
      }
      const now = remembered();
      now[card.id] = card.open;
      try {
        localStorage.setItem(KEY, JSON.stringify(now));
      } catch {
        // Private mode: the choice lasts this page only.
      }
    });
  }
  const legend = $("legend");
  const show = (on) => legend.setAttribute("aria-expanded", String(on));
  show(roomy());
  // A tablet turned or a window resized across that line folds or shows it again: a legend
  // opened on a laptop would otherwise cover a phone-sized map.
  let wasRoomy = roomy();
  addEventListener("resize", () => {
    if (roomy() === wasRoomy) return;
    wasRoomy = roomy();
    show(wasRoomy);
  });
  // "what the marks mean" opens the Map key card and brings it into view, without folding
  // the legend.
  const toggle = (e) => {
    const marks = e.target.closest && e.target.closest(".legend-marks-toggle");
    if (!marks) return show(legend.getAttribute("aria-expanded") !== "true");
    const key = $("key-card");
    key.open = true;
    key.scrollIntoView({ block: "nearest" });
  };
  legend.addEventListener("click", toggle);
  legend.addEventListener("keydown", (e) => {
    if (e.key === "Enter") toggle(e);
  });
}
