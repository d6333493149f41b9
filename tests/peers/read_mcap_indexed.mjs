// Reads an MCAP file with Foxglove's own indexed reader (npm `@mcap/core`'s
// `McapIndexedReader`, zstd chunks through `@mcap/support`), as Foxglove does when it opens
// a finished file: footer, summary, chunk and message indexes. Prints {"messages",
// "topics": {topic: count}, "attachments", "metadata", "summary_count"} and exits 0, or
// prints the reader's error on stderr and exits 1. Used by the recording tests.
//
//     node tests/peers/read_mcap_indexed.mjs FILE.mcap
import { readFileSync } from "node:fs";
import { McapIndexedReader } from "@mcap/core";
import { loadDecompressHandlers } from "@mcap/support";

const bytes = readFileSync(process.argv[2]);
const readable = {
  size: async () => BigInt(bytes.length),
  read: async (offset, size) => bytes.subarray(Number(offset), Number(offset + size)),
};
try {
  const reader = await McapIndexedReader.Initialize({
    readable,
    decompressHandlers: await loadDecompressHandlers(),
  });
  const topics = {};
  let messages = 0;
  for await (const m of reader.readMessages()) {
    messages += 1;
    const t = reader.channelsById.get(m.channelId)?.topic ?? `#${m.channelId}`;
    topics[t] = (topics[t] ?? 0) + 1;
  }
  console.log(JSON.stringify({
    messages,
    topics,
    attachments: reader.attachmentIndexes.length,
    metadata: reader.metadataIndexes.length,
    summary_count: Number(reader.statistics?.messageCount ?? -1n),
  }));
} catch (e) {
  console.error(`McapIndexedReader: ${e.message}`);
  process.exit(1);
}
