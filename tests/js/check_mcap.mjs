// Reads MCAP files as a Foxglove viewer does and prints one JSON report per file:
// - @mcap/core (the reader Foxglove and Lichtblick use) opens the file indexed and streamed, CRCs checked;
// - every channel whose schema is a foxglove.* type must embed @foxglove/schemas' published JSON Schema
//   exactly, and every message must validate against the schema its channel embeds (ajv, draft 2020-12);
// - every jsonschema channel's schema must be one a viewer can turn into datatypes: objects with typed
//   properties, arrays with typed items, enumerations as numeric constants, bytes as base64 strings.
// Usage: node check_mcap.mjs FILE.mcap ...
import { readFile } from "node:fs/promises";
import { McapIndexedReader, McapStreamReader } from "@mcap/core";
import * as published from "@foxglove/schemas/jsonschema.js";
import Ajv2020 from "ajv/dist/2020.js";
import { decompress } from "fzstd";

const handlers = { zstd: (buf) => decompress(buf) };
const SCALARS = new Set(["boolean", "string", "number", "integer"]);

// What a viewer's JSON-Schema channel parser accepts (written from the JSON Schema a viewer needs, not copied).
function datatypeProblems(schema, path, out) {
  if (schema.type !== "object") {
    out.push(`${path || "(root)"}: expected "type": "object", got ${JSON.stringify(schema.type)}`);
    return out;
  }
  for (const [name, field] of Object.entries(schema.properties ?? {})) {
    const here = path ? `${path}.${name}` : name;
    if (Array.isArray(field.oneOf)) {
      if (!field.oneOf.every((alt) => typeof alt.const === "number")) out.push(`${here}: oneOf of non-numbers`);
      continue;
    }
    if (field.type === "object") datatypeProblems(field, here, out);
    else if (field.type === "array") {
      const item = field.items;
      if (item === undefined || typeof item !== "object") out.push(`${here}: array without items`);
      else if (item.type === "object") datatypeProblems(item, `${here}[]`, out);
      else if (!SCALARS.has(item.type)) out.push(`${here}[]: unsupported item type ${JSON.stringify(item.type)}`);
      else if (item.contentEncoding !== undefined) out.push(`${here}[]: encoded array items`);
    } else if (!SCALARS.has(field.type)) out.push(`${here}: unsupported type ${JSON.stringify(field.type)}`);
    else if (field.contentEncoding !== undefined && field.contentEncoding !== "base64") {
      out.push(`${here}: contentEncoding ${field.contentEncoding}`);
    }
  }
  return out;
}

function deepEqual(a, b) {
  return JSON.stringify(sorted(a)) === JSON.stringify(sorted(b));
}
function sorted(x) {
  if (Array.isArray(x)) return x.map(sorted);
  if (x && typeof x === "object") return Object.fromEntries(Object.keys(x).sort().map((k) => [k, sorted(x[k])]));
  return x;
}

async function check(path) {
  const bytes = new Uint8Array(await readFile(path));
  const report = { file: path, defects: [], channels: {} };
  // streamed, every record and CRC
  const stream = new McapStreamReader({ decompressHandlers: handlers, validateCrcs: true });
  stream.append(bytes);
  let records = 0;
  try {
    for (let r; (r = stream.nextRecord()); ) records++;
    if (!stream.done()) report.defects.push("stream reader: file incomplete");
  } catch (err) {
    report.defects.push(`stream reader: ${err.message}`);
  }
  const readable = { size: async () => BigInt(bytes.length),
                     read: async (offset, size) => bytes.subarray(Number(offset), Number(offset + size)) };
  const reader = await McapIndexedReader.Initialize({ readable, decompressHandlers: handlers });
  const ajv = new Ajv2020({ strict: false, allErrors: false, validateFormats: false });
  const validators = new Map();
  for (const [id, channel] of reader.channelsById) {
    const schema = reader.schemasById.get(channel.schemaId);
    const entry = { schema: schema?.name ?? "", messages: 0, invalid: 0, first_times: [] };
    report.channels[channel.topic] = entry;
    if (!schema || schema.encoding !== "jsonschema" || channel.messageEncoding !== "json") {
      report.defects.push(`${channel.topic}: not a JSON channel with a jsonschema schema`);
      continue;
    }
    const doc = JSON.parse(new TextDecoder().decode(schema.data));
    for (const p of datatypeProblems(doc, "", [])) report.defects.push(`${channel.topic}: schema ${p}`);
    if (schema.name.startsWith("foxglove.")) {
      const official = published[schema.name.slice("foxglove.".length)];
      if (!official) report.defects.push(`${channel.topic}: ${schema.name} is not a published Foxglove schema`);
      else if (!deepEqual(doc, official)) report.defects.push(`${channel.topic}: ${schema.name} differs from @foxglove/schemas`);
    }
    validators.set(id, ajv.compile(doc));
  }
  for await (const msg of reader.readMessages({ validateCrcs: true })) {
    const channel = reader.channelsById.get(msg.channelId);
    const entry = report.channels[channel.topic];
    entry.messages++;
    if (entry.first_times.length < 3) entry.first_times.push(msg.logTime.toString());
    const validate = validators.get(msg.channelId);
    if (!validate) continue;
    const value = JSON.parse(new TextDecoder().decode(msg.data));
    if (!validate(value)) {
      entry.invalid++;
      if (entry.invalid === 1) report.defects.push(`${channel.topic}: ${ajv.errorsText(validate.errors)}`);
    }
  }
  report.records = records;
  return report;
}

const reports = [];
for (const path of process.argv.slice(2)) reports.push(await check(path));
process.stdout.write(JSON.stringify(reports) + "\n");
