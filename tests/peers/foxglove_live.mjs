// A Foxglove user's live connection, with Foxglove's own client (npm
// `@foxglove/ws-protocol`'s `FoxgloveClient`, over Node's WebSocket): connects to URL,
// subscribes to each TOPIC as it is advertised, decodes each message's JSON, and once every
// topic has at least its N messages (or after 20 s) prints {"server", "channels", "schemas":
// {topic: name}, "counts": {topic: n}, "seconds", "rate", "last": {topic: message}
// (not /scene's: "sceneIds", the entities it showed), "frames" (every /tf "parent>child"
// seen, sorted), "statuses": [...], "readOnly"} and exits. It also asks to publish, which a read-only server
// must refuse with a status message. Used by the live Foxglove test.
//
//     node --experimental-websocket tests/peers/foxglove_live.mjs ws://HOST:PORT /telemetry:50 /scene:1
import ws_protocol from "@foxglove/ws-protocol";

const { FoxgloveClient } = ws_protocol;

const [url, ...asked] = process.argv.slice(2);
const want = Object.fromEntries(asked.map((a) => [a.split(":")[0], Number(a.split(":")[1] ?? 1)]));
const topics = Object.keys(want);
const ws = new WebSocket(url, [FoxgloveClient.SUPPORTED_SUBPROTOCOL]);
const client = new FoxgloveClient({ ws });
const topicOf = new Map();
const schemas = {};
const counts = {};
const last = {};
const statuses = [];
const sceneIds = new Set();
const frames = new Set();
let server = null;
let channels = 0;
let first = null;
const decoder = new TextDecoder();
const done = () => {
  const seconds = first === null ? 0 : (performance.now() - first) / 1000;
  const total = Object.values(counts).reduce((a, b) => a + b, 0);
  console.log(JSON.stringify({
    server, channels, schemas, counts, seconds, rate: seconds > 0 ? total / seconds : 0,
    last, sceneIds: [...sceneIds].sort(), frames: [...frames].sort(), statuses,
    readOnly: statuses.some((s) => s.level >= 1 && /read-only/.test(s.message)),
  }));
  client.close();
  process.exit(0);
};
setTimeout(done, 20000);
client.on("error", (e) => { console.error(`FoxgloveClient: ${e.message ?? e}`); process.exit(1); });
client.on("serverInfo", (info) => { server = info.name; });
client.on("status", (s) => statuses.push(s));
client.on("advertise", (chans) => {
  channels += chans.length;
  for (const c of chans) {
    if (!topics.includes(c.topic)) continue;
    schemas[c.topic] = c.schemaName;
    topicOf.set(client.subscribe(c.id), c.topic);
    counts[c.topic] = 0;
  }
  // A read-only server refuses a client's channel.
  ws.send(JSON.stringify({ op: "advertise", channels: [{ id: 1, topic: "/cmd_vel", encoding: "json", schemaName: "x" }] }));
});
client.on("message", ({ subscriptionId, data }) => {
  const topic = topicOf.get(subscriptionId);
  if (topic === undefined) return;
  first ??= performance.now();
  const msg = JSON.parse(decoder.decode(new Uint8Array(data.buffer, data.byteOffset, data.byteLength)));
  counts[topic] += 1;
  if (topic === "/scene") for (const e of msg.entities) sceneIds.add(e.id);
  else last[topic] = msg;
  if (topic === "/tf") frames.add(`${msg.parent_frame_id}>${msg.child_frame_id}`);
  if (topics.every((t) => (counts[t] ?? 0) >= want[t]) && statuses.length > 0) done();
});
