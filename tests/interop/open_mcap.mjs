// An indexed reader of an MCAP file with Foxglove's TypeScript implementation
// (@mcap/core), with the chunk decompressors our logs use: shared by the scripts here.
import { open } from "node:fs/promises";
import { McapIndexedReader } from "@mcap/core";
import { decompress as zstdDecompress } from "fzstd";
import lz4 from "lz4js";

export async function openMcap(path) {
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
  return { reader, close: () => handle.close() };
}
