// Reads an MCAP file with Foxglove's TypeScript implementation (@mcap/core), validating
// CRCs, and prints what it found as JSON: the independent reader of the test suite.
import { open } from "node:fs/promises";
import { McapIndexedReader } from "@mcap/core";
import { decompress as zstdDecompress } from "fzstd";
import lz4 from "lz4js";

const path = process.argv[2];
const handle = await open(path, "r");
const readable = {
  size: async () => BigInt((await handle.stat()).size),
  read: async (offset, length) => {
    const buffer = new Uint8Array(Number(length));
    await handle.read(buffer, 0, Number(length), Number(offset));
    return buffer;
  },
};
const decompressHandlers = {
  zstd: (data, size) => zstdDecompress(data, new Uint8Array(Number(size))),
  lz4: (data, size) => lz4.decompress(data, Number(size)),
};
const reader = await McapIndexedReader.Initialize({ readable, decompressHandlers });
const counts = {};
const topics = new Map([...reader.channelsById].map(([id, c]) => [id, c.topic]));
let first = null;
let last = null;
let markers = 0;
const decoder = new TextDecoder();
for await (const message of reader.readMessages({ validateCrcs: true })) {
  const topic = topics.get(message.channelId);
  counts[topic] = (counts[topic] ?? 0) + 1;
  if (topic === "/vsqp/markers") {
    JSON.parse(decoder.decode(message.data));
    markers += 1;
  }
  first = first === null ? message.logTime : first;
  last = message.logTime;
}
const schemas = Object.fromEntries(
  [...reader.channelsById].map(([, c]) => [c.topic, reader.schemasById.get(c.schemaId)?.name]),
);
console.log(JSON.stringify({
  counts,
  schemas,
  markers,
  first_ns: first === null ? null : first.toString(),
  last_ns: last === null ? null : last.toString(),
  statistics: reader.statistics ? Number(reader.statistics.messageCount) : null,
  metadata: reader.metadataIndexes.map((m) => m.name),
}));
await handle.close();
