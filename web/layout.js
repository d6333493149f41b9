// The page's layout choices that depend on the screen: the map legend and the research
// cards (terrain, slip, recording) fold away on short or narrow screens, so that the
// driving essentials fit without scrolling; what the operator opens or closes is
// remembered by this browser.

import { $ } from "./state.js";

// Room for everything: research cards open, the legend shown.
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
    const open = saved[card.id] ?? roomy();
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
  legend.addEventListener("click", () => show(legend.getAttribute("aria-expanded") !== "true"));
  legend.addEventListener("keydown", (e) => {
    if (e.key === "Enter") show(legend.getAttribute("aria-expanded") !== "true");
  });
}
