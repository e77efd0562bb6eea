// The supervisor console's script, loaded by index.html at the end of its body, as a
// plain script: no modules, no build step.
//
// The global map arrives as binary websocket messages (see `view.map_keyframe`,
// `view.map_delta`): a keyframe fills an offscreen canvas once, each delta repaints only
// its changed cells (`putImageData` of their bounding box; cells scattered over a large
// area are drawn one pixel each instead); the visible canvas draws that image under the
// current zoom and pan and the layers over it, on the next animation frame after
// something changed.

"use strict";
const params = new URLSearchParams(location.search);
const token = params.get("token");
const q = token ? "?token=" + encodeURIComponent(token) : "";
let ws = null, state = null;
const images = {};            // key -> HTMLImageElement
const selection = {};         // target -> Set of piece ids
const frames = {};            // request_id -> edited frame {y, x, turns}
const poses = {};             // request_id -> pose drawn on the map {x, y, theta}
const places = {};            // request_id -> cell chosen for a merge's single piece {y, x, turns}
const views = {};             // target -> {rot, zoom} of the puzzle view
let route = [];               // waypoints clicked with the Route tool, not sent yet
window.jisaClicks = [];       // [{what, t}] for latency measurements
window.jisaResults = [];
window.jisaMapStats = {keyframes: 0, keyframe_ms: 0, deltas: 0, cells: 0, paint_ms: 0, frames: 0, draw_ms: 0, max_draw_ms: 0, particles: 0};

function banner(ok, text) {
  const b = document.getElementById("banner");
  b.className = ok ? "ok" : "error"; b.textContent = text; b.title = text;
}
function image(key, onload) {
  let img = images[key];
  if (!img) { img = images[key] = new Image(); img.src = "img/" + encodeURIComponent(key) + q; }
  if (img.complete && img.naturalWidth) onload(img); else img.addEventListener("load", () => onload(img), {once: true});
}
function send(msg) {
  window.jisaClicks.push({what: msg, t: Date.now()});
  if (!ws || ws.readyState !== 1) { banner(false, "not connected: nothing sent"); return; }
  ws.send(typeof msg === "string" ? msg : JSON.stringify(msg));
}
window.jisaSendRaw = (text) => send(text);
function respond(rid, decision) {
  const msg = {op: "respond", request_id: rid, decision};
  if (decision === "edit") msg.edit = frames[rid] || poses[rid] || places[rid];
  send(msg);
}
function connect() {
  ws = new WebSocket((location.protocol === "https:" ? "wss://" : "ws://") + location.host + "/ws" + q);
  ws.binaryType = "arraybuffer";
  ws.onopen = () => { const c = document.getElementById("conn"); c.textContent = "connected"; c.className = ""; };
  ws.onclose = () => { const c = document.getElementById("conn"); c.textContent = "disconnected, retrying…"; c.className = "bad"; setTimeout(connect, 1000); };
  ws.onmessage = (ev) => {
    if (ev.data instanceof ArrayBuffer) { onMap(ev.data); return; }
    const m = JSON.parse(ev.data);
    if (m.type === "state") { state = m; render(); }
    else if (m.type === "result") { window.jisaResults.push(m); banner(m.ok, m.message); }
  };
}
function el(tag, attrs, ...kids) {
  const e = document.createElement(tag);
  for (const [k, v] of Object.entries(attrs || {})) {
    if (k === "onclick") e.onclick = v; else if (k === "disabled") e.disabled = !!v; else e.setAttribute(k, v);
  }
  for (const k of kids) e.append(k);
  return e;
}
const deg = (r) => (r * 180 / Math.PI).toFixed(0);
const xy = (p) => "(" + p[0].toFixed(2) + ", " + p[1].toFixed(2) + ")";

// ------------------------------------------------------------------ global map
const MAP = {rows: 0, cols: 0, seq: -1, values: null, img: null, px: null, off: null, offg: null,
             s: 1, ox: 0, oy: 0, fitted: false, queued: false, tool: "pan", drag: null,
             layers: {estimate: true, spread: true, particles: true, seen: true, headset: true, edits: true}};
