// Watches a live Foxglove WebSocket server as a viewer does, with Foxglove's own client (@foxglove/ws-protocol
// over ws, subprotocol foxglove.sdk.v1), and prints one JSON report when the server closes or the time is up:
// - every channel advertised is subscribed; a foxglove.* schema must be @foxglove/schemas' published JSON
//   Schema exactly, and every message must validate against its channel's schema (ajv, draft 2020-12);
// - the robot (the scene entities of /collide/robot), the transform tree of /tf, and every scene entity's
//   frame resolved through it to the tree's root; the markers (/collide/markers) and the log lines;
// - the receipt time of every marker and log message on CLOCK_MONOTONIC (process.hrtime, Linux), so that a
//   caller can put it beside the time the guard sent its alarm.
// Usage: node check_live.mjs ws://HOST:PORT [SECONDS] [--stall]
//   --stall: subscribe, then stop reading (a client that has stopped, for the guard to ignore).
import pkg from "@foxglove/ws-protocol";
import WebSocket from "ws";
import * as published from "@foxglove/schemas/jsonschema.js";
import Ajv2020 from "ajv/dist/2020.js";

const { FoxgloveClient } = pkg;
const [url, secondsArg] = process.argv.slice(2).filter((a) => !a.startsWith("--"));
const stall = process.argv.includes("--stall");
const seconds = Number(secondsArg ?? 60);

function sorted(x) {
  if (Array.isArray(x)) return x.map(sorted);
  if (x && typeof x === "object") return Object.fromEntries(Object.keys(x).sort().map((k) => [k, sorted(x[k])]));
  return x;
}

const report = { url, defects: [], channels: {}, robot: [], robot_meshes: 0, frames: {}, root: null, unresolved: [],
                 markers: [], logs: [], server: null, closed: false, first_received: null };
const ajv = new Ajv2020({ strict: false, allErrors: false, validateFormats: false });
const byId = new Map();
const entityFrames = new Set();
const decoder = new TextDecoder();
const socket = new WebSocket(url, ["foxglove.sdk.v1"]);
const client = new FoxgloveClient({ ws: socket });

client.on("serverInfo", (info) => { report.server = { name: info.name, metadata: info.metadata }; });
client.on("error", (err) => report.defects.push(`client: ${err.message ?? err}`));
client.on("advertise", (channels) => {
  for (const ch of channels) {
    const entry = { schema: ch.schemaName, encoding: ch.encoding, messages: 0, invalid: 0 };
    report.channels[ch.topic] = entry;
    let validate = null;
    if (ch.encoding !== "json" || ch.schemaEncoding !== "jsonschema") {
      report.defects.push(`${ch.topic}: not a JSON channel with a jsonschema schema`);
    } else {
      const doc = JSON.parse(ch.schema);
      if (ch.schemaName.startsWith("foxglove.")) {
        const official = published[ch.schemaName.slice("foxglove.".length)];
        if (!official) report.defects.push(`${ch.topic}: ${ch.schemaName} is not a published Foxglove schema`);
        else if (JSON.stringify(sorted(doc)) !== JSON.stringify(sorted(official))) {
          report.defects.push(`${ch.topic}: ${ch.schemaName} differs from @foxglove/schemas`);
        }
      }
      validate = ajv.compile(doc);
    }
    const sub = client.subscribe(ch.id);
    byId.set(sub, { topic: ch.topic, validate });
  }
  if (stall) setTimeout(() => socket.pause(), 200);  // (subscribed; then nothing more is read)
});
client.on("message", ({ subscriptionId, data }) => {
  const received = process.hrtime.bigint().toString();
  report.first_received ??= received;
  const sub = byId.get(subscriptionId);
  if (!sub) return;
  const entry = report.channels[sub.topic];
  entry.messages++;
  let value;
  try {
    value = JSON.parse(decoder.decode(data));
  } catch (err) {
    entry.invalid++;
    report.defects.push(`${sub.topic}: not JSON (${err.message})`);
    return;
  }
  if (sub.validate && !sub.validate(value)) {
    entry.invalid++;
    if (entry.invalid === 1) report.defects.push(`${sub.topic}: ${ajv.errorsText(sub.validate.errors)}`);
  }
  if (sub.topic === "/tf") {
    for (const t of value.transforms ?? []) report.frames[t.child_frame_id] = t.parent_frame_id;
  } else if (sub.topic === "/collide/robot" || sub.topic === "/collide/markers") {
    for (const e of value.entities ?? []) {
      entityFrames.add(e.frame_id);
      if (sub.topic === "/collide/robot") {
        if (!report.robot.includes(e.id)) {
          report.robot.push(e.id);
          report.robot_meshes += (e.models ?? []).filter((m) => m.media_type === "model/stl" && m.data).length;
        }
      } else {
        const shapes = ["arrows", "spheres", "lines", "texts", "cubes", "cylinders", "models"]
          .reduce((n, k) => n + (e[k]?.length ?? 0), 0);
        report.markers.push({ id: e.id, frame: e.frame_id, shapes, stamp: e.timestamp, received });
      }
    }
  } else if (sub.topic === "/collide/log") {
    report.logs.push({ level: value.level, message: value.message, received });
  }
});

function finish() {
  // the tree's root: the parent that is nobody's child; every entity's frame must reach it
  const parents = new Set(Object.values(report.frames));
  const roots = [...parents].filter((p) => !(p in report.frames));
  report.root = roots.length === 1 ? roots[0] : null;
  if (roots.length !== 1) report.defects.push(`/tf: ${roots.length} roots (${roots.join(", ")})`);
  for (const frame of entityFrames) {
    let f = frame;
    for (let hops = 0; f !== report.root && f in report.frames && hops < 100; hops++) f = report.frames[f];
    if (f !== report.root) report.unresolved.push(frame);
  }
  process.stdout.write(JSON.stringify(report) + "\n");
  process.exit(0);
}
socket.on("close", () => { report.closed = true; finish(); });
setTimeout(finish, seconds * 1000);
