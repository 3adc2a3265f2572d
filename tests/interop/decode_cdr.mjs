// Decodes the CDR channels of an MCAP file with Foxglove's own ROS 2 decoders
// (@foxglove/rosmsg parses the ros2msg schema, @foxglove/rosmsg2-serialization reads the
// CDR), as Foxglove does, and prints every Nth message of each such channel as JSON.
import { openMcap } from "./open_mcap.mjs";
import { parse } from "@foxglove/rosmsg";
import { MessageReader } from "@foxglove/rosmsg2-serialization";

const [path, everyArg] = process.argv.slice(2);
const every = Number(everyArg ?? 100);
const { reader, close } = await openMcap(path);
const readers = new Map();
const seen = {};
const out = {};
for await (const message of reader.readMessages()) {
  const channel = reader.channelsById.get(message.channelId);
  if (channel.messageEncoding !== "cdr") continue;
  let decoder = readers.get(channel.id);
  if (decoder === undefined) {
    const schema = reader.schemasById.get(channel.schemaId);
    const text = new TextDecoder().decode(schema.data);
    decoder = new MessageReader(parse(text, { ros2: true }));
    readers.set(channel.id, decoder);
  }
  const n = seen[channel.topic] ?? 0;
  seen[channel.topic] = n + 1;
  if (n % every !== 0) continue;
  const body = decoder.readMessage(message.data);
  (out[channel.topic] ??= []).push({ log_time_ns: message.logTime.toString(), body });
}
console.log(JSON.stringify(out, (k, v) => (ArrayBuffer.isView(v) ? Array.from(v) : v)));
await close();