const RGB = {unknown: [150, 156, 160], free: [248, 248, 246], occupied: [20, 20, 20]};
const abgr = (c) => (255 << 24 | c[2] << 16 | c[1] << 8 | c[0]) >>> 0;  // little-endian RGBA
const PX = {unknown: abgr(RGB.unknown), free: abgr(RGB.free), occupied: abgr(RGB.occupied)};
function paintCell(px, p, v) { px[p] = v < 0 ? PX.unknown : v >= 50 ? PX.occupied : PX.free; }
function onMap(buf) {
  const t0 = performance.now();
  const dv = new DataView(buf);
  const type = dv.getUint8(0), rows = dv.getUint32(4, true), cols = dv.getUint32(8, true);
  const seq = dv.getInt32(12, true), n = dv.getUint32(16, true);
  if (type === 1) {
    MAP.rows = rows; MAP.cols = cols;
    MAP.values = new Int8Array(buf.slice(20, 20 + n));
    MAP.off = document.createElement("canvas"); MAP.off.width = cols; MAP.off.height = rows;
    MAP.offg = MAP.off.getContext("2d");
    MAP.img = MAP.offg.createImageData(cols, rows);
    const d = MAP.px = new Uint32Array(MAP.img.data.buffer);
    for (let r = 0; r < rows; r++) {
      const base = r * cols, pbase = (rows - 1 - r) * cols;   // row 0 (y0) at the bottom
      for (let c = 0; c < cols; c++) paintCell(d, pbase + c, MAP.values[base + c]);
    }
    MAP.offg.putImageData(MAP.img, 0, 0);
    window.jisaMapStats.keyframes++; window.jisaMapStats.keyframe_ms += performance.now() - t0;
    if (!MAP.fitted) fitMap();
  } else if (type === 2) {
    if (!MAP.img || rows !== MAP.rows || cols !== MAP.cols) return;  // a keyframe comes first
    const idx = new Int32Array(buf, 20, n), vals = new Int8Array(buf, 20 + 4 * n, n);
    const d = MAP.px;
    let x0 = cols, x1 = -1, y0 = rows, y1 = -1;
    for (let k = 0; k < n; k++) {
      const i = idx[k], r = (i / cols) | 0, c = i - r * cols, pr = rows - 1 - r;
      MAP.values[i] = vals[k];
      paintCell(d, pr * cols + c, vals[k]);
      if (c < x0) x0 = c; if (c > x1) x1 = c; if (pr < y0) y0 = pr; if (pr > y1) y1 = pr;
    }
    const area = (x1 - x0 + 1) * (y1 - y0 + 1);
    if (x1 < 0) { /* nothing changed */ }
    else if (area <= 65536 || area <= 16 * n) MAP.offg.putImageData(MAP.img, 0, 0, x0, y0, x1 - x0 + 1, y1 - y0 + 1);
    else {  // scattered cells: one pixel each, by colour, not the whole bounding box
      for (const [name, test] of [["unknown", (v) => v < 0], ["free", (v) => v >= 0 && v < 50], ["occupied", (v) => v >= 50]]) {
        MAP.offg.fillStyle = "rgb(" + RGB[name].join(",") + ")";
        for (let k = 0; k < n; k++) {
          if (!test(vals[k])) continue;
          const i = idx[k], r = (i / cols) | 0;
          MAP.offg.fillRect(i - r * cols, rows - 1 - r, 1, 1);
        }
      }
    }
    window.jisaMapStats.deltas++; window.jisaMapStats.cells += n;
    window.jisaMapStats.paint_ms += performance.now() - t0;
  }
  MAP.seq = seq;
  drawSoon();
}
function geom() { return state && state.slam && state.slam.geometry; }
function w2s(x, y) {
  const g = geom();
  return [MAP.ox + (x - g.x0) / g.delta * MAP.s, MAP.oy + (g.rows - (y - g.y0) / g.delta) * MAP.s];
}
function s2w(sx, sy) {
  const g = geom();
  return [g.x0 + (sx - MAP.ox) / MAP.s * g.delta, g.y0 + (g.rows - (sy - MAP.oy) / MAP.s) * g.delta];
}
function s2cell(sx, sy) {
  const g = geom();
  return [g.rows - 1 - Math.floor((sy - MAP.oy) / MAP.s), Math.floor((sx - MAP.ox) / MAP.s)];
}
function cell2s(row, col) { return [MAP.ox + (col + 0.5) * MAP.s, MAP.oy + (geom().rows - 1 - row + 0.5) * MAP.s]; }
const mapCanvas = () => document.getElementById("mapview");
function fitMap() {
  const c = mapCanvas(), g = geom();
  const rows = g ? g.rows : MAP.rows, cols = g ? g.cols : MAP.cols;
  if (!rows || !c.clientWidth) return;
  MAP.s = Math.min(c.clientWidth / cols, c.clientHeight / rows);
  MAP.ox = (c.clientWidth - cols * MAP.s) / 2; MAP.oy = (c.clientHeight - rows * MAP.s) / 2;
  MAP.fitted = true; drawSoon();
}
function centreOn(x, y) {
  const c = mapCanvas(), [sx, sy] = w2s(x, y);
  MAP.ox += c.clientWidth / 2 - sx; MAP.oy += c.clientHeight / 2 - sy; drawSoon();
}
function drawSoon() { if (!MAP.queued) { MAP.queued = true; requestAnimationFrame(drawMap); } }
function arrow(g, x, y, theta, len, colour, dashed) {
  const [sx, sy] = w2s(x, y), L = Math.min(Math.max(len, 16), 48);
  const ex = sx + Math.cos(theta) * L, ey = sy - Math.sin(theta) * L;
  g.strokeStyle = colour; g.fillStyle = colour; g.lineWidth = 2.5; g.setLineDash(dashed ? [5, 4] : []);
  g.beginPath(); g.arc(sx, sy, 6, 0, 2 * Math.PI); g.stroke();
  g.beginPath(); g.moveTo(sx, sy); g.lineTo(ex, ey); g.stroke(); g.setLineDash([]);
  const a = Math.atan2(ey - sy, ex - sx);
  g.beginPath(); g.moveTo(ex, ey);
  g.lineTo(ex - 9 * Math.cos(a - 0.45), ey - 9 * Math.sin(a - 0.45));
  g.lineTo(ex - 9 * Math.cos(a + 0.45), ey - 9 * Math.sin(a + 0.45)); g.closePath(); g.fill();
}
function ellipse(g, mean, cov, colour) {  // 2 sigma of the particles' position
  const [a, b, c] = cov, tr = a + c, det = a * c - b * b;
  const l1 = tr / 2 + Math.sqrt(Math.max(tr * tr / 4 - det, 0)), l2 = Math.max(tr - l1, 0);
  const ang = Math.atan2(l1 - a, b || 1e-12), gd = geom().delta;
  const [sx, sy] = w2s(mean[0], mean[1]);
  const r1 = Math.max(2 * Math.sqrt(l1) / gd * MAP.s, 3), r2 = Math.max(2 * Math.sqrt(l2) / gd * MAP.s, 3);
  g.strokeStyle = colour; g.fillStyle = colour + "33"; g.lineWidth = 1.5;
  g.beginPath(); g.ellipse(sx, sy, r1, r2, -(b === 0 ? (a >= c ? 0 : Math.PI / 2) : ang), 0, 2 * Math.PI); g.fill(); g.stroke();
}
function drawParticles(g, parts, colour) {  // a dot per particle, a tick along its heading
  g.fillStyle = colour; g.strokeStyle = colour; g.lineWidth = 1; g.beginPath();
  for (const [x, y, th] of parts) {
    const [sx, sy] = w2s(x, y);
    g.moveTo(sx, sy); g.lineTo(sx + 6 * Math.cos(th), sy - 6 * Math.sin(th));
    g.fillRect(sx - 1.5, sy - 1.5, 3, 3);
  }
  g.stroke();
  return parts.length;
}
function drawEdits(g, edits) {
  const s = MAP.s;
  for (const e of edits) {
    if (e.edit === "free_region") {
      const [ax, ay] = cell2s(e.r1, e.c0);
      g.fillStyle = "#00c85333"; g.strokeStyle = "#00c853"; g.lineWidth = 2;
      g.fillRect(ax - s / 2, ay - s / 2, (e.c1 - e.c0 + 1) * s, (e.r1 - e.r0 + 1) * s);
      g.strokeRect(ax - s / 2, ay - s / 2, (e.c1 - e.c0 + 1) * s, (e.r1 - e.r0 + 1) * s);
    } else if (e.edit === "line") {
      const [ax, ay] = cell2s(e.r0, e.c0), [bx, by] = cell2s(e.r1, e.c1);
      g.strokeStyle = "#d500f9"; g.lineWidth = Math.max(2, s); g.beginPath(); g.moveTo(ax, ay); g.lineTo(bx, by); g.stroke();
    } else {
      g.fillStyle = e.occupied ? "#d500f9" : "#00c853";
      for (const [r, c] of e.cells) { const [x, y] = cell2s(r, c); g.fillRect(x - Math.max(s, 3) / 2, y - Math.max(s, 3) / 2, Math.max(s, 3), Math.max(s, 3)); }
    }
  }
}
function drawMap() {
  MAP.queued = false;
  const t0 = performance.now();
  drawLayers();
  const dt = performance.now() - t0, st = window.jisaMapStats;
  st.frames++; st.draw_ms += dt; st.max_draw_ms = Math.max(st.max_draw_ms, dt);
}
function drawLayers() {
  const c = mapCanvas();
  if (!state || !state.slam || !c.clientWidth) return;
  if (c.width !== c.clientWidth || c.height !== c.clientHeight) { c.width = c.clientWidth; c.height = c.clientHeight; }
  const g = c.getContext("2d"), sl = state.slam, geo = geom();
  g.fillStyle = "#37474f"; g.fillRect(0, 0, c.width, c.height);
  if (!geo) return;
  if (MAP.off) { g.imageSmoothingEnabled = MAP.s < 1; g.drawImage(MAP.off, MAP.ox, MAP.oy, MAP.cols * MAP.s, MAP.rows * MAP.s); }
  const px = MAP.s / geo.delta;  // screen px per metre
  if (MAP.layers.edits) drawEdits(g, sl.edits);
  for (const r of state.pending) {
    if (r.task === "map_area" && r.payload.goal) {
      const [gx, gy] = w2s(r.payload.goal[0], r.payload.goal[1]);
      g.strokeStyle = "#ff1744"; g.lineWidth = 3; g.beginPath();
      g.moveTo(gx - 9, gy - 9); g.lineTo(gx + 9, gy + 9); g.moveTo(gx + 9, gy - 9); g.lineTo(gx - 9, gy + 9); g.stroke();
      g.fillStyle = "#ff1744"; g.font = "bold 13px system-ui"; g.fillText("goal", gx + 11, gy - 8);
    }
  }
  if (sl.seen_robot && MAP.layers.seen) {
    const [sx, sy] = w2s(sl.seen_robot[0], sl.seen_robot[1]);
    g.strokeStyle = "#ffab00"; g.lineWidth = 2; g.setLineDash([3, 3]);
    g.beginPath(); g.arc(sx, sy, Math.max(0.25 * px, 7), 0, 2 * Math.PI); g.stroke(); g.setLineDash([]);
  }
  window.jisaMapStats.particles = 0;
  if (sl.pose) {
    if (MAP.layers.spread) ellipse(g, sl.pose.mean, sl.pose.cov_xy, "#2979ff");
    if (MAP.layers.particles && sl.pose.particles) window.jisaMapStats.particles = drawParticles(g, sl.pose.particles, "#0d47a1");
    if (MAP.layers.estimate) arrow(g, sl.pose.pose[0], sl.pose.pose[1], sl.pose.pose[2], 0.6 * px, "#2962ff", false);
  }
  if (sl.headset && MAP.layers.headset) {
    const [hx, hy] = w2s(sl.headset[0], sl.headset[1]);
    g.fillStyle = "#ff6d00"; g.beginPath(); g.moveTo(hx, hy - 8); g.lineTo(hx + 8, hy); g.lineTo(hx, hy + 8); g.lineTo(hx - 8, hy); g.closePath(); g.fill();
    arrow(g, sl.headset[0], sl.headset[1], sl.headset[2], 0.4 * px, "#ff6d00", false);
  }
  for (const [rid, p] of Object.entries(poses)) {
    const r = state.pending.find(r => r.request_id === rid);
    if (r) arrow(g, p.x, p.y, p.theta, 0.6 * px, r.task === "hmd_relocalize" ? "#ff6d00" : "#00c853", true);
    else if (rid === UNASKED) arrow(g, p.x, p.y, p.theta, 0.6 * px, "#aa00ff", true);
  }
  const walks = [[sl.walk, "#ff6d0099", []], [route, "#ff6d00", [4, 4]]];
  for (const [pts, colour, dash] of walks) {
    if (!pts || !pts.length) continue;
    g.strokeStyle = colour; g.lineWidth = 2; g.setLineDash(dash); g.beginPath();
    if (sl.headset && pts === route) g.moveTo(...w2s(sl.headset[0], sl.headset[1]));
    for (const [x, y] of pts) g.lineTo(...w2s(x, y));
    g.stroke(); g.setLineDash([]);
    for (const [x, y] of pts) { const [sx, sy] = w2s(x, y); g.fillStyle = colour; g.fillRect(sx - 3, sy - 3, 6, 6); }
  }
  const d = MAP.drag;
  if (d && d.tool === "line") { g.strokeStyle = "#d500f9"; g.lineWidth = 2; g.setLineDash([6, 4]); g.beginPath(); g.moveTo(d.x0, d.y0); g.lineTo(d.x1, d.y1); g.stroke(); g.setLineDash([]); }
  if (d && d.tool === "free") { g.strokeStyle = "#00c853"; g.lineWidth = 2; g.setLineDash([6, 4]); g.strokeRect(Math.min(d.x0, d.x1), Math.min(d.y0, d.y1), Math.abs(d.x1 - d.x0), Math.abs(d.y1 - d.y0)); g.setLineDash([]); }
}
function poseRequest(task) {
  return state && state.pending.find(r => r.task === task && !r.answered);
}
function mapDown(ev) {
  if (!geom()) return;
  ev.preventDefault();
  const b = mapCanvas().getBoundingClientRect(), x = ev.clientX - b.left, y = ev.clientY - b.top;
  let tool = ev.button === 1 || ev.button === 2 ? "pan" : MAP.tool;
  if (tool === "headset" && !poseRequest("hmd_relocalize")) {
    banner(false, "no relocalisation request is waiting");
    return;
  }
  MAP.drag = {tool, x0: x, y0: y, x1: x, y1: y, ox: MAP.ox, oy: MAP.oy, left: b.left, top: b.top};
}
function mapMove(ev) {
  const b = mapCanvas().getBoundingClientRect(), x = ev.clientX - b.left, y = ev.clientY - b.top;
  if (geom() && x >= 0 && y >= 0 && x < b.width && y < b.height) {
    const [wx, wy] = s2w(x, y), [r, c] = s2cell(x, y);
    document.getElementById("cursor").textContent = "x " + wx.toFixed(2) + " m, y " + wy.toFixed(2) + " m · cell (row " + r + ", col " + c + ")";
  }
  const d = MAP.drag;
  if (!d) return;
  d.x1 = ev.clientX - d.left; d.y1 = ev.clientY - d.top;
  if (d.tool === "pan") { MAP.ox = d.ox + d.x1 - d.x0; MAP.oy = d.oy + d.y1 - d.y0; }
  if (d.tool === "pose" || d.tool === "headset") setPose(d);
  drawSoon();
}
const UNASKED = "(unasked)";  // the pose drawn while no pose request waits
function setPose(d) {
  const r = poseRequest(d.tool === "pose" ? "pose_estimation" : "hmd_relocalize");
  const rid = r ? r.request_id : UNASKED;
  if (!r && d.tool !== "pose") return;
  const est = state.slam.pose ? state.slam.pose.pose : [0, 0, 0];
  const [x, y] = s2w(d.x0, d.y0), moved = Math.hypot(d.x1 - d.x0, d.y1 - d.y0) > 4;
  const old = poses[rid] || {theta: !r ? est[2] : d.tool === "pose" ? r.payload.pose[2] : (r.payload.last_pose || [0, 0, 0])[2]};
  poses[rid] = {x: +x.toFixed(4), y: +y.toFixed(4), theta: moved ? +Math.atan2(-(d.y1 - d.y0), d.x1 - d.x0).toFixed(5) : old.theta};
  document.getElementById("correct").disabled = !poses[UNASKED];
}
function mapUp(ev) {
  const d = MAP.drag;
  if (!d) return;
  MAP.drag = null;
  d.x1 = ev.clientX - d.left; d.y1 = ev.clientY - d.top;
  const [r0, c0] = s2cell(d.x0, d.y0), [r1, c1] = s2cell(d.x1, d.y1);
  if (d.tool === "cell") {
    const inside = r0 >= 0 && c0 >= 0 && r0 < MAP.rows && c0 < MAP.cols && MAP.values;
    const occupied = !(inside && MAP.values[r0 * MAP.cols + c0] >= 50);
    send({op: "map_edit", edit: "cells", cells: [[r0, c0]], occupied});
  } else if (d.tool === "line") send({op: "map_edit", edit: "line", r0, c0, r1, c1});
  else if (d.tool === "free") send({op: "map_edit", edit: "free_region", r0, c0, r1, c1});
  else if (d.tool === "pose" || d.tool === "headset") { setPose(d); render(); }
  else if (d.tool === "walk") {
    const [x, y] = s2w(d.x1, d.y1);
    route.push([+x.toFixed(3), +y.toFixed(3)]);
    document.getElementById("walk").disabled = false;
  }
  drawSoon();
}
function setupMap() {
  const c = mapCanvas();
  c.addEventListener("mousedown", mapDown);
  c.addEventListener("contextmenu", (ev) => ev.preventDefault());
  window.addEventListener("mousemove", mapMove);
  window.addEventListener("mouseup", mapUp);
  c.addEventListener("wheel", (ev) => {
    ev.preventDefault();
    const b = c.getBoundingClientRect(), x = ev.clientX - b.left, y = ev.clientY - b.top;
    const s = Math.min(Math.max(MAP.s * Math.exp(-ev.deltaY * 0.0015), 0.02), 80), f = s / MAP.s;
    MAP.ox = x - (x - MAP.ox) * f; MAP.oy = y - (y - MAP.oy) * f; MAP.s = s; drawSoon();
  }, {passive: false});
  for (const b of document.querySelectorAll("button.tool")) b.onclick = () => setTool(b.dataset.tool);
  for (const i of document.querySelectorAll("#layers input")) i.onchange = () => { MAP.layers[i.dataset.layer] = i.checked; drawSoon(); };
  document.getElementById("fit").onclick = fitMap;
  document.getElementById("mapper-on").onclick = () => send({op: "mapper", on: true});
  document.getElementById("mapper-off").onclick = () => send({op: "mapper", on: false});
  document.getElementById("finish").onclick = () => send({op: "finish"});
  document.getElementById("correct").onclick = () => {
    const p = poses[UNASKED];
    if (!p) { banner(false, "draw the pose with the Pose tool first"); return; }
    send({op: "correct_pose", x: p.x, y: p.y, theta: p.theta});
    delete poses[UNASKED]; document.getElementById("correct").disabled = true; drawSoon();
  };
  document.getElementById("walk").onclick = () => {
    if (!route.length) { banner(false, "click waypoints with the Route tool first"); return; }
    send({op: "walk", route}); route = []; document.getElementById("walk").disabled = true; drawSoon();
  };
  window.addEventListener("resize", drawSoon);
}
function setTool(tool) {
  MAP.tool = tool;
  for (const b of document.querySelectorAll("button.tool")) b.classList.toggle("on", b.dataset.tool === tool);
}
// Screen (client) position of a map point or cell, for tests and tooling.
window.jisaMapPoint = (x, y) => { const b = mapCanvas().getBoundingClientRect(), [sx, sy] = w2s(x, y); return {x: b.left + sx, y: b.top + sy}; };
window.jisaMapCell = (row, col) => { const b = mapCanvas().getBoundingClientRect(), [sx, sy] = cell2s(row, col); return {x: b.left + sx, y: b.top + sy}; };
window.jisaMapValue = (row, col) => MAP.values ? MAP.values[row * MAP.cols + col] : null;
window.jisaMapPixel = (row, col) => Array.from(MAP.offg.getImageData(col, MAP.rows - 1 - row, 1, 1).data.slice(0, 3));
window.jisaMapColours = RGB;
window.jisaMapView = () => ({s: MAP.s, ox: MAP.ox, oy: MAP.oy, seq: MAP.seq, rows: MAP.rows, cols: MAP.cols});
window.jisaSetTool = setTool;

