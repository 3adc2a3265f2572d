// Reads an MCAP file with Foxglove's TypeScript implementation (@mcap/core), validating
// CRCs, and prints what it found as JSON: the independent reader of the test suite.
import { openMcap } from "./open_mcap.mjs";

const path = process.argv[2];
const { reader, close } = await openMcap(path);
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
await close();
