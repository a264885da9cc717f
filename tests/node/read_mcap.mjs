// Reads an MCAP file with Foxglove's TypeScript library `@mcap/core` (the reader of the
// Foxglove app, not the Rust crate the project writes with) and prints what a test checks,
// JSON: the summary, and per reader (indexed, by the summary's indexes; streamed, every record
// in file order) each topic's schema, encodings and message count, the first and last log
// times and the first and last state.
//
// Usage: node read_mcap.mjs FILE
import { createReadStream } from "node:fs";
import { open } from "node:fs/promises";

import { crc32 } from "@foxglove/crc";
import * as zstd from "@foxglove/wasm-zstd";
import { McapIndexedReader, McapStreamReader } from "@mcap/core";

const utf8 = new TextDecoder("utf-8", { fatal: true });

// Every chunk compression the project's writer uses (zstd), as Foxglove decompresses it.
const decompressHandlers = {
  zstd: (buffer, size) => zstd.decompress(buffer, Number(size)),
};

// A file read at offsets, as the indexed reader asks for it.
function readable(handle, size) {
  return {
    size: async () => BigInt(size),
    read: async (offset, length) => {
      const buffer = new Uint8Array(Number(length));
      const { bytesRead } = await handle.read(buffer, 0, buffer.length, Number(offset));
      if (bytesRead !== buffer.length) {
        throw new Error(`short read at ${offset}: ${bytesRead} of ${length} bytes`);
      }
      return buffer;
    },
  };
}

// Per topic what a message tells; the first and last state as their JSON decodes.
class Tally {
  topics = {};
  messages = 0;
  firstLogTime = undefined;
  lastLogTime = undefined;
  firstState = undefined;
  lastState = undefined;

  add(channel, schema, message) {
    const t = (this.topics[channel.topic] ??= {
      schema: schema?.name ?? null,
      schema_encoding: schema?.encoding ?? null,
      message_encoding: channel.messageEncoding,
      count: 0,
    });
    t.count += 1;
    this.messages += 1;
    this.firstLogTime ??= message.logTime;
    this.lastLogTime = message.logTime;
    // Every message decoded as the app would decode a `json` channel.
    const value = JSON.parse(utf8.decode(message.data));
    if (channel.topic === "/state") {
      const state = { ...value, log_time: message.logTime, publish_time: message.publishTime };
      this.firstState ??= state;
      this.lastState = state;
    }
  }

  json() {
    return {
      message_count: this.messages,
      topics: this.topics,
      first_log_time: this.firstLogTime ?? null,
      last_log_time: this.lastLogTime ?? null,
      first_state: this.firstState ?? null,
      last_state: this.lastState ?? null,
    };
  }
}

// The data section's CRC (the library reads it but leaves it unchecked): false when the
// writer left it out (0), an error when it is wrong.
async function checkDataSection(handle, reader) {
  if (!reader.dataSectionCrc) {
    return false;
  }
  const bytes = new Uint8Array(Number(reader.dataEndOffset));
  await handle.read(bytes, 0, bytes.length, 0);
  const crc = crc32(bytes);
  if (crc !== reader.dataSectionCrc) {
    throw new Error(`incorrect data section CRC ${crc} (expected ${reader.dataSectionCrc})`);
  }
  return true;
}

// Seeks by the summary (its CRC checked when the reader opens the file), reads every message
// in log-time order with each chunk's CRC checked, and checks the data section's CRC.
async function readIndexed(path) {
  const handle = await open(path, "r");
  try {
    const { size } = await handle.stat();
    const reader = await McapIndexedReader.Initialize({
      readable: readable(handle, size),
      decompressHandlers,
    });
    const tally = new Tally();
    for await (const message of reader.readMessages({ validateCrcs: true })) {
      const channel = reader.channelsById.get(message.channelId);
      tally.add(channel, reader.schemasById.get(channel.schemaId), message);
    }
    const metadata = [];
    for await (const m of reader.readMetadata()) {
      metadata.push({ name: m.name, metadata: Object.fromEntries(m.metadata) });
    }
    const s = reader.statistics;
    return {
      profile: reader.header.profile,
      library: reader.header.library,
      summary_crc_checked: reader.footer.summaryCrc !== 0,
      data_section_crc_checked: await checkDataSection(handle, reader),
      chunk_indexes: reader.chunkIndexes.length,
      statistics: s && {
        message_count: s.messageCount,
        schema_count: s.schemaCount,
        channel_count: s.channelCount,
        chunk_count: s.chunkCount,
        metadata_count: s.metadataCount,
        message_start_time: s.messageStartTime,
        message_end_time: s.messageEndTime,
        channel_message_counts: Object.fromEntries(
          [...s.channelMessageCounts].map(([id, n]) => [reader.channelsById.get(id).topic, n]),
        ),
      },
      metadata,
      ...tally.json(),
    };
  } finally {
    await handle.close();
  }
}

// Streams every record in file order, each chunk's CRC checked, through to the footer.
async function readStreamed(path) {
  const reader = new McapStreamReader({
    includeChunks: true,
    decompressHandlers,
    validateCrcs: true,
  });
  const schemas = new Map();
  const channels = new Map();
  const tally = new Tally();
  let chunks = 0;
  for await (const data of createReadStream(path)) {
    reader.append(data);
    for (let record; (record = reader.nextRecord()); ) {
      switch (record.type) {
        case "Schema":
          schemas.set(record.id, record);
          break;
        case "Channel":
          channels.set(record.id, record);
          break;
        case "Chunk":
          chunks += 1;
          break;
        case "Message": {
          const channel = channels.get(record.channelId);
          if (!channel) {
            throw new Error(`a message on channel ${record.channelId} before the channel`);
          }
          tally.add(channel, schemas.get(channel.schemaId), record);
          break;
        }
      }
    }
  }
  if (!reader.done()) {
    throw new Error(`the stream ends before the footer (${reader.bytesRemaining()} bytes left)`);
  }
  return { chunk_count: chunks, ...tally.json() };
}

// JSON with 64-bit integers (MCAP times, counts) printed exactly.
function stringify(value) {
  const marked = JSON.stringify(value, (_, v) => (typeof v === "bigint" ? `\u0000${v}` : v));
  return marked.replace(/"\\u0000(\d+)"/g, "$1");
}

async function main(args) {
  if (args.length !== 1) {
    throw new Error("usage: node read_mcap.mjs FILE");
  }
  await zstd.isLoaded;
  const [path] = args;
  const indexed = await readIndexed(path);
  const streamed = await readStreamed(path);
  process.stdout.write(`${stringify({ reader: "@mcap/core", indexed, streamed })}\n`);
}

main(process.argv.slice(2)).catch((e) => {
  process.stderr.write(`read_mcap.mjs: ${e.message}\n`);
  process.exit(1);
});
