// An operator as a browser is one: a WebSocket client (Node's own, which answers pings
// by itself) that takes control, sends a goal and prints "driving" once the robot drives
// itself there. The test then freezes this process with SIGSTOP.
// Usage: node --experimental-websocket operator.mjs ws://HOST:PORT/ws X Y
const [url, gx, gy] = process.argv.slice(2);
const ws = new WebSocket(url);
let asked = false;
let said = false;
ws.onmessage = (e) => {
  const m = JSON.parse(e.data);
  if (m.type === "telemetry" && m.link === "ok" && !asked) {
    asked = true;
    ws.send(JSON.stringify({ type: "take_control" }));
  }
  if (m.type === "control" && m.you) ws.send(JSON.stringify({ type: "goal", x: Number(gx), y: Number(gy) }));
  if (m.type === "telemetry" && m.cmd_source === "auto" && m.twist.v > 0.05 && !said) {
    said = true;
    console.log("driving");
  }
};
ws.onclose = () => process.exit(0);
