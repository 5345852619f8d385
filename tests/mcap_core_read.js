// Reads MCAP files with Foxglove's @mcap/core (the second reader of tests/test_mcap_core.py).
// Usage: node mcap_core_read.js NODE_MODULES_DIR < paths (one per line)
// Prints one JSON line per file: {path, error} (error null when both the indexed reader, with
// CRC validation of messages and attachments, and the stream reader with CRC validation read
// the whole file) and, for readable files, per topic the message count and the SHA-256 of
// the payloads in sequence order.
const path = require("path");
const fs = require("fs");
const crypto = require("crypto");
const modules = process.argv[2];
const { McapIndexedReader, McapStreamReader } = require(path.join(modules, "@mcap/core"));
const { decompress } = require(path.join(modules, "fzstd"));
const handlers = { zstd: (data, size) => decompress(data, new Uint8Array(Number(size))) };

async function readOne(file) {
  const buf = fs.readFileSync(file);
  const readable = {
    size: async () => BigInt(buf.length),
    read: async (offset, size) => {
      const a = Number(offset), n = Number(size);
      if (a + n > buf.length) throw new Error("read past the end of the file");
      return new Uint8Array(buf.buffer, buf.byteOffset + a, n);
    },
  };
  const reader = await McapIndexedReader.Initialize({ readable, decompressHandlers: handlers });
  const topics = {};
  for await (const m of reader.readMessages({ validateCrcs: true })) {
    const topic = reader.channelsById.get(m.channelId).topic;
    (topics[topic] = topics[topic] || []).push([m.sequence, Buffer.from(m.data)]);
  }
  for await (const _ of reader.readMetadata()) { /* parsed */ }
  for await (const _ of reader.readAttachments({ validateCrcs: true })) { /* CRC checked */ }
  const stream = new McapStreamReader({ decompressHandlers: handlers, validateCrcs: true });
  stream.append(new Uint8Array(buf));
  let record;
  while ((record = stream.nextRecord()) !== undefined) { /* every record, CRCs checked */ }
  if (!stream.done()) throw new Error("stream reader: the file ends before its footer");
  const out = {};
  for (const [topic, list] of Object.entries(topics)) {
    list.sort((a, b) => a[0] - b[0]);
    const h = crypto.createHash("sha256");
    for (const [, data] of list) h.update(data);
    out[topic] = { messages: list.length, sha256: h.digest("hex") };
  }
  return out;
}

(async () => {
  const files = fs.readFileSync(0, "utf8").split("\n").filter((l) => l.length);
  for (const file of files) {
    try {
      const topics = await readOne(file);
      console.log(JSON.stringify({ path: file, error: null, topics }));
    } catch (err) {
      console.log(JSON.stringify({ path: file, error: String(err && err.message || err) }));
    }
  }
})();
