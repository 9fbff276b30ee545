// A real client of the Foxglove WebSocket protocol for test/test_console_foxglove.py: @foxglove/ws-protocol's
// FoxgloveClient over the `ws` package, both from the npm registry (devDependencies of the console's web/,
// installed by `make setup`'s `npm ci`). Run by node:
//
//   node test/foxglove_client.mjs WEB_DIR PORT PLAN_JSON
//
// PLAN_JSON: {"window_s": s, "subscribe": [topic...], "keep": {topic: n}, "get": [name...],
//             "await_update": {"name", "value"}, "sets": [{"name", "value"}...], "calls": [service name...],
//             "timeout_s": s}
// It connects (subprotocol foxglove.sdk.v1, the one foxglove-sdk 0.30 accepts), records the advertised channels
// and services, subscribes to the plan's topics and to updates of the `get` parameters, prints "counting" on stderr
// and counts every message for window_s, waits for the `await_update` value to be pushed, keeps the first n
// payloads (hex) of each topic of `keep`, gets all parameters and the plan's names, sets each of `sets` (one at a
// time, waiting for the reply), calls each service of `calls` with an empty std_srvs/Trigger request (CDR), and
// prints one JSON report on stdout. Exit 1 with {"error": ...} on a timeout or a closed connection.
import { createRequire } from "node:module";
import path from "node:path";

const [webDir, port, planText] = process.argv.slice(2);
const require = createRequire(path.join(path.resolve(webDir), "package.json"));
const { FoxgloveClient } = require("@foxglove/ws-protocol");
const WebSocket = require("ws");

const plan = JSON.parse(planText);
const timeoutMs = (plan.timeout_s ?? 20) * 1000;
const report = { server_info: null, channels: [], services: [], counts: {}, window_stamps: {}, first_ms: {}, kept: {}, window_s: 0,
                 params_all: [], params_get: [], sets: [], calls: [], status: [], param_updates: [] };

// a piped stdout is written asynchronously: exit only once the report is flushed
function finish(obj, code) {
  process.stdout.write(JSON.stringify(obj) + "\n", () => process.exit(code));
}
function fail(message) {
  finish({ error: message, report }, 1);
}

const ws = new WebSocket(`ws://127.0.0.1:${port}`, ["foxglove.sdk.v1", FoxgloveClient.SUPPORTED_SUBPROTOCOL]);
const client = new FoxgloveClient({ ws });
const waiters = [];  // [predicate(event, payload), resolve]
function emit(kind, payload) {
  for (let i = waiters.length - 1; i >= 0; i--) {
    if (waiters[i][0](kind, payload)) {
      waiters[i][1](payload);
      waiters.splice(i, 1);
    }
  }
}
function waitFor(what, pred) {
  return new Promise((resolve, reject) => {
    const timer = setTimeout(() => reject(new Error(`timeout waiting for ${what}`)), timeoutMs);
    waiters.push([pred, (p) => { clearTimeout(timer); resolve(p); }]);
  });
}

const subs = new Map();  // subscription id -> topic
const hex = (view) => Buffer.from(view.buffer, view.byteOffset, view.byteLength).toString("hex");
let counting = false;
const t0 = Date.now();

client.on("serverInfo", (info) => { report.server_info = info; emit("serverInfo", info); });
client.on("advertise", (channels) => { report.channels.push(...channels); emit("advertise", channels); });
client.on("advertiseServices", (services) => { report.services.push(...services); emit("services", services); });
client.on("status", (s) => report.status.push({ level: s.level, message: s.message }));
client.on("parameterValues", (ev) => {
  if (ev.id === undefined) report.param_updates.push(...ev.parameters);
  emit("parameterValues", ev);
});
client.on("serviceCallResponse", (r) => emit("serviceCallResponse", r));
client.on("serviceCallFailure", (f) => emit("serviceCallResponse", f));
client.on("message", (m) => {
  const topic = subs.get(m.subscriptionId);
  if (counting) {
    report.counts[topic] = (report.counts[topic] ?? 0) + 1;
    // the log times (header stamps) of the first and last message counted: the graph's span of the window
    const w = (report.window_stamps[topic] ??= [m.timestamp.toString(), m.timestamp.toString()]);
    w[1] = m.timestamp.toString();
  }
  if (!(topic in report.first_ms)) report.first_ms[topic] = Date.now() - t0;
  const keep = plan.keep?.[topic] ?? 0;
  const kept = (report.kept[topic] ??= []);
  if (kept.length < keep) kept.push({ timestamp: m.timestamp.toString(), hex: hex(m.data) });
});
client.on("close", () => emit("close", null));
client.on("error", (e) => fail(`websocket error: ${e?.message ?? e}`));

