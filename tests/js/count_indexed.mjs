// The indexed TypeScript MCAP reader Foxglove and Lichtblick open files with (@mcap/core McapIndexedReader).
// usage: node count_indexed.mjs FILE.mcap  ->  one JSON line: messages per topic read through the chunk
// indexes, the chunk count and compressions, the statistics' message count; {"error": ...} if it cannot open.
import { open } from "node:fs/promises";
import { McapIndexedReader } from "@mcap/core";
import { decompress as zstdDecompress } from "fzstd";
import lz4 from "lz4js";

const decompressHandlers = {
  zstd: (buf, size) => zstdDecompress(buf, new Uint8Array(Number(size))),
  lz4: (buf, size) => lz4.decompress(buf, Number(size)),
};
const fh = await open(process.argv[2], "r");
const readable = {
  size: async () => BigInt((await fh.stat()).size),
  read: async (offset, length) => {
    const buf = new Uint8Array(Number(length));
    const { bytesRead } = await fh.read(buf, 0, Number(length), Number(offset));
    if (bytesRead !== Number(length)) throw new Error(`short read at ${offset}`);
    return buf;
  },
};
try {
  const reader = await McapIndexedReader.Initialize({ readable, decompressHandlers });
  const perTopic = {};
  let n = 0;
  for await (const msg of reader.readMessages({ validateCrcs: true })) {
    const t = reader.channelsById.get(msg.channelId).topic;
    perTopic[t] = (perTopic[t] ?? 0) + 1;
    n++;
  }
  console.log(JSON.stringify({ indexed: n, perTopic, chunkIndexes: reader.chunkIndexes.length,
    statisticsMessageCount: Number(reader.statistics?.messageCount ?? -1),
    compression: [...new Set(reader.chunkIndexes.map((c) => c.compression))] }));
} catch (e) {
  console.log(JSON.stringify({ error: String(e.message ?? e).slice(0, 200) }));
}
await fh.close();