function renderSlam() {
  const sec = document.getElementById("slam"), sl = state.slam;
  sec.classList.toggle("hidden", !sl);
  if (!sl) return;
  const g = sl.geometry, p = sl.pose;
  document.getElementById("mapinfo").textContent = (g ? g.cols + " x " + g.rows + " cells of " + g.delta + " m · map #" + sl.map_seq : "no map yet")
    + (p ? " · " + sl.robot + " at " + xy(p.pose) + ", " + deg(p.pose[2]) + "° · N_eff " + p.n_eff.toFixed(1) : "")
    + (sl.mapper_on === null ? "" : " · builder " + (sl.mapper_on ? "on" : "off") + " (your last switch)")
    + (sl.finished ? " · you are done" : "");
  document.getElementById("finish").disabled = sl.finished;
  if (!MAP.fitted && g) fitMap();
  drawSoon();
}

// ------------------------------------------------------------------ requests
function drawRequest(canvas, r) {
  image(r.image, (img) => {
    canvas.width = img.naturalWidth; canvas.height = img.naturalHeight;
    fit(canvas, img, 1);
    const g = canvas.getContext("2d"); g.drawImage(img, 0, 0);
    const cell = r.grid ? img.naturalWidth / r.grid[1] : 28;
    g.lineWidth = Math.max(2, cell / 10);
    if (r.task === "merge_approval" && r.payload.location) {
      const colours = ["#00e5ff", "#ffea00"]; let i = 0;
      for (const [, yx] of Object.entries(r.payload.location)) {
        g.strokeStyle = colours[i++ % 2]; g.strokeRect(yx[1] * cell + 1, yx[0] * cell + 1, cell - 2, cell - 2);
      }
      const to = places[r.request_id];
      if (to) {  // where the person puts the single piece instead, and its top side
        g.strokeStyle = "#ff00ff"; g.setLineDash([cell / 4, cell / 6]);
        g.strokeRect(to.x * cell + 1, to.y * cell + 1, cell - 2, cell - 2);
        g.setLineDash([]);
        const c = [to.x * cell + cell / 2, to.y * cell + cell / 2], d = [[0, -1], [-1, 0], [0, 1], [1, 0]][to.turns];
        g.beginPath(); g.moveTo(c[0], c[1]); g.lineTo(c[0] + d[0] * cell / 2.5, c[1] + d[1] * cell / 2.5); g.stroke();
      }
      if (r.single) {
        canvas.style.cursor = "crosshair";
        canvas.onclick = (ev) => {  // click the cell where the single piece belongs
          const b = canvas.getBoundingClientRect(), k = b.width / canvas.width * cell;
          const y = Math.floor((ev.clientY - b.top) / k), x = Math.floor((ev.clientX - b.left) / k);
          places[r.request_id] = {y, x, turns: (places[r.request_id] || r.single).turns};
          render();
        };
      }
    }
    if (r.task === "trim_approval") {
      const f = frames[r.request_id] || r.payload.frame;
      const h = r.payload.frame.height, w = r.payload.frame.width;
      const [fh, fw] = (f.turns - r.payload.frame.turns) % 2 ? [w, h] : [h, w];
      g.strokeStyle = "#ff1744"; g.setLineDash([cell / 3, cell / 5]);
      g.strokeRect(f.x * cell, f.y * cell, fw * cell, fh * cell);
      canvas.style.cursor = "move";
      canvas.onmousedown = (ev) => {  // drag the frame by whole pieces
        ev.preventDefault();
        const b = canvas.getBoundingClientRect();
        TRIM.drag = {r, x0: ev.clientX, y0: ev.clientY, k: b.width / canvas.width * cell,
                     f0: {y: f.y, x: f.x, turns: f.turns}};
      };
    }
    canvas.dataset.drawn = "1";  // sized and listening: its picture's image has loaded
  });
}
const TRIM = {drag: null};
window.addEventListener("mousemove", (ev) => {
  const d = TRIM.drag;
  if (!d) return;
  const dy = Math.round((ev.clientY - d.y0) / d.k), dx = Math.round((ev.clientX - d.x0) / d.k);
  const f = frames[d.r.request_id] || d.f0;
  if (f.y !== d.f0.y + dy || f.x !== d.f0.x + dx) { frames[d.r.request_id] = {y: d.f0.y + dy, x: d.f0.x + dx, turns: d.f0.turns}; render(); }
});
window.addEventListener("mouseup", () => { TRIM.drag = null; });
// The centre of a trim request's frame on its canvas (`at`, CSS pixels from the canvas's
// top-left corner, as a click's position is given), the size of one piece there, and
// the frame; `drag`, where a drag of it began on the screen, if one has.
window.jisaTrimFrame = (rid) => {
  const r = state.pending.find(r => r.request_id === rid), canvas = document.querySelector(`.request[data-request-id="${rid}"] canvas`);
  const k = canvas.getBoundingClientRect().width / r.grid[1], f = frames[rid] || r.payload.frame;
  const d = TRIM.drag && TRIM.drag.r.request_id === rid ? {x: TRIM.drag.x0, y: TRIM.drag.y0} : null;
  return {at: {x: (f.x + 0.5) * k, y: (f.y + 0.5) * k}, piece: k, frame: f, drag: d};
};
// The centre of cell (y, x) of a merge request's picture, on its canvas (CSS pixels from
// its top-left corner).
window.jisaPlaceCell = (rid, y, x) => {
  const r = state.pending.find(r => r.request_id === rid), canvas = document.querySelector(`.request[data-request-id="${rid}"] canvas`);
  const k = canvas.getBoundingClientRect().width / r.grid[1];
  return {x: (x + 0.5) * k, y: (y + 0.5) * k};
};
function describe(r) {
  const p = r.payload;
  if (r.task === "merge_approval") return r.request_id + " · SC " + r.sc_value.toFixed(2) + " < " + r.sc_threshold.toFixed(2) + " · pieces " + p.pieces.join(" & ") + " outlined";
  if (r.task === "trim_approval") return r.request_id + " · frame " + JSON.stringify(p.frame);
  if (r.task === "pose_estimation") return r.request_id + " · N_eff/N " + r.sc_value.toFixed(2) + " < " + r.sc_threshold.toFixed(2) + " · estimate " + xy(p.pose) + ", " + deg(p.pose[2]) + "° (scan " + p.scan + ")";
  if (r.task === "hmd_relocalize") return r.request_id + " · tracking lost" + (p.last_pose ? " near " + xy(p.last_pose) : "");
  if (r.task === "map_area") return r.request_id + " · no path to the goal " + xy(p.goal) + (p.from ? " from " + xy(p.from) : "");
  return r.request_id + " · " + JSON.stringify(p);
}
function renderRequests() {
  const box = document.getElementById("requests"); box.replaceChildren();
  document.getElementById("npending").textContent = "(" + state.pending.length + ")";
  if (!state.pending.length) box.append(el("p", {class: "muted"}, "No request waiting for you."));
  state.pending.forEach((r, i) => {
    const count = r.remaining_s === null ? "waits for you" : r.remaining_s.toFixed(1) + " s left, then " + r.strategy + (r.default ? " (" + r.default + ")" : "");
    const card = el("div", {class: "request" + (i === 0 ? " head" : ""), "data-request-id": r.request_id, "data-task": r.task},
      el("div", {}, el("b", {}, r.task.replace("_", " ")), " from ", r.requester, " · ", el("span", {class: "count"}, count)),
      el("div", {class: "muted"}, describe(r)));
    if (r.image) { const canvas = el("canvas", {class: "img"}); card.append(canvas); drawRequest(canvas, r); }
    const rid = r.request_id, edited = poses[rid];
    if (r.answered) card.append(el("div", {class: "muted"}, "sent: " + r.answered + ", waiting for the coordinator"));
    else if (r.task === "trim_approval") {
      card.append(el("button", {class: "approve", onclick: () => respond(rid, frames[rid] ? "edit" : "approve")}, frames[rid] ? "Send edited frame" : "Approve frame"));
      card.append(el("button", {onclick: () => moveFrame(r, 0, 0, 1)}, "Turn"));
      card.append(el("button", {onclick: () => { delete frames[rid]; render(); }}, "Reset"));
      card.append(el("div", {class: "muted"}, "drag the frame, or the arrow keys"));
    } else if (r.task === "pose_estimation" || r.task === "hmd_relocalize") {
      const pose = r.task === "pose_estimation", tool = pose ? "pose" : "headset";
      card.append(el("button", {class: "approve", onclick: () => respond(rid, "approve")}, pose ? "Approve estimate (a)" : "Confirm (a)"));
      card.append(el("button", {class: "tool-select", onclick: () => { setTool(tool); if (pose) centreOn(r.payload.pose[0], r.payload.pose[1]); }}, pose ? "Correct on the map" : "Place the headset on the map"));
      card.append(el("button", {class: "send-pose", disabled: !edited, onclick: () => respond(rid, "edit")}, pose ? "Send corrected pose (Enter)" : "Send headset pose (Enter)"));
      card.append(el("div", {class: "muted"}, edited ? "drawn: " + xy([edited.x, edited.y]) + ", " + deg(edited.theta) + "°" : "on the map with the " + (pose ? "Pose" : "Headset") + " tool: press at the position, drag toward the heading"));
    } else if (r.task === "map_area") {
      card.append(el("button", {class: "approve", onclick: () => respond(rid, "approve")}, "Acknowledge (a)"));
      card.append(el("button", {class: "decline", onclick: () => respond(rid, "decline")}, "Decline (d)"));
      card.append(el("button", {onclick: () => centreOn(r.payload.goal[0], r.payload.goal[1])}, "Show the goal"));
      card.append(el("button", {onclick: () => send({op: "mapper", on: true})}, "Builder on"));
      card.append(el("button", {onclick: () => send({op: "mapper", on: false})}, "Builder off"));
    } else {
      card.append(el("button", {class: "approve", onclick: () => respond(rid, "approve")}, "Approve (a)"));
      card.append(el("button", {class: "decline", onclick: () => respond(rid, "decline")}, "Decline (d)"));
      if (r.single) {
        const to = places[rid];
        card.append(el("button", {class: "send-place", disabled: !to, onclick: () => respond(rid, "edit")}, "Send placement (p)"));
        card.append(el("button", {class: "turn-place", disabled: !to, onclick: () => { places[rid] = {...to, turns: (to.turns + 1) % 4}; render(); }}, "Turn piece (t)"));
        card.append(el("div", {class: "muted"}, to ? "piece " + r.single.piece + " to row " + to.y + ", column " + to.x + ", " + to.turns + " quarter turns (arrow: its top)" : "wrong place for piece " + r.single.piece + "? click the cell where it belongs"));
      }
    }
    box.append(card);
  });
}
function moveFrame(r, dy, dx, dt) {
  const f = frames[r.request_id] || {y: r.payload.frame.y, x: r.payload.frame.x, turns: r.payload.frame.turns};
  frames[r.request_id] = {y: f.y + dy, x: f.x + dx, turns: (f.turns + dt) % 4};
  render();
}

