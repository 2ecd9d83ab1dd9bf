// The reference Foxglove WebSocket client (@foxglove/ws-protocol) against a `hunt view` server.
// usage: node ws_client.js PORT [--close-after N] [--timeout S]
// Prints one JSON line per advertised channel ({"advertise": ...}) and per message received ({"m": topic,
// "t": timestamp, "n": bytes, "tick": the tick of a JSON message that has one}); subscribes to every channel.
// Ends on the world's summary, after N world states (--close-after), or after S seconds (exit code 2); exit code 3:
// no server there.
const { FoxgloveClient } = require("@foxglove/ws-protocol");
const WebSocket = require("ws");

const args = process.argv.slice(2);
const port = args[0];
const opt = (name, dflt) => { const i = args.indexOf(name); return i >= 0 ? Number(args[i + 1]) : dflt; };
const closeAfter = opt("--close-after", Infinity);
const timeout = opt("--timeout", 120);
// foxglove-sdk servers accept only the subprotocol "foxglove.sdk.v1"; FoxgloveClient still names the older
// "foxglove.websocket.v1" (a server offered only that answers 400). Offer both; the server picks.
const ws = new WebSocket(`ws://127.0.0.1:${port}`, ["foxglove.sdk.v1", FoxgloveClient.SUPPORTED_SUBPROTOCOL]);
const client = new FoxgloveClient({ ws });
const subs = new Map();
let worlds = 0;
let done = false;
// process.exit() would cut the lines still buffered for a pipe: set the code and let node end on its own
const finish = (code) => {
  if (done) return;
  done = true; clearTimeout(timer); process.exitCode = code; client.close();
  setTimeout(() => process.exit(code), 10000).unref();
};
const timer = setTimeout(() => { console.error("timeout"); finish(2); }, timeout * 1000);
let opened = false;
client.on("open", () => { opened = true; console.log(JSON.stringify({ open: true })); });
// not up yet: exit 3 at once (the caller retries); gone before the end: exit 4
client.on("close", () => finish(opened ? 4 : 3));
client.on("serverInfo", (info) => console.log(JSON.stringify({ serverInfo: { name: info.name } })));
client.on("error", (e) => console.error("error", e?.message ?? e));
client.on("advertise", (channels) => {
  for (const ch of channels) {
    console.log(JSON.stringify({ advertise: { topic: ch.topic, encoding: ch.encoding, schemaName: ch.schemaName,
      schemaEncoding: ch.schemaEncoding, schemaLength: ch.schema.length } }));
    subs.set(client.subscribe(ch.id), ch);
  }
});
client.on("message", ({ subscriptionId, timestamp, data }) => {
  const ch = subs.get(subscriptionId);
  if (!ch || done) return;
  const bytes = new Uint8Array(data.buffer, data.byteOffset, data.byteLength);
  const out = { m: ch.topic, t: timestamp.toString(), n: bytes.length };
  if (ch.encoding === "json") {
    const msg = JSON.parse(new TextDecoder().decode(bytes));
    if (typeof msg.tick === "number") out.tick = msg.tick;
  }
  console.log(JSON.stringify(out));
  if (ch.topic.endsWith("/world/state") && ++worlds >= closeAfter) finish(0);
  if (ch.topic.endsWith("/world/summary")) finish(0);
});
