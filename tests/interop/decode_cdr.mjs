// Decodes the CDR channels of an MCAP file with Foxglove's own ROS 2 decoders
// (@foxglove/rosmsg parses the ros2msg schema, @foxglove/rosmsg2-serialization reads the
// CDR), as Foxglove does, and prints every Nth message of each such channel as JSON.
import { open } from "node:fs/promises";
import { McapIndexedReader } from "@mcap/core";
import { parse } from "@foxglove/rosmsg";
import { MessageReader } from "@foxglove/rosmsg2-serialization";
import { decompress as zstdDecompress } from "fzstd";
import lz4 from "lz4js";

const [path, everyArg] = process.argv.slice(2);
const every = Number(everyArg ?? 100);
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
await handle.close();
