// lff console, browser side: one WebSocket, binary batch frames into ring buffers, uPlot charts drawn with
// min/max per pixel column (every sample counts, none is dropped to a rate cap), parameter widgets made from
// the nodes' descriptors. Protocol: src/lff_bringup/console/protocol.py.
"use strict";

(function () {
  const CAP = 1 << 17;               // samples kept per stream (131 s at 1 kHz)
  const STALE_MS = 500;              // no batch / no sample for this long: the overlay says so
  const STATES = ["waiting", "ready", "active", "fault", "estop", "stopping"];
  const KEY_PARAMS = [
    ["master_controller", "passivity.method"], ["master_controller", "gain.schedule"],
    ["master_controller", "gain.alpha_max"], ["master_controller", "gain.k"], ["master_controller", "gain.f_e0"],
    ["channel", "forward.delay_s"], ["channel", "backward.delay_s"], ["channel", "forward.jitter_s"],
    ["channel", "backward.jitter_s"], ["channel", "forward.loss"], ["channel", "backward.loss"],
    ["slave", "wall.position"],
  ];
  const $ = (id) => document.getElementById(id);

  // ------------------------------------------------------------------------------------------ ring buffers
  class Ring {
    constructor(fields) {
      this.fields = ["t", ...fields];
      this.cols = {};
      for (const f of this.fields) this.cols[f] = new Float64Array(CAP);
      this.head = 0;   // next write index
      this.n = 0;
    }
    clear() { this.head = 0; this.n = 0; }
    append(arrays, count) {
      if (!count) return;
      let start = 0;
      if (count > CAP) { start = count - CAP; count = CAP; }
      for (const f of this.fields) {
        const src = arrays[f], dst = this.cols[f];
        if (!src) continue;
        const first = Math.min(count, CAP - this.head);
        dst.set(src.subarray(start, start + first), this.head);
        if (first < count) dst.set(src.subarray(start + first, start + count), 0);
      }
      this.head = (this.head + count) % CAP;
      this.n = Math.min(CAP, this.n + count);
    }
    idx(k) { return (this.head - this.n + k + CAP) % CAP; }   // k-th oldest
    last(f) { return this.n ? this.cols[f][(this.head - 1 + CAP) % CAP] : NaN; }
    tLast() { return this.last("t"); }
    // first k with t >= t0 (binary search over the ring in time order)
    lower(t0) {
      let lo = 0, hi = this.n;
      const t = this.cols.t;
      while (lo < hi) { const mid = (lo + hi) >> 1; if (t[this.idx(mid)] < t0) lo = mid + 1; else hi = mid; }
      return lo;
    }
  }

  const STREAM_FIELDS = {
    m: ["seq", "state", "alpha", "alpha_dot", "gamma", "p_obs", "e_gain", "w_m", "beta", "f_h", "f_e", "f_m", "u",
        "x_m", "v_m", "pc", "rej"],
    s: ["seq", "x_cmd", "x_ref", "x_s", "v_s", "f_c", "f_e", "w_s", "pc"],
    d: ["x_d", "v_d", "phase", "traj_t"],
  };
  const rings = { m: new Ring(STREAM_FIELDS.m), s: new Ring(STREAM_FIELDS.s), d: new Ring(STREAM_FIELDS.d) };

  // ------------------------------------------------------------------------------------------ state
  const st = {
    ws: null, mode: "?", connected: false, lastFrame: 0, lastSample: 0, t0: null, status: null,
    dropped: 0, frames: 0, samples: 0, perf: [], perfMax: 0, drawMs: [], dirty: false, statusDirty: false,
    params: {}, values: {}, reqId: 1, pending: {}, replayPlaying: true, lastBatchSeq: 0, tMax: 0,
  };

  // ------------------------------------------------------------------------------------------ charts
  const COLORS = ["#1565c0", "#c62828", "#2e7d32", "#6a1b9a", "#ef6c00", "#00838f"];
  function series(label, i, dash) {
    const s = { label, stroke: COLORS[i % COLORS.length], width: 1.2, spanGaps: false, points: { show: false } };
    if (dash) s.dash = [6, 4];
    return s;
  }
  // chart: [ [stream, field, label] ... ], plus constant lines from parameters
  const CHARTS = {
    guidance: { el: "plot-guidance", lines: [["d", "x_d", "x_d"], ["m", "x_m", "x_m"], ["s", "x_s", "x_s"]],
                consts: [["slave", "wall.position", "wall"]] },
    forces: { el: "plot-forces", lines: [["m", "f_h", "F_h"], ["s", "f_e", "F_e (slave)"], ["m", "u", "u (command)"],
                                         ["m", "f_m", "F~_m"]] },
    alpha: { el: "plot-alpha", lines: [["m", "alpha", "alpha"]], consts: [["master_controller", "gain.alpha_max", "alpha_max"]],
             fromZero: true },
    // (asinh scale: gamma spends most of the run at 0 and spikes to 1e4 N s/m when the PC acts; on a linear
    // axis the spikes flatten everything else)
    damping: { el: "plot-damping", lines: [["m", "gamma", "gamma"], ["m", "beta", "beta"]], asinh: 1 },
    observers: { el: "plot-observers", lines: [["m", "e_gain", "gain port"], ["m", "w_m", "W_M"], ["s", "w_s", "W_S"]] },
  };
  const plots = {};
  function makeCharts() {
    for (const [name, c] of Object.entries(CHARTS)) {
      const el = $(c.el);
      const ser = [{ label: "t [s]" }];
      c.lines.forEach((l, i) => ser.push(series(l[2], i)));
      (c.consts || []).forEach((k, i) => ser.push(series(k[2], c.lines.length + i, true)));
      // y range: the data's, padded; never narrower than 1e-3 (a constant line gets readable ticks), and from 0
      // for gains (alpha against alpha_max)
      const yRange = (u, lo, hi) => {
        if (!(lo <= hi)) return [0, 1];
        if (c.asinh) return [Math.min(0, lo), Math.max(10 * c.asinh, 2 * hi)];
        if (c.fromZero) { lo = Math.min(0, lo); hi = Math.max(0, hi); }
        const span = Math.max(hi - lo, 1e-3 * Math.max(1, Math.abs(hi)));
        return [lo - 0.08 * span, hi + 0.08 * span];
      };
      const opts = {
        width: Math.max(400, el.clientWidth - 4), height: 190, series: ser, legend: { live: false },
        scales: { x: { time: false }, y: c.asinh ? { range: yRange, distr: 4, asinh: c.asinh } : { range: yRange } },
        axes: [{ label: "" }, { size: 60, space: 20 }], cursor: { drag: { x: false, y: false } },
      };
      plots[name] = { u: new uPlot(opts, [[], ...ser.slice(1).map(() => [])], el), cfg: c, cols: 0, drawn: null };
    }
  }

  // min/max per pixel column over [t1 - W, t1]: x = two points per column (min and max in time order)
  function decimate(ring, field, t1, W, ncol) {
    const out = new Array(2 * ncol).fill(null);
    if (!ring.n) return out;
    const t = ring.cols.t, y = ring.cols[field];
    const t0 = t1 - W, dtc = W / ncol;
    let k = ring.lower(t0);
    const mins = new Float64Array(ncol).fill(NaN), maxs = new Float64Array(ncol).fill(NaN);
    const tmin = new Float64Array(ncol), tmax = new Float64Array(ncol);
    for (; k < ring.n; k++) {
      const i = ring.idx(k);
      const tt = t[i];
      if (tt > t1) break;
      const c = Math.min(ncol - 1, Math.floor((tt - t0) / dtc));
      const v = y[i];
      if (!(v === v)) continue;
      if (!(mins[c] <= v)) { mins[c] = v; tmin[c] = tt; }
      if (!(maxs[c] >= v)) { maxs[c] = v; tmax[c] = tt; }
    }
    for (let c = 0; c < ncol; c++) {
      if (mins[c] === mins[c]) {
        const minFirst = tmin[c] <= tmax[c];
        out[2 * c] = minFirst ? mins[c] : maxs[c];
        out[2 * c + 1] = minFirst ? maxs[c] : mins[c];
      }
    }
    return out;
  }

  function draw() {
    const W = parseFloat($("window-s").value);
    const t1 = st.tMax;
    const c0 = performance.now();
    for (const p of Object.values(plots)) {
      const ncol = Math.max(50, Math.floor(p.u.bbox.width / devicePixelRatio));
      const xs = new Array(2 * ncol);
      const dtc = W / ncol;
      for (let c = 0; c < ncol; c++) { xs[2 * c] = t1 - W + (c + 0.25) * dtc; xs[2 * c + 1] = t1 - W + (c + 0.75) * dtc; }
      const data = [xs];
      for (const [stream, field] of p.cfg.lines) data.push(decimate(rings[stream], field, t1, W, ncol));
      for (const [node, name] of p.cfg.consts || []) {
        let v = paramValue(node, name);
        if (name === "wall.position" && paramValue("slave", "wall.enabled") === false) v = null;  // no wall
        data.push(new Array(2 * ncol).fill(typeof v === "number" ? v : null));
      }
      p.drawn = data;
      p.u.setData(data);
    }
    st.drawMs.push(performance.now() - c0);
    if (st.drawMs.length > 200) st.drawMs.shift();
  }

  // ------------------------------------------------------------------------------------------ frames
  function onBatch(buf) {
    const c0 = performance.now();
    const dv = new DataView(buf);
    if (dv.getUint32(0, true) !== 0x4246464c) throw new Error("not a batch frame");   // "LFFB"
    const hlen = dv.getUint32(4, true);
    const header = JSON.parse(new TextDecoder().decode(new Uint8Array(buf, 8, hlen)));
    let off = 8 + hlen;
    const arrays = { m: {}, s: {}, d: {} };
    for (const [stream, field, n] of header.arrays) {
      arrays[stream][field] = new Float64Array(buf, off, n);
      off += 8 * n;
    }
    if (header.reset) { for (const r of Object.values(rings)) r.clear(); st.tMax = 0; }
    let got = 0;
    for (const [stream, n] of Object.entries(header.counts)) {
      if (n > 0 && rings[stream]) { rings[stream].append(arrays[stream], n); got += n; }
    }
    const now = performance.now();
    st.lastFrame = now;
    if (got) {
      st.lastSample = now;
      st.samples += got;
      for (const r of Object.values(rings)) if (r.n) st.tMax = Math.max(st.tMax, r.tLast());
      st.dirty = true;
    }
    st.t0 = header.t0;
    if (header.status) { st.status = header.status; st.statusDirty = true; }
    st.frames++;
    st.lastBatchSeq = header.seq;
    const ms = performance.now() - c0;
    st.perf.push(ms);
    if (st.perf.length > 1000) st.perf.shift();
    st.perfMax = Math.max(st.perfMax, ms);
  }

  function onText(text) {
    const msg = JSON.parse(text);
    switch (msg.type) {
      case "hello":
        st.mode = msg.mode;
        $("mode").textContent = msg.mode === "replay" ? `replay: ${msg.bag || ""}` : "live";
        $("replay-bar").hidden = msg.mode !== "replay";
        if (msg.mode === "replay") {
          $("seek").max = String(msg.duration || 1);
          for (const id of ["btn-estop", "btn-reset", "btn-start"]) $(id).disabled = true;
        }
        break;
      case "params": onParams(msg); break;
      case "param_event": for (const [n, v] of Object.entries(msg.changed)) setValue(msg.node, n, v, null); break;
      case "node_gone": removeNode(msg.node); break;
      case "result": onResult(msg); break;
      case "error": showAction(`error: ${msg.message}`, true); if (msg.id != null) onResult({ ...msg, ok: false }); break;
      case "dropped": st.dropped = msg.batches; break;
    }
  }

  // ------------------------------------------------------------------------------------------ status
  function fmt(v, d = 1) { return v === null || v === undefined || Number.isNaN(v) ? "–" : Number(v).toFixed(d); }
  function pct(v) { return v === null || v === undefined ? "–" : (100 * v).toFixed(2) + " %"; }
  function renderStatus() {
    const s = st.status;
    if (!s) return;
    const ms = s.master || {};
    const mstate = ms.state || "?";
    const estopTopic = s.estop_topic;
    const eb = $("estop-state");
    const estopped = mstate === "estop" || estopTopic === true;
    eb.textContent = `e-stop: ${estopped ? "ESTOP" : "clear"} (topic /lff/estop: ${estopTopic === null || estopTopic === undefined ? "none" : estopTopic}, master state: ${mstate})`;
    eb.className = "badge " + (estopped ? "bad" : "good");
    eb.dataset.estop = estopped ? "1" : "0";
    const mb = $("master-state");
    mb.textContent = `master: ${mstate}`;
    mb.dataset.state = mstate;
    mb.className = "badge " + (mstate === "active" ? "good" : (mstate === "estop" || mstate === "fault") ? "bad" : "warn");
    const rows = [
      ["master_controller", "m", mstate, rings.m.last("rej")],
      ["slave", "s", null, null],
      ["master_device_sim", "d", null, null],
    ];
    const tb = $("nodes").tBodies[0];
    tb.innerHTML = "";
    for (const [node, key, state, rej] of rows) {
      const x = (s.streams || {})[key] || {};
      const silent = x.silent_s === null || x.silent_s === undefined || x.silent_s > 0.5;
      const shown = state || (x.samples ? (silent ? "silent" : "running") : "no data");
      const tr = tb.insertRow();
      tr.dataset.node = node;
      tr.innerHTML = `<td>${node}</td><td class="st-${shown}">${shown}</td><td>${fmt(x.rate_hz, 0)}</td>` +
        `<td title="${x.late || 0} ticks over 1.5 periods (recent ${pct(x.late_recent)})">${pct(x.late_fraction)}</td>` +
        `<td>${x.missed ?? "–"}</td><td title="gaps in seq: samples that did not reach the console">${x.seq_gaps ?? "–"}</td>` +
        `<td>${rej === null || Number.isNaN(rej) ? "–" : rej}</td>`;
    }
    $("fault").textContent = ms.fault_reason ? `master: ${ms.fault_reason}` : "";
    const ch = $("channel").tBodies[0];
    ch.innerHTML = "";
    for (const [dir, c] of Object.entries(s.channel || {})) {
      if (typeof c !== "object" || c === null || !("configured" in c)) continue;
      const tr = ch.insertRow();
      tr.dataset.direction = dir;
      const ms_ = (v) => (v === null || v === undefined ? "–" : (1000 * v).toFixed(1));
      tr.innerHTML = `<td>${dir}</td><td>${ms_(c.configured)}</td><td>${ms_(c.mean)}</td><td>${ms_(c.p99)}</td>` +
        `<td>${pct(c.loss)}</td><td>${c.dropped}</td>`;
    }
    const rb = $("rmse").tBodies[0];
    rb.innerHTML = "";
    for (const [phase, r] of Object.entries(s.rmse || {})) {
      const tr = rb.insertRow();
      tr.dataset.phase = phase;
      tr.innerHTML = `<td>${phase}</td><td>${fmt(r.rmse, 3)}</td><td>${fmt(r.nrmse, 3)}</td><td>${r.samples}</td>`;
    }
    if (s.replay) {
      const r = s.replay;
      $("replay-pos").textContent = `${r.position.toFixed(1)} / ${r.duration.toFixed(1)} s`;
      if (document.activeElement !== $("seek")) $("seek").value = String(r.position);
      $("btn-play").textContent = r.playing ? "Pause" : "Play";
      st.replayPlaying = r.playing;
    }
    const perf = st.perf.slice().sort((a, b) => a - b);
    const p99 = perf.length ? perf[Math.floor(0.99 * (perf.length - 1))] : 0;
    const dm = st.drawMs.length ? st.drawMs.reduce((a, b) => a + b, 0) / st.drawMs.length : 0;
    $("perf").textContent = `batches ${st.frames}, samples ${st.samples}, dropped batches ${st.dropped}; ` +
      `frame handling p99 ${p99.toFixed(2)} ms (max ${st.perfMax.toFixed(2)}); drawing ${dm.toFixed(1)} ms`;
  }

  function overlay() {
    const ov = $("overlay"), now = performance.now();
    let text = null;
    if (!st.connected) text = "connection to the console lost: reconnecting";
    else if (now - st.lastFrame > STALE_MS) text = `stale: no batch from the console for ${((now - st.lastFrame) / 1000).toFixed(1)} s`;
    else if (st.mode === "live" && now - st.lastSample > STALE_MS) {
      text = st.samples ? `stale: no samples from the graph for ${((now - st.lastSample) / 1000).toFixed(1)} s` : "waiting for the graph";
    }
    ov.hidden = text === null;
    ov.dataset.reason = text === null ? "" : (st.connected ? (now - st.lastFrame > STALE_MS ? "console" : "graph") : "connection");
    if (text !== null) $("overlay-text").textContent = text;
    $("conn").textContent = st.connected ? "connected" : "offline";
    $("conn").className = "badge " + (st.connected ? "good" : "bad");
  }

  // ------------------------------------------------------------------------------------------ parameters
  function paramValue(node, name) {
    for (const [full, vals] of Object.entries(st.values)) {
      if (full.split("/").pop() === node && name in vals) return vals[name];
    }
    return undefined;
  }
  function removeNode(node) {
    delete st.params[node];
    delete st.values[node];
    const el = document.querySelector(`details[data-node="${CSS.escape(node)}"]`);
    if (el) el.remove();
    for (const row of document.querySelectorAll(`#key-params .prow[data-node="${CSS.escape(node)}"]`)) row.remove();
  }
  function onParams(msg) {
    st.params[msg.node] = {};
    st.values[msg.node] = {};
    for (const p of msg.params) { st.params[msg.node][p.name] = p; st.values[msg.node][p.name] = p.value; }
    let det = document.querySelector(`#params details[data-node="${CSS.escape(msg.node)}"]`);
    if (!det) {
      det = document.createElement("details");
      det.dataset.node = msg.node;
      $("params").appendChild(det);
    }
    det.innerHTML = `<summary>${msg.node} (${msg.params.length})</summary>`;
    for (const p of msg.params) det.appendChild(paramRow(msg.node, p));
    renderKeyParams();
  }
  function renderKeyParams() {
    const box = $("key-params");
    box.innerHTML = "";
    for (const [short, name] of KEY_PARAMS) {
      for (const [node, ps] of Object.entries(st.params)) {
        if (node.split("/").pop() === short && ps[name]) box.appendChild(paramRow(node, ps[name]));
      }
    }
  }
  function numericRange(p) { return (p.type === "double" || p.type === "integer") && p.min !== null && p.max !== null; }
  function display(p, v) {
    if (v === null || v === undefined) return "";
    return Array.isArray(v) ? JSON.stringify(v) : String(v);
  }
  function paramRow(node, p) {
    const row = document.createElement("div");
    row.className = "prow" + (p.read_only ? " ro" : "");
    row.dataset.node = node;
    row.dataset.name = p.name;
    const name = document.createElement("span");
    name.className = "pname";
    name.textContent = p.name;
    name.title = p.description + (p.read_only ? " (read-only)" : "");
    const ctl = document.createElement("span");
    ctl.className = "pctl";
    const msg = document.createElement("span");
    msg.className = "pmsg";
    const v = st.values[node][p.name];
    const send = (value) => sendSet(node, p.name, value, row);
    if (p.type === "bool") {
      const cb = document.createElement("input");
      cb.type = "checkbox"; cb.checked = !!v; cb.disabled = p.read_only; cb.className = "pbool";
      cb.addEventListener("change", () => send(cb.checked));
      ctl.appendChild(cb);
    } else if (p.type === "string" && p.choices.length) {
      const sel = document.createElement("select");
      sel.className = "pchoice"; sel.disabled = p.read_only;
      for (const c of p.choices) { const o = document.createElement("option"); o.value = c; o.textContent = c; sel.appendChild(o); }
      sel.value = v;
      sel.addEventListener("change", () => send(sel.value));
      ctl.appendChild(sel);
    } else {
      if (numericRange(p)) {
        const r = document.createElement("input");
        r.type = "range"; r.className = "pslider"; r.disabled = p.read_only;
        r.min = String(p.min); r.max = String(p.max);
        r.step = p.step > 0 ? String(p.step) : (p.type === "integer" ? "1" : String((p.max - p.min) / 1000));
        r.value = String(v);
        r.addEventListener("input", () => { field.value = r.value; });
        r.addEventListener("change", () => send(p.type === "integer" ? parseInt(r.value, 10) : parseFloat(r.value)));
        ctl.appendChild(r);
      }
      const field = document.createElement("input");
      field.type = "text"; field.className = "pfield"; field.disabled = p.read_only;
      field.value = display(p, v);
      field.title = numericRange(p) ? `${p.min} .. ${p.max}` : p.type;
      field.addEventListener("keydown", (e) => { if (e.key === "Enter") field.blur(); });
      field.addEventListener("change", () => {
        let val = field.value;
        if (p.type.endsWith("_array")) { try { val = JSON.parse(val); } catch (e) { /* the server says why */ } }
        send(val);
      });
      ctl.appendChild(field);
    }
    row.append(name, ctl, msg);
    return row;
  }
  function rowsOf(node, name) {
    return document.querySelectorAll(`.prow[data-node="${CSS.escape(node)}"][data-name="${CSS.escape(name)}"]`);
  }
  function setValue(node, name, v, message, ok) {
    if (!st.values[node]) st.values[node] = {};
    st.values[node][name] = v;
    const p = (st.params[node] || {})[name];
    for (const row of rowsOf(node, name)) {
      const f = row.querySelector(".pfield"), r = row.querySelector(".pslider");
      const cb = row.querySelector(".pbool"), sel = row.querySelector(".pchoice");
      if (f && document.activeElement !== f) f.value = display(p || {}, v);
      if (r && document.activeElement !== r) r.value = String(v);
      if (cb) cb.checked = !!v;
      if (sel) sel.value = v;
      if (message !== null && message !== undefined) {
        const m = row.querySelector(".pmsg");
        m.textContent = message;
        m.className = "pmsg " + (ok ? "ok" : "rejected");
      }
    }
    st.dirty = true;
  }
  function request(op, args) {
    const id = st.reqId++;
    if (!st.ws || st.ws.readyState !== WebSocket.OPEN) { showAction(`${op}: not connected`, true); return null; }
    st.ws.send(JSON.stringify({ op, id, ...args }));
    st.pending[id] = { op, ...args };
    return id;
  }
  function sendSet(node, name, value, row) {
    const m = row.querySelector(".pmsg");
    m.textContent = "setting ..."; m.className = "pmsg";
    request("set_param", { node, name, value });
  }
  function onResult(msg) {
    const req = st.pending[msg.id] || {};
    delete st.pending[msg.id];
    if ((msg.op || req.op) === "set_param") {
      const node = msg.node || req.node, name = msg.name || req.name;
      if (node && name) {
        const v = "value" in msg ? msg.value : (st.values[node] || {})[name];
        setValue(node, name, v, msg.ok ? `set to ${display({}, v)}` : msg.message, msg.ok);
      }
    } else {
      showAction(`${msg.op || req.op || "request"}: ${msg.message}`, !msg.ok);
    }
  }
  function showAction(text, bad) {
    const el = $("action-msg");
    el.textContent = text;
    el.style.color = bad ? "#ff8a80" : "#a5d6a7";
  }

  // ------------------------------------------------------------------------------------------ socket
  function connect() {
    const token = new URLSearchParams(location.search).get("token");
    const url = `${location.protocol === "https:" ? "wss" : "ws"}://${location.host}/ws` + (token ? `?token=${encodeURIComponent(token)}` : "");
    const ws = new WebSocket(url);
    ws.binaryType = "arraybuffer";
    st.ws = ws;
    ws.onopen = () => { st.connected = true; st.lastFrame = performance.now(); };
    ws.onmessage = (ev) => {
      try {
        if (typeof ev.data === "string") onText(ev.data); else onBatch(ev.data);
      } catch (e) { console.error("lff console: bad frame", e); }
    };
    ws.onclose = () => { st.connected = false; st.ws = null; setTimeout(connect, 1000); };
  }

  const DRAW_MS = 66;   // redraw at most ~15 times a second (the data still arrives every batch)
  let lastDraw = 0;
  function loop(now) {
    if (st.dirty && now - lastDraw >= DRAW_MS) { st.dirty = false; lastDraw = now; draw(); }
    requestAnimationFrame(loop);
  }

  function init() {
    makeCharts();
    $("btn-estop").addEventListener("click", () => request("estop", {}));
    $("btn-reset").addEventListener("click", () => request("reset", {}));
    $("btn-start").addEventListener("click", () => request("start", {}));
    $("window-s").addEventListener("change", () => { st.dirty = true; });
    $("btn-play").addEventListener("click", () => request("replay", { action: st.replayPlaying ? "pause" : "play" }));
    $("seek").addEventListener("change", () => request("replay", { action: "seek", position: parseFloat($("seek").value) }));
    $("speed").addEventListener("change", () => request("replay", { action: "speed", speed: parseFloat($("speed").value) }));
    window.addEventListener("resize", () => {
      for (const p of Object.values(plots)) p.u.setSize({ width: Math.max(400, $(p.cfg.el).clientWidth - 4), height: 190 });
      st.dirty = true;
    });
    setInterval(() => { if (st.statusDirty) { st.statusDirty = false; renderStatus(); } }, 200);
    setInterval(overlay, 100);
    connect();
    requestAnimationFrame(loop);
  }

  // for tests and the benchmark: what was received and drawn
  window.lffConsole = {
    latest(stream) {
      const r = rings[stream], out = {};
      if (!r.n) return null;
      for (const f of r.fields) out[f] = r.last(f);
      return out;
    },
    find(stream, seq) {   // the sample with this seq, if still in the ring
      const r = rings[stream];
      for (let k = r.n - 1; k >= 0; k--) {
        const i = r.idx(k);
        if (r.cols.seq[i] === seq) { const out = {}; for (const f of r.fields) out[f] = r.cols[f][i]; return out; }
        if (r.cols.seq[i] < seq) break;
      }
      return null;
    },
    drawn(chart) { const p = plots[chart]; return p && p.drawn ? p.drawn.map((a) => Array.from(a)) : null; },
    // draw now and return, for one chart, the newest sample of a stream and the last drawn column of a series
    drawNow(chart, stream, series) {
      draw();
      const p = plots[chart], d = p.drawn, k = 1 + p.cfg.lines.findIndex((l) => l[1] === series && l[0] === stream);
      let c = d[k].length - 1;
      while (c > 0 && d[k][c] === null) c--;
      const col = Math.floor(c / 2);
      return { latest: this.latest(stream), lo: Math.min(d[k][2 * col], d[k][2 * col + 1]),
               hi: Math.max(d[k][2 * col], d[k][2 * col + 1]), x: d[0][c], tMax: st.tMax };
    },
    perf() {
      const a = st.perf.slice().sort((x, y) => x - y);
      const q = (f) => (a.length ? a[Math.floor(f * (a.length - 1))] : null);
      return { frames: st.frames, samples: st.samples, dropped: st.dropped, p50: q(0.5), p99: q(0.99), max: st.perfMax,
               draw_mean: st.drawMs.length ? st.drawMs.reduce((x, y) => x + y, 0) / st.drawMs.length : null };
    },
    values: () => st.values,
    status: () => st.status,
  };
  document.addEventListener("DOMContentLoaded", init);
})();