// ------------------------------------------------------------------ puzzles
function fit(canvas, img, zoom) {  // small images drawn larger, crisp
  const w = canvas.width, h = canvas.height;
  const k = Math.min(3, Math.max(1, Math.floor(240 / Math.max(w, h))));
  canvas.style.width = Math.min(w * k, 560) * zoom + "px";
}
function view(target) { return views[target] = views[target] || {rot: 0, zoom: 1}; }
// image (x, y) <-> canvas (x, y) of a puzzle view turned by rot quarter turns clockwise
function toCanvas(v, w, h, x, y) { return [[x, y], [h - y, x], [w - x, h - y], [y, w - x]][v.rot]; }
function toImage(v, w, h, x, y) { return [[x, y], [y, h - x], [w - x, h - y], [w - y, x]][v.rot]; }
function renderPuzzles() {
  const box = document.getElementById("puzzles"); box.replaceChildren();
  document.getElementById("puzzlesec").classList.toggle("hidden", !state.puzzles.length);
  for (const p of state.puzzles) {
    const sel = selection[p.target] = selection[p.target] || new Set(), v = view(p.target);
    if (p.cells) { const ids = new Set(p.cells.map(c => c[0])); for (const s of [...sel]) if (!ids.has(s)) sel.delete(s); }
    const canvas = el("canvas", {class: "img", "data-target": p.target});
    const card = el("div", {class: "puzzle", "data-target": p.target},
      el("div", {}, el("b", {}, p.target), " ", p.name, " · ", p.phase.replace("_", " ")),
      el("div", {class: "muted"}, "completion " + (100 * p.completion).toFixed(1) + " % · " + p.merges + " merges" + (p.clusters ? " · " + p.clusters + " clusters" : "")),
      el("div", {class: "wrap"}, canvas),
      el("button", {class: "decline delete", onclick: () => {
        if (!sel.size) { banner(false, "select pieces of " + p.target + " first"); return; }
        send({op: "delete", target: p.target, cluster: p.cluster, pieces: [...sel]}); sel.clear();
      }}, "Delete selected (" + sel.size + ")"),
      el("button", {class: "rotl", title: "turn the view left", onclick: () => { v.rot = (v.rot + 3) % 4; render(); }}, "⟲"),
      el("button", {class: "rotr", title: "turn the view right", onclick: () => { v.rot = (v.rot + 1) % 4; render(); }}, "⟳"),
      el("button", {class: "zoomout", title: "zoom out", onclick: () => { v.zoom = Math.max(0.5, v.zoom / 1.5); render(); }}, "−"),
      el("button", {class: "zoomin", title: "zoom in", onclick: () => { v.zoom = Math.min(6, v.zoom * 1.5); render(); }}, "+"));
    box.append(card);
    if (!p.image) continue;
    image(p.image, (img) => {
      const w = img.naturalWidth, h = img.naturalHeight;
      [canvas.width, canvas.height] = v.rot % 2 ? [h, w] : [w, h];
      fit(canvas, img, v.zoom);
      const g = canvas.getContext("2d");
      g.save(); g.translate(canvas.width / 2, canvas.height / 2); g.rotate(v.rot * Math.PI / 2);
      g.translate(-w / 2, -h / 2); g.drawImage(img, 0, 0);
      const s = p.piece_px; g.strokeStyle = "#ff1744"; g.lineWidth = 3;
      for (const [id, y, x] of p.cells) if (sel.has(id)) g.strokeRect(x * s + 1.5, y * s + 1.5, s - 3, s - 3);
      g.restore();
    });
    canvas.onclick = (ev) => {
      const r = canvas.getBoundingClientRect(), img = images[p.image];
      const [ix, iy] = toImage(v, img.naturalWidth, img.naturalHeight, (ev.clientX - r.left) * canvas.width / r.width, (ev.clientY - r.top) * canvas.height / r.height);
      const x = Math.floor(ix / p.piece_px), y = Math.floor(iy / p.piece_px);
      const cell = p.cells.find(c => c[1] === y && c[2] === x);
      if (!cell) return;
      if (sel.has(cell[0])) sel.delete(cell[0]); else sel.add(cell[0]);
      render();
    };
  }
}
// Where a piece of a puzzle's largest cluster is on its canvas (CSS pixels from its
// top-left corner; for tests and tooling: the canvas moves on the page when the cards
// above it change).
window.jisaCellCenter = (target, index) => {
  const p = state.puzzles.find(p => p.target === target), v = view(target), img = images[p.image];
  const canvas = document.querySelector(`canvas[data-target="${target}"]`);
  const [, y, x] = p.cells[index], k = canvas.getBoundingClientRect().width / canvas.width;
  const [cx, cy] = toCanvas(v, img.naturalWidth, img.naturalHeight, (x + 0.5) * p.piece_px, (y + 0.5) * p.piece_px);
  return {x: cx * k, y: cy * k, piece: p.cells[index][0]};
};

