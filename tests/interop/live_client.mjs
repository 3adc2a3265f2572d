// A Foxglove WebSocket client made of Foxglove's own protocol library
// (@foxglove/ws-protocol's FoxgloveClient over the `ws` WebSocket): connects to
// URL (retrying until it is up), subscribes to the TOPICS (comma-separated) it sees
// advertised, decodes each message with the advertised schema (ros2msg + CDR with
// @foxglove/rosmsg and @foxglove/rosmsg2-serialization, as Foxglove does; JSON), and when
// the server closes the connection prints one JSON object: the advertised channels and
// the messages received (topic, log time, wall time of arrival, decoded body).
import wsProtocol from "@foxglove/ws-protocol";
import { parse } from "@foxglove/rosmsg";
import { MessageReader } from "@foxglove/rosmsg2-serialization";
import WebSocket from "ws";

const { FoxgloveClient } = wsProtocol;

const [url, topicsArg, timeoutArg] = process.argv.slice(2);
const wanted = new Set(topicsArg.split(","));
const deadline = Date.now() + 1000 * Number(timeoutArg ?? 60);

const channels = [];
const decoders = new Map(); // subscription id -> [topic, decode]
const messages = [];
let serverInfo = null;

// the handlers are on the client before the socket opens: the server speaks first
function listen(client) {
  client.on("serverInfo", (info) => {
    serverInfo = info;
  });
  client.on("advertise", (advertised) => {
    for (const c of advertised) {
      channels.push(c);
      if (!wanted.has(c.topic)) continue;
      let decode;
      if (c.encoding === "cdr" && c.schemaEncoding === "ros2msg") {
        const reader = new MessageReader(parse(c.schema, { ros2: true }));
        decode = (data) => reader.readMessage(data);
      } else if (c.encoding === "json") {
        decode = (data) => JSON.parse(new TextDecoder().decode(data));
      } else {
        throw new Error(`no decoder for ${c.encoding} / ${c.schemaEncoding}`);
      }
      decoders.set(client.subscribe(c.id), [c.topic, decode]);
    }
  });
  client.on("message", ({ subscriptionId, timestamp, data }) => {
    const [topic, decode] = decoders.get(subscriptionId);
    const bytes = new Uint8Array(data.buffer, data.byteOffset, data.byteLength);
    messages.push({
      topic,
      log_time_ns: timestamp.toString(),
      arrival_ms: performance.now(),
      body: decode(bytes),
    });
  });
}

function connect() {
  return new Promise((resolve, reject) => {
    // FoxgloveClient takes the socket as the browser's WebSocket API gives it
    const ws = new WebSocket(url, [FoxgloveClient.SUPPORTED_SUBPROTOCOL]);
    const client = new FoxgloveClient({ ws });
    listen(client);
    ws.once("error", reject);
    ws.once("open", () => resolve([ws, client]));
  });
}

let ws, client;
for (;;) {
  try {
    [ws, client] = await connect();
    break;
  } catch (error) {
    if (Date.now() > deadline) throw error;
    await new Promise((r) => setTimeout(r, 20));
  }
}
const timer = setTimeout(() => ws.close(), Math.max(0, deadline - Date.now()));
await new Promise((resolve) => client.on("close", resolve));
clearTimeout(timer);
console.log(
  JSON.stringify({ serverInfo, channels, messages }, (k, v) =>
    ArrayBuffer.isView(v) ? Array.from(v) : typeof v === "bigint" ? v.toString() : v,
  ),
);
