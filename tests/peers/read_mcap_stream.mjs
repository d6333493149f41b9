// Reads an MCAP file with Foxglove's own stream reader (npm `@mcap/core`'s
// `McapStreamReader`, zstd chunks through `@mcap/support`), as Foxglove does when it opens
// a file it cannot index. Prints {"messages", "topics": {topic: count}, "footer", "done"}
// and exits 0, or prints the reader's error on stderr and exits 1. Used by the recording
// tests (`npm ci --prefix tests/peers` installs the two packages).
//
//     node tests/peers/read_mcap_stream.mjs FILE.mcap
import { readFileSync } from "node:fs";
import { McapStreamReader } from "@mcap/core";
import { loadDecompressHandlers } from "@mcap/support";

const reader = new McapStreamReader({ decompressHandlers: await loadDecompressHandlers() });
reader.append(readFileSync(process.argv[2]));
const topicOf = new Map();
const topics = {};
let messages = 0;
let footer = false;
try {
  for (let rec = reader.nextRecord(); rec; rec = reader.nextRecord()) {
    if (rec.type === "Channel") topicOf.set(rec.id, rec.topic);
    else if (rec.type === "Message") {
      messages += 1;
      const t = topicOf.get(rec.channelId) ?? `#${rec.channelId}`;
      topics[t] = (topics[t] ?? 0) + 1;
    } else if (rec.type === "Footer") footer = true;
  }
} catch (e) {
  console.error(`McapStreamReader: ${e.message} (after ${messages} messages)`);
  process.exit(1);
}
console.log(JSON.stringify({ messages, topics, footer, done: reader.done() }));