// ------------------------------------------------------------------ you, agents, log
// The coordinator's estimate of this person (`state.you`), and the toggle: what the
// person says (step away, back) goes to the coordinator as `supervisor.availability`.
function believed(you) { return you.said || you.state; }
function renderPresence() {
  const you = state.you, bar = document.getElementById("presence");
  if (!you) return;
  const away = you.state === "away";
  bar.className = away ? "away" : "present";
  bar.dataset.state = you.state;
  document.getElementById("presence-text").textContent = (away
    ? "The agents think you are away (" + you.reason + ") — they go on alone"
    : "The agents think you are present" + (you.reason ? " (" + you.reason + ")" : "") + ": they ask you")
    + (you.said && you.said !== you.state ? " · you said " + (you.said === "away" ? "you step away" : "you are back") + ", waiting for the coordinator" : "");
  const toggle = document.getElementById("presence-toggle");
  toggle.textContent = believed(you) === "away" ? "I'm back" : "Step away";
  toggle.dataset.next = believed(you) === "away" ? "present" : "away";
}
document.getElementById("presence-toggle").onclick = () => {
  if (!state || !state.you) { banner(false, "not connected to the session yet: nothing sent"); return; }
  send({op: "availability", state: believed(state.you) === "away" ? "present" : "away"});
};
function renderAgents() {
  const box = document.getElementById("agentlist"), you = state.you;
  if (you) document.getElementById("yourtime").textContent = "· your time: " + you.answered + " answered in " + you.spent_s.toFixed(1) + " s" + (you.alone ? " · " + you.alone + " went on without you" : "");
  if (!state.agents.length) return;
  const head = el("tr", {}, ...[["agent", ""], ["kind", ""], ["status", "alive, silent or gone; for a supervisor, whether the agents think it is present"],
    ["by you", "its requests you answered"], ["your time", "simulated seconds from each offer reaching you to your answer, summed"],
    ["alone", "its requests that went on without you (time-outs, defaults while you were away)"], ["", ""]].map(([t, title]) => el("th", {title}, t)));
  const rows = state.agents.map(a => el("tr", {"data-agent": a.id},
    el("td", {}, el("b", {}, a.id)), el("td", {class: "muted"}, a.kind),
    el("td", {class: "status st-" + a.status}, a.status + (a.status === "silent" ? " " + a.silent_s + " s" : ""),
      ...(a.availability ? [" · ", el("span", {class: "av-" + a.availability.state, title: a.availability.reason}, a.availability.state)] : [])),
    el("td", {class: "num answered"}, a.answered ? String(a.answered) : "–"),
    el("td", {class: "num spent"}, a.answered ? a.spent_s.toFixed(1) + " s" : "–"),
    el("td", {class: "num alone"}, a.alone ? String(a.alone) : "–"),
    el("td", {class: "muted"}, a.detail)));
  box.replaceChildren(el("table", {}, head, ...rows));
  box.className = "";
}
function renderLog() {
  const box = document.getElementById("lines"); box.replaceChildren();
  for (const l of state.log.slice().reverse()) box.append(el("div", {class: "log-" + l.level}, l.t.toFixed(1).padStart(7) + "  " + l.level.padEnd(14) + l.text));
}
function render() {
  if (!state) return;
  document.getElementById("agent").textContent = "as " + state.agent;
  document.getElementById("now").textContent = state.now_s.toFixed(1);
  renderPresence(); renderRequests(); renderSlam(); renderPuzzles(); renderAgents(); renderLog();
}
document.addEventListener("keydown", (ev) => {
  if (ev.target.tagName === "INPUT") return;
  if (ev.key === "f") { fitMap(); return; }
  if (!state || !state.pending.length) return;
  const r = state.pending[0];
  if (r.answered) return;
  const pose = r.task === "pose_estimation" || r.task === "hmd_relocalize";
  if (ev.key === "a") respond(r.request_id, r.task === "trim_approval" && frames[r.request_id] ? "edit" : "approve");
  else if (ev.key === "d") {
    if (r.task === "trim_approval") banner(false, "a trim frame is approved or edited, not declined");
    else if (pose) banner(false, "a " + r.task + " request is approved or corrected on the map, not declined");
    else respond(r.request_id, "decline");
  } else if (ev.key === "Enter" && pose) {
    if (poses[r.request_id]) respond(r.request_id, "edit"); else banner(false, "draw the pose on the map first (Pose/Headset tool)");
  } else if (r.single && places[r.request_id] && (ev.key === "p" || ev.key === "t")) {
    const to = places[r.request_id];
    if (ev.key === "p") respond(r.request_id, "edit"); else { places[r.request_id] = {...to, turns: (to.turns + 1) % 4}; render(); }
  } else if (r.task === "trim_approval") {
    const moves = {ArrowUp: [-1, 0, 0], ArrowDown: [1, 0, 0], ArrowLeft: [0, -1, 0], ArrowRight: [0, 1, 0], t: [0, 0, 1]};
    if (moves[ev.key]) { ev.preventDefault(); moveFrame(r, ...moves[ev.key]); }
  }
});
setupMap();
connect();
