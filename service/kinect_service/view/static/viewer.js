// kinectd view: draws the newest frame with its overlay, sends clicks and controls. No dependencies.
"use strict";

const canvas = document.getElementById("view");
const ctx = canvas.getContext("2d");
const $ = (id) => document.getElementById(id);

// for tests and for the curious: what arrived, what was drawn, how late
const stats = (window.viewerStats = {
  received: 0, drawn: 0, skipped: 0, lastMeta: null, latencies: [], selected: null, replies: [], connects: 0,
});

let ws = null;
let pending = null;      // the newest decoded frame not drawn yet (older ones are dropped: latest wins)
let decoding = false;
let shown = null;        // the frame on screen: {bitmap, meta}

function connect() {
  const proto = location.protocol === "https:" ? "wss" : "ws";
  ws = new WebSocket(`${proto}://${location.host}/ws`);
  ws.binaryType = "arraybuffer";
  ws.onopen = () => {
    stats.connects += 1;
    $("connection").textContent = "live";
    $("connection").className = "good";
    ws.send(JSON.stringify({ type: "stream", stream: $("stream").value }));
  };
  ws.onclose = () => {
    $("connection").textContent = "offline — reconnecting";
    $("connection").className = "bad";
    setTimeout(connect, 1000);
  };
  ws.onmessage = (event) => {
    if (typeof event.data === "string") return onReply(JSON.parse(event.data));
    onFrame(event.data);
  };
}

function onFrame(buffer) {
  stats.received += 1;
  const view = new DataView(buffer);
  const length = view.getUint32(0, true);
  const meta = JSON.parse(new TextDecoder().decode(new Uint8Array(buffer, 4, length)));
  const jpeg = new Blob([new Uint8Array(buffer, 4 + length)], { type: "image/jpeg" });
  if (decoding) { pending = { jpeg, meta, late: true }; stats.skipped += 1; return; }
  decode({ jpeg, meta });
}

function decode(item) {
  decoding = true;
  createImageBitmap(item.jpeg).then((bitmap) => {
    if (shown && shown.bitmap) shown.bitmap.close();
    shown = { bitmap, meta: item.meta, fresh: true };
    decoding = false;
    if (pending) { const next = pending; pending = null; decode(next); }
  }, () => { decoding = false; });
}

function box(b, colour, width, label) {
  ctx.strokeStyle = colour;
  ctx.lineWidth = width;
  ctx.strokeRect(b[0] + 0.5, b[1] + 0.5, b[2] - b[0] - 1, b[3] - b[1] - 1);
  if (label) {
    ctx.font = "bold 14px system-ui, sans-serif";
    ctx.fillStyle = colour;
    ctx.fillText(label, b[0] + 3, Math.max(14, b[1] - 4));
  }
}

function draw() {
  requestAnimationFrame(draw);
  if (!shown || !shown.fresh) return;
  shown.fresh = false;
  const meta = shown.meta;
  if (canvas.width !== meta.w || canvas.height !== meta.h) { canvas.width = meta.w; canvas.height = meta.h; }
  ctx.drawImage(shown.bitmap, 0, 0);
  for (const c of meta.clusters || []) if (c.bbox) box(c.bbox, "rgba(0,220,255,0.6)", 1, null);
  const target = meta.target && meta.target.track;
  for (const t of meta.tracks || []) {
    if (!t.bbox) continue;
    if (t.id === target) box(t.bbox, "rgb(255,230,0)", 4, `TARGET #${t.id}`);
    else box(t.bbox, "rgb(255,255,255)", 2, `#${t.id}`);
  }
  stats.drawn += 1;
  if (!stats.lastMeta || stats.lastMeta.stream !== meta.stream) {
    if ($("error").textContent.startsWith("no ")) $("error").textContent = "";
  }
  stats.lastMeta = meta;
  const latency = Date.now() - meta.t_send_ms;
  stats.latencies.push(latency);
  if (stats.latencies.length > 300) stats.latencies.shift();
  if (meta.t_capture_ms) stats.captureToDrawMs = Date.now() - meta.t_capture_ms;
  showStatus(meta);
}

function row(table, cells) {
  const tr = document.createElement("tr");
  for (const text of cells) { const td = document.createElement("td"); td.textContent = text; tr.appendChild(td); }
  table.appendChild(tr);
}

