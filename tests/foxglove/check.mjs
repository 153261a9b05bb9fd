// Decodes every message of an MCAP file with Foxglove's own libraries, as the Foxglove app does:
// @mcap/core's indexed reader (zstd through @foxglove/wasm-zstd), @foxglove/rosmsg and
// @foxglove/rosmsg2-serialization for ros2msg/cdr channels, ajv against the official
// @foxglove/schemas JSON schemas for json channels. Prints one JSON summary on stdout:
// per topic, the schema, the field names, the message count, the log and publish times of every
// `every`-th message and its decoded value, and each JSON message's validation errors.
// Usage: node check.mjs FILE.mcap [every]
import { open } from "node:fs/promises";
import { McapIndexedReader } from "@mcap/core";
import { parse } from "@foxglove/rosmsg";
import { MessageReader } from "@foxglove/rosmsg2-serialization";
import foxgloveJsonSchemas from "@foxglove/schemas/jsonschema.js";
import zstd from "@foxglove/wasm-zstd";
import Ajv from "ajv";

const [file, everyArg] = process.argv.slice(2);
const every = Number(everyArg ?? 1);
const handle = await open(file, "r");
const size = (await handle.stat()).size;
const readable = {
  size: async () => BigInt(size),
  read: async (offset, length) => {
    const buf = new Uint8Array(Number(length));
    await handle.read(buf, 0, Number(length), Number(offset));
    return buf;
  },
};
await zstd.isLoaded;
const reader = await McapIndexedReader.Initialize({
  readable,
  decompressHandlers: { zstd: (data, n) => zstd.decompress(data, Number(n)) },
});
const official = {};
for (const s of Object.values(foxgloveJsonSchemas.default ?? foxgloveJsonSchemas)) {
  official[s.title] = s;
}
const ajv = new Ajv({ strict: false, allErrors: true });
const out = { topics: {}, metadata: {} };
const decoders = new Map();
const text = new TextDecoder();
for (const [id, channel] of reader.channelsById) {
  const schema = reader.schemasById.get(channel.schemaId);
  const entry = { schema: schema.name, encoding: schema.encoding, count: 0, samples: [], errors: [] };
  out.topics[channel.topic] = entry;
  try {
    if (schema.encoding === "ros2msg" && channel.messageEncoding === "cdr") {
      const definitions = parse(text.decode(schema.data), { ros2: true });
      entry.fields = definitions[0].definitions.map((f) => f.name);
      const mr = new MessageReader(definitions);
      decoders.set(id, (data) => mr.readMessage(data));
    } else if (schema.encoding === "jsonschema" && channel.messageEncoding === "json") {
      const embedded = JSON.parse(text.decode(schema.data));
      entry.official = official[schema.name] !== undefined;
      entry.same_as_official =
        entry.official && JSON.stringify(embedded) === JSON.stringify(official[schema.name]);
      entry.fields = Object.keys(embedded.properties ?? {});
      const validate = ajv.compile(embedded);
      decoders.set(id, (data) => {
        const value = JSON.parse(text.decode(data));
        if (!validate(value) && entry.errors.length < 5) {
          entry.errors.push(ajv.errorsText(validate.errors));
        }
        return value;
      });
    } else {
      entry.errors.push(`no Foxglove decoder for ${schema.encoding}/${channel.messageEncoding}`);
    }
  } catch (err) {
    entry.errors.push(`schema rejected: ${err.message}`);
  }
}
for (const m of reader.metadataIndexes) {
  const meta = await reader.readMetadata?.({ name: m.name });
  if (meta !== undefined) {
    for await (const rec of meta) out.metadata[rec.name] = Object.fromEntries(rec.metadata);
  }
}
const bigintSafe = (_k, v) => (typeof v === "bigint" ? Number(v) : v);
for await (const msg of reader.readMessages()) {
  const channel = reader.channelsById.get(msg.channelId);
  const entry = out.topics[channel.topic];
  const decode = decoders.get(msg.channelId);
  if (decode === undefined) continue;
  let value;
  try {
    value = decode(msg.data);
  } catch (err) {
    if (entry.errors.length < 5) entry.errors.push(`message ${entry.count}: ${err.message}`);
    entry.count += 1;
    continue;
  }
  if (entry.count % every === 0) {
    if (value.data instanceof Uint8Array) value = { ...value, data: value.data.length };
    entry.samples.push([msg.logTime.toString(), msg.publishTime.toString(), value]);
  }
  entry.count += 1;
}
process.stdout.write(JSON.stringify(out, bigintSafe));
await handle.close();
