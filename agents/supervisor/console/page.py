# ruff: noqa: E501 - the page is HTML and JavaScript, not Python
"""The console page: one static HTML file with its script, no build step (kept in a
module so that every install ships it)."""

INDEX_HTML = r"""<!doctype html>
<html lang="en">
<head>
<meta charset="utf-8">
<title>JISA supervisor console</title>
<style>
  body { font: 14px system-ui, sans-serif; margin: 0; background: #f4f4f2; color: #222; }
  header { background: #263238; color: #fff; padding: 8px 14px; display: flex; gap: 18px; align-items: baseline; }
  header h1 { font-size: 17px; margin: 0; }
  #conn.bad { color: #ff8a80; }
  main { display: grid; grid-template-columns: minmax(340px, 1fr) minmax(340px, 1fr); gap: 12px; padding: 12px; }
  section { background: #fff; border-radius: 6px; padding: 10px; box-shadow: 0 1px 2px #0002; }
  h2 { font-size: 15px; margin: 0 0 8px; }
  .request { border: 1px solid #ccc; border-radius: 5px; padding: 8px; margin-bottom: 8px; }
  .request.head { border-color: #1565c0; border-width: 2px; }
  .request .count { font-weight: bold; color: #c62828; }
  canvas { display: block; max-width: 100%; image-rendering: pixelated; background: #111; margin: 6px 0; }
  button { font-size: 14px; padding: 4px 10px; margin-right: 6px; cursor: pointer; }
  button.approve { background: #2e7d32; color: #fff; border: 0; border-radius: 3px; }
  button.decline { background: #c62828; color: #fff; border: 0; border-radius: 3px; }
  .puzzle { display: inline-block; vertical-align: top; margin: 0 10px 10px 0; }
  #banner { min-height: 22px; padding: 4px 14px; }
  #banner.error { background: #ffebee; color: #b71c1c; font-weight: bold; }
  #banner.ok { background: #e8f5e9; color: #1b5e20; }
  #log { grid-column: 1 / span 2; max-height: 220px; overflow: auto; font: 12px ui-monospace, monospace; }
  #log div.log-error { color: #b71c1c; } #log div.log-you { color: #1565c0; } #log div.log-timeout { color: #e65100; }
  .muted { color: #777; }
  kbd { border: 1px solid #aaa; border-radius: 3px; padding: 0 4px; background: #fafafa; }
</style>
</head>
<body>
<header><h1>JISA supervisor console</h1><span id="agent"></span><span>sim time <b id="now">-</b> s</span>
  <span id="conn" class="bad">connecting…</span>
  <span class="muted"><kbd>a</kbd> approve · <kbd>d</kbd> decline (first request) · arrows/<kbd>t</kbd> move/turn the trim frame</span></header>
<div id="banner" role="alert"></div>
<main>
  <section><h2>Pending requests <span id="npending" class="muted"></span></h2><div id="requests"></div></section>
  <section><h2>Puzzles</h2><p class="muted">Click pieces of the largest cluster to select them, then delete the selection.</p><div id="puzzles"></div></section>
  <section id="log"><h2>Log</h2><div id="lines"></div></section>
</main>
<script>
"use strict";
const params = new URLSearchParams(location.search);
const token = params.get("token");
const q = token ? "?token=" + encodeURIComponent(token) : "";
let ws = null, state = null;
const images = {};            // key -> HTMLImageElement
const selection = {};         // target -> Set of piece ids
const frames = {};            // request_id -> edited frame {y, x, turns}
window.jisaClicks = [];       // [{what, t}] for latency measurements
window.jisaResults = [];

function banner(ok, text) {
  const b = document.getElementById("banner");
  b.className = ok ? "ok" : "error"; b.textContent = text;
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
  if (decision === "edit") msg.edit = frames[rid];
  send(msg);
}
function connect() {
  ws = new WebSocket((location.protocol === "https:" ? "wss://" : "ws://") + location.host + "/ws" + q);
  ws.onopen = () => { const c = document.getElementById("conn"); c.textContent = "connected"; c.className = ""; };
  ws.onclose = () => { const c = document.getElementById("conn"); c.textContent = "disconnected, retrying…"; c.className = "bad"; setTimeout(connect, 1000); };
  ws.onmessage = (ev) => {
    const m = JSON.parse(ev.data);
    if (m.type === "state") { state = m; render(); }
    else if (m.type === "result") { window.jisaResults.push(m); banner(m.ok, m.message); }
  };
}
function el(tag, attrs, ...kids) {
  const e = document.createElement(tag);
  for (const [k, v] of Object.entries(attrs || {})) { if (k === "onclick") e.onclick = v; else e.setAttribute(k, v); }
  for (const k of kids) e.append(k);
  return e;
}
function fit(canvas, img) {  // small images drawn larger, crisp
  canvas.width = img.naturalWidth; canvas.height = img.naturalHeight;
  canvas.style.width = Math.min(img.naturalWidth * Math.min(3, Math.max(1, Math.floor(240 / Math.max(img.naturalWidth, img.naturalHeight)))), 560) + "px";
}
function drawRequest(canvas, r) {
  image(r.image, (img) => {
    fit(canvas, img);
    const g = canvas.getContext("2d"); g.drawImage(img, 0, 0);
    const cell = r.grid ? img.naturalWidth / r.grid[1] : 28;
    g.lineWidth = Math.max(2, cell / 10);
    if (r.task === "merge_approval" && r.payload.location) {
      const colours = ["#00e5ff", "#ffea00"]; let i = 0;
      for (const [, yx] of Object.entries(r.payload.location)) {
        g.strokeStyle = colours[i++ % 2]; g.strokeRect(yx[1] * cell + 1, yx[0] * cell + 1, cell - 2, cell - 2);
      }
    }
    if (r.task === "trim_approval") {
      const f = frames[r.request_id] || r.payload.frame;
      const h = r.payload.frame.height, w = r.payload.frame.width;
      const [fh, fw] = (f.turns - r.payload.frame.turns) % 2 ? [w, h] : [h, w];
      g.strokeStyle = "#ff1744"; g.setLineDash([cell / 3, cell / 5]);
      g.strokeRect(f.x * cell, f.y * cell, fw * cell, fh * cell);
    }
  });
}
function renderRequests() {
  const box = document.getElementById("requests"); box.replaceChildren();
  document.getElementById("npending").textContent = "(" + state.pending.length + ")";
  if (!state.pending.length) box.append(el("p", {class: "muted"}, "No request waiting for you."));
  state.pending.forEach((r, i) => {
    const count = r.remaining_s === null ? "no time-out" : r.remaining_s.toFixed(1) + " s left, then " + r.strategy + (r.default ? " (" + r.default + ")" : "");
    const card = el("div", {class: "request" + (i === 0 ? " head" : ""), "data-request-id": r.request_id, "data-task": r.task},
      el("div", {}, el("b", {}, r.task.replace("_", " ")), " from ", r.requester, " · ", el("span", {class: "count"}, count)),
      el("div", {class: "muted"}, r.request_id + (r.task === "merge_approval" ? " · SC " + r.sc_value.toFixed(2) + " < " + r.sc_threshold.toFixed(2) + " · pieces " + r.payload.pieces.join(" & ") + " outlined" : " · frame " + JSON.stringify(r.payload.frame))));
    const canvas = el("canvas", {}); card.append(canvas);
    if (r.image) drawRequest(canvas, r);
    if (r.answered) card.append(el("div", {class: "muted"}, "sent: " + r.answered + ", waiting for the coordinator"));
    else if (r.task === "trim_approval") {
      card.append(el("button", {class: "approve", onclick: () => respond(r.request_id, frames[r.request_id] ? "edit" : "approve")}, frames[r.request_id] ? "Send edited frame" : "Approve frame"));
      card.append(el("button", {onclick: () => moveFrame(r, 0, 0, 1)}, "Turn"));
      card.append(el("button", {onclick: () => { delete frames[r.request_id]; render(); }}, "Reset"));
    } else {
      card.append(el("button", {class: "approve", onclick: () => respond(r.request_id, "approve")}, "Approve (a)"));
      card.append(el("button", {class: "decline", onclick: () => respond(r.request_id, "decline")}, "Decline (d)"));
    }
    box.append(card);
  });
}
function moveFrame(r, dy, dx, dt) {
  const f = frames[r.request_id] || {y: r.payload.frame.y, x: r.payload.frame.x, turns: r.payload.frame.turns};
  frames[r.request_id] = {y: f.y + dy, x: f.x + dx, turns: (f.turns + dt) % 4};
  render();
}
function renderPuzzles() {
  const box = document.getElementById("puzzles"); box.replaceChildren();
  for (const p of state.puzzles) {
    const sel = selection[p.target] = selection[p.target] || new Set();
    if (p.cells) { const ids = new Set(p.cells.map(c => c[0])); for (const s of [...sel]) if (!ids.has(s)) sel.delete(s); }
    const canvas = el("canvas", {"data-target": p.target});
    const card = el("div", {class: "puzzle", "data-target": p.target},
      el("div", {}, el("b", {}, p.target), " ", p.name, " · ", p.phase.replace("_", " ")),
      el("div", {class: "muted"}, "completion " + (100 * p.completion).toFixed(1) + " % · " + p.merges + " merges" + (p.clusters ? " · " + p.clusters + " clusters" : "")),
      canvas,
      el("button", {class: "decline delete", onclick: () => {
        if (!sel.size) { banner(false, "select pieces of " + p.target + " first"); return; }
        send({op: "delete", target: p.target, cluster: p.cluster, pieces: [...sel]}); sel.clear();
      }}, "Delete selected (" + sel.size + ")"));
    box.append(card);
    if (!p.image) continue;
    image(p.image, (img) => {
      fit(canvas, img);
      const g = canvas.getContext("2d"); g.drawImage(img, 0, 0);
      const s = p.piece_px; g.strokeStyle = "#ff1744"; g.lineWidth = 3;
      for (const [id, y, x] of p.cells) if (sel.has(id)) g.strokeRect(x * s + 1.5, y * s + 1.5, s - 3, s - 3);
    });
    canvas.onclick = (ev) => {
      const r = canvas.getBoundingClientRect();
      const x = Math.floor((ev.clientX - r.left) * canvas.width / r.width / p.piece_px);
      const y = Math.floor((ev.clientY - r.top) * canvas.height / r.height / p.piece_px);
      const cell = p.cells.find(c => c[1] === y && c[2] === x);
      if (!cell) return;
      if (sel.has(cell[0])) sel.delete(cell[0]); else sel.add(cell[0]);
      render();
    };
  }
}
// Screen position of a piece of a puzzle's largest cluster (for tests and tooling).
window.jisaCellCenter = (target, index) => {
  const p = state.puzzles.find(p => p.target === target);
  const canvas = document.querySelector(`canvas[data-target="${target}"]`);
  const r = canvas.getBoundingClientRect(), [, y, x] = p.cells[index];
  const k = r.width / canvas.width;
  return {x: r.left + (x + 0.5) * p.piece_px * k, y: r.top + (y + 0.5) * p.piece_px * k, piece: p.cells[index][0]};
};
function renderLog() {
  const box = document.getElementById("lines"); box.replaceChildren();
  for (const l of state.log.slice().reverse()) box.append(el("div", {class: "log-" + l.level}, l.t.toFixed(1).padStart(7) + "  " + l.level.padEnd(14) + l.text));
}
function render() {
  if (!state) return;
  document.getElementById("agent").textContent = "as " + state.agent;
  document.getElementById("now").textContent = state.now_s.toFixed(1);
  renderRequests(); renderPuzzles(); renderLog();
}
document.addEventListener("keydown", (ev) => {
  if (!state || !state.pending.length || ev.target.tagName === "INPUT") return;
  const r = state.pending[0];
  if (r.answered) return;
  if (ev.key === "a") respond(r.request_id, r.task === "trim_approval" && frames[r.request_id] ? "edit" : "approve");
  else if (ev.key === "d") { if (r.task === "trim_approval") banner(false, "a trim frame is approved or edited, not declined"); else respond(r.request_id, "decline"); }
  else if (r.task === "trim_approval") {
    const moves = {ArrowUp: [-1, 0, 0], ArrowDown: [1, 0, 0], ArrowLeft: [0, -1, 0], ArrowRight: [0, 1, 0], t: [0, 0, 1]};
    if (moves[ev.key]) { ev.preventDefault(); moveFrame(r, ...moves[ev.key]); }
  }
});
connect();
</script>
</body>
</html>
"""
