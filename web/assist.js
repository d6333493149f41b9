// What assist is doing, in words an operator reads at a glance, from one telemetry
// message: "ASSIST: slowing to 40 %, steering right". Pure (no DOM): node tests it.

// null when assist is off; "ASSIST on" while it leaves the command alone.
export function assistText(t) {
  if (!t || t.mode !== "assist") return null;
  const op = t.cmd_operator || t.cmd, cmd = t.cmd;
  if (t.cmd_source === "assist_wait") {
    const still = Math.abs(cmd.v) < 0.02 && Math.abs(cmd.w) < 0.02;
    return still ? "ASSIST: checking your command, holding still"
      : "ASSIST: checking your command, holding the last safe one";
  }
  if (t.cmd_source !== "assist") return "ASSIST on: your command is safe";
  // Backing out of where the robot is held: straightened, never held for fear of sticking.
  if (op.v < -0.02 && cmd.v < -0.02) return "ASSIST: backing out straight";
  const parts = [];
  if (Math.abs(op.v) > 0.02) {
    const r = Math.max(0, cmd.v / op.v);
    if (r < 0.05) parts.push(op.v > 0 ? "stopping, back out to get clear" : "stopping");
    else if (r < 0.95) parts.push(`slowing to ${Math.round(r * 100)} %`);
  }
  const dw = cmd.w - op.w;
  if (dw > 0.05) parts.push("steering left");
  else if (dw < -0.05) parts.push("steering right");
  return `ASSIST: ${parts.length ? parts.join(", ") : "adjusting your command"}`;
}