let lastStatusDraw = 0;
function showStatus(meta) {
  const now = performance.now();
  if (now - lastStatusDraw < 250) return;   // four times a second is plenty
  lastStatusDraw = now;
  const s = meta.status || {};
  $("device").textContent = `Kinect ${s.model || "?"} — ${s.state || "?"}`;
  const t = meta.target;
  $("target").textContent = t && t.track !== null && t.track !== undefined && t.position_m
    ? `#${t.track} at (${t.position_m.map((x) => x.toFixed(2)).join(", ")}) m` : "none";
  const service = $("service"); service.textContent = "";
  const fps = s.fps || {}, dropped = s.frames_dropped || {}, lost = s.packets_lost || {};
  row(service, ["fps", `depth ${(fps.depth || 0).toFixed(1)}, IR ${(fps.ir || 0).toFixed(1)}`]);
  row(service, ["frames dropped", `depth ${dropped.depth || 0}, IR ${dropped.ir || 0}`]);
  row(service, ["packets lost", `depth ${lost.depth || 0}, IR ${lost.ir || 0}`]);
  row(service, ["codec", `${(s.codec || {}).depth || "?"} / ${(s.codec || {}).ir || "?"}`]);
  const tilt = s.tilt || {};
  row(service, ["tilt", tilt.angle_deg === null || tilt.angle_deg === undefined ? "-" : `${tilt.angle_deg.toFixed(1)}° ${tilt.status}`]);
  const workers = $("workers"); workers.textContent = "";
  const all = meta.workers || {};
  const total = Object.values(all).reduce((n, w) => n + (w.frames || 0), 0);
  for (const [name, w] of Object.entries(all).sort()) {
    const share = total ? `${Math.round((100 * w.frames) / total)} %` : "-";
    const lat = meta.latency_ms && meta.latency_ms[name] !== undefined ? `${meta.latency_ms[name]} ms` : "-";
    const each = typeof w.mean_ms === "number" ? `${w.mean_ms.toFixed(1)} ms each` : "-";
    row(workers, [name, `${share} of frames, ${each}, latency ${lat}`]);
  }
  const viewer = $("viewer"); viewer.textContent = "";
  const sorted = [...stats.latencies].sort((a, b) => a - b);
  row(viewer, ["send → draw", sorted.length ? `${sorted[Math.floor(sorted.length / 2)].toFixed(1)} ms` : "-"]);
  row(viewer, ["capture → draw", stats.captureToDrawMs !== undefined ? `${stats.captureToDrawMs.toFixed(1)} ms` : "-"]);
  row(viewer, ["frames", `${stats.drawn} drawn, ${stats.skipped} skipped`]);
}

function onReply(reply) {
  stats.replies.push(reply);
  if (reply.type === "selected") {
    stats.selected = reply;
    const r = reply.reply || {};
    $("error").textContent = reply.ok ? "" : `tracker: ${r.error || "no answer"}`;
  } else if (reply.type === "notice") {
    $("error").textContent = reply.text;
  } else if (reply.type === "control_reply") {
    const r = reply.reply || {};
    $("error").textContent = reply.ok ? "" : `${reply.verb}: ${r.error}`;
  }
}

function send(message) {
  if (ws && ws.readyState === WebSocket.OPEN) ws.send(JSON.stringify(message));
}

canvas.addEventListener("click", (event) => {
  const rect = canvas.getBoundingClientRect();
  const u = ((event.clientX - rect.left) * canvas.width) / rect.width;
  const v = ((event.clientY - rect.top) * canvas.height) / rect.height;
  // the seq of the frame on screen: the click is resolved against what the user saw
  // and of the overlay drawn on it (its clusters and tracks may be a frame or two older)
  const meta = stats.lastMeta;
  send({ type: "select", pixel: [Math.round(u), Math.round(v)], seq: meta ? meta.seq : null,
         overlay_seq: meta ? meta.overlay_seq : null });
});
$("stream").addEventListener("change", () => send({ type: "stream", stream: $("stream").value }));
$("tilt").addEventListener("input", () => { $("tilt-value").textContent = $("tilt").value; });
$("tilt-go").addEventListener("click", () =>
  send({ type: "control", verb: "tilt", request: { degrees: Number($("tilt").value) } }));
$("led-go").addEventListener("click", () =>
  send({ type: "control", verb: "led", request: { color: $("led").value } }));
$("clear-target").addEventListener("click", () => send({ type: "select", pixel: [-1, -1], seq: null }));

window.kinectdSend = send;   // tests send requests the widgets cannot produce (e.g. out-of-range values)
connect();
requestAnimationFrame(draw);