async function main() {
  await waitFor("serverInfo", (k) => k === "serverInfo");
  const wanted = plan.subscribe ?? [];
  const topics = () => new Set(report.channels.map((c) => c.topic));
  if (!wanted.every((t) => topics().has(t))) {
    await waitFor(`channels ${wanted}`, (k) => k === "advertise" && wanted.every((t) => topics().has(t)));
  }
  if ((plan.calls ?? []).length && !report.services.length) await waitFor("services", (k) => k === "services");
  for (const ch of report.channels) {
    if (wanted.includes(ch.topic)) subs.set(client.subscribe(ch.id), ch.topic);
  }
  // count from the first message on: the window starts once data flows
  await new Promise((resolve, reject) => {
    const timer = setTimeout(() => reject(new Error("no message within the timeout")), timeoutMs);
    const poll = setInterval(() => {
      if (Object.keys(report.first_ms).length) { clearInterval(poll); clearTimeout(timer); resolve(); }
    }, 10);
  });
  if ((plan.get ?? []).length) client.subscribeParameterUpdates(plan.get);
  counting = true;
  process.stderr.write("counting\n");  // the test may change a parameter elsewhere now
  const w0 = Date.now();
  await new Promise((r) => setTimeout(r, (plan.window_s ?? 2) * 1000));
  counting = false;
  report.window_s = (Date.now() - w0) / 1000;

  const upd = plan.await_update;  // a change made elsewhere, pushed to this subscriber
  if (upd && !report.param_updates.some((p) => p.name === upd.name && p.value === upd.value)) {
    await waitFor(`update of ${upd.name}`, (k, ev) => k === "parameterValues" && ev.id === undefined
                  && ev.parameters.some((p) => p.name === upd.name && p.value === upd.value));
  }
  client.getParameters([], "all");
  report.params_all = (await waitFor("all parameters", (k, ev) => k === "parameterValues" && ev.id === "all")).parameters;
  if ((plan.get ?? []).length) {
    client.getParameters(plan.get, "get");
    report.params_get = (await waitFor("parameters", (k, ev) => k === "parameterValues" && ev.id === "get")).parameters;
  }
  let n = 0;
  for (const set of plan.sets ?? []) {
    const id = `set-${n++}`;
    const status0 = report.status.length;
    client.setParameters([{ name: set.name, value: set.value, type: "float64" }], id);
    const ev = await waitFor(`set ${set.name}`, (k, e) => k === "parameterValues" && e.id === id);
    report.sets.push({ name: set.name, value: set.value, reply: ev.parameters,
                       status: report.status.slice(status0).map((s) => s.message) });
  }
  let callId = 1;
  for (const name of plan.calls ?? []) {
    const service = report.services.find((s) => s.name === name);
    if (!service) { report.calls.push({ name, error: "not advertised" }); continue; }
    const id = callId++;
    client.sendServiceCallRequest({ serviceId: service.id, callId: id, encoding: "cdr", data: new Uint8Array([0, 1, 0, 0, 0]) });
    const r = await waitFor(`call ${name}`, (k, e) => k === "serviceCallResponse" && e.callId === id);
    report.calls.push(r.op === "serviceCallFailure" ? { name, failure: r.message }
                                                    : { name, encoding: r.encoding, hex: hex(r.data) });
  }
  // parameter updates pushed to this subscriber arrive asynchronously: give them a moment
  await new Promise((r) => setTimeout(r, 500));
  client.close();
  finish(report, 0);
}

main().catch((e) => fail(String(e?.message ?? e)));
