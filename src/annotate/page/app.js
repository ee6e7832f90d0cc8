// playfusion annotate: the page's logic. Plain JavaScript, no build step. The server holds the
// annotations file; every change here sends the whole segment list, which the server saves atomically.
"use strict";

const $ = (id) => document.getElementById(id);
const HISTORY = 200; // undo steps kept (at least 50 are promised)

const st = {
  recordings: [], segments: [], findings: [], horizon: 1.6, suggestions: false,
  rec: 0, t: 0, playing: false, speed: 1,
  pendingStart: null, selected: null, proposal: -1, dismissed: new Set(),
  undo: [], redo: [], drag: null, frameBusy: {}, frameWanted: {},
};

function current() { return st.recordings[st.rec]; }
function showError(text) { const e = $("error"); e.textContent = text; e.hidden = !text; }

async function load() {
  const r = await fetch("/api/state");
  if (!r.ok) { showError(`the server answered ${r.status}: ${await r.text()}`); return; }
  const s = await r.json();
  Object.assign(st, { recordings: s.recordings, segments: s.segments, findings: s.findings, horizon: s.horizon_s, suggestions: s.suggestions });
  const sel = $("recording");
  sel.innerHTML = "";
  s.recordings.forEach((rec, i) => {
    const o = document.createElement("option");
    o.value = i; o.textContent = rec.error ? `${rec.name} (did not open)` : `${rec.name} (${rec.duration_s.toFixed(1)} s)`;
    sel.appendChild(o);
  });
  const bad = s.recordings.filter((x) => x.error).map((x) => `${x.name}: ${x.error}`);
  showError(bad.join("\n"));
  st.rec = Math.max(0, s.recordings.findIndex((x) => !x.error));
  sel.value = st.rec;
  buildFrames();
  render();
}

function buildFrames() {
  const box = $("frames");
  box.innerHTML = "";
  const rec = current();
  if (!rec || rec.error) return;
  rec.cameras.forEach((c, i) => {
    const f = document.createElement("figure");
    const img = document.createElement("img");
    img.id = `cam${i}`; img.alt = c.topic;
    img.addEventListener("load", () => frameDone(i));
    img.addEventListener("error", () => frameDone(i));
    const cap = document.createElement("figcaption");
    cap.textContent = `${c.topic} (${c.frames} frames)`;
    f.append(img, cap);
    box.appendChild(f);
  });
}

function frameIndex(times, t) {
  let lo = 0, hi = times.length - 1;
  if (t < times[0]) return 0;
  while (lo < hi) { const m = (lo + hi + 1) >> 1; if (times[m] <= t + 1e-6) lo = m; else hi = m - 1; }
  return lo;
}

function showFrames() {
  const rec = current();
  if (!rec || rec.error) return;
  rec.cameras.forEach((c, i) => {
    const k = frameIndex(c.times_s, st.t);
    if (st.frameWanted[i] === k) return;
    st.frameWanted[i] = k;
    if (!st.frameBusy[i]) requestFrame(i);
  });
}

function requestFrame(i) {
  const c = current().cameras[i];
  st.frameBusy[i] = st.frameWanted[i];
  $(`cam${i}`).src = `/api/frame?rec=${st.rec}&cam=${i}&t=${c.times_s[st.frameWanted[i]].toFixed(6)}`;
}

function frameDone(i) {
  const shown = st.frameBusy[i];
  st.frameBusy[i] = undefined;
  if (st.frameWanted[i] !== shown) requestFrame(i);
}

// ---- editing, undo and saving ----

function commit(change) {
  st.undo.push(JSON.stringify(st.segments));
  if (st.undo.length > HISTORY) st.undo.shift();
  st.redo = [];
  change();
  save();
}

function undo() { if (st.undo.length) { st.redo.push(JSON.stringify(st.segments)); st.segments = JSON.parse(st.undo.pop()); save(); } }
function redo() { if (st.redo.length) { st.undo.push(JSON.stringify(st.segments)); st.segments = JSON.parse(st.redo.pop()); save(); } }

async function save(full = true) {
  if (full) render();
  const r = await fetch("/api/annotations", { method: "PUT", headers: { "content-type": "application/json" }, body: JSON.stringify({ segments: st.segments }) });
  if (!r.ok) { $("saved").textContent = "NOT SAVED"; showError(`saving failed: ${await r.text()}`); return; }
  st.findings = (await r.json()).findings;
  $("saved").textContent = `saved ${new Date().toLocaleTimeString()}`;
  $("saved").dataset.count = String(st.segments.length);
  $("saved").dataset.instructions = JSON.stringify(st.segments.map((s) => s.instruction));
  renderChecks();
}

function round(t) { return Math.round(t * 1000) / 1000; }

function markStart(t) { st.pendingStart = round(t); render(); }

function markEnd(t, instruction = "") {
  if (st.pendingStart === null) { markStart(t); return; }
  const [a, b] = [st.pendingStart, round(t)].sort((x, y) => x - y);
  st.pendingStart = null;
  if (b - a < 1e-3) { render(); return; }
  commit(() => { st.segments.push({ bag: current().name, start: a, end: b, instruction }); st.selected = st.segments.length - 1; });
  const input = document.querySelector(`input.instruction[data-index="${st.selected}"]`);
  if (input) input.focus();
}

function proposals() { const r = current(); return r && !r.error ? r.proposals.filter((p) => !st.dismissed.has(`${st.rec}:${p.t_s}`)) : []; }

function nextProposal(dir) {
  const ps = proposals();
  if (!ps.length) return;
  let k = dir > 0 ? ps.findIndex((p) => p.t_s > st.t + 1e-3) : ps.map((p) => p.t_s < st.t - 1e-3).lastIndexOf(true);
  if (k < 0) k = dir > 0 ? ps.length - 1 : 0;
  st.proposal = k;
  seek(ps[k].t_s);
}

function acceptProposal() {
  const p = proposals()[st.proposal];
  if (!p) return;
  // A "looks done" proposal names the task it saw completed: the segment ending there gets it.
  if (st.pendingStart === null) markStart(p.t_s); else markEnd(p.t_s, p.instruction || "");
}

function dismissProposal() {
  const p = proposals()[st.proposal];
  if (p) { st.dismissed.add(`${st.rec}:${p.t_s}`); render(); }
}

function deleteSelected() {
  if (st.selected === null || !st.segments[st.selected]) return;
  const i = st.selected;
  st.selected = null;
  commit(() => st.segments.splice(i, 1));
}

// ---- time and playback ----

function seek(t) {
  const rec = current();
  if (!rec || rec.error) return;
  st.t = Math.min(Math.max(0, t), rec.duration_s);
  render();
}

let lastTick = null;
function tick(now) {
  if (!st.playing) { lastTick = null; return; }
  if (lastTick !== null) {
    st.t += ((now - lastTick) / 1000) * st.speed;
    if (st.t >= current().duration_s) { st.t = current().duration_s; st.playing = false; }
  }
  lastTick = now;
  render();
  requestAnimationFrame(tick);
}

function togglePlay() { st.playing = !st.playing; $("play").innerHTML = st.playing ? "&#10074;&#10074;" : "&#9654;"; if (st.playing) requestAnimationFrame(tick); }

// ---- drawing ----

const PAD = 40;
function xOf(t, w) { return PAD + ((w - 2 * PAD) * t) / Math.max(current().duration_s, 1e-9); }
function tOf(x, w) { return ((x - PAD) / (w - 2 * PAD)) * current().duration_s; }

function drawTimeline() {
  const cv = $("timeline"), g = cv.getContext("2d"), w = cv.width, h = cv.height;
  g.clearRect(0, 0, w, h);
  const rec = current();
  if (!rec || rec.error) return;
  const plotH = h - 70, gripTop = plotH + 10, gripH = 40;
  rec.proposals && proposals().forEach((p, k) => {
    const done = Boolean(p.instruction);
    g.strokeStyle = k === st.proposal ? (done ? "#1a8a3a" : "#e06d00") : (done ? "#8fd19e" : "#f3b37a");
    g.lineWidth = k === st.proposal ? 2 : 1;
    g.beginPath(); g.moveTo(xOf(p.t_s, w), 0); g.lineTo(xOf(p.t_s, w), h); g.stroke();
  });
  st.segments.forEach((s, i) => {
    if (s.bag !== rec.name) return;
    const [a, b] = [xOf(s.start, w), xOf(s.end, w)];
    g.fillStyle = i === st.selected ? "rgba(40,110,220,0.30)" : "rgba(40,110,220,0.14)";
    g.fillRect(a, 0, b - a, h);
    g.fillStyle = "#1d4f9c"; g.font = "12px sans-serif";
    g.fillText(`${i}`, a + 3, 12);
  });
  const sig = rec.signals;
  const colors = ["#1f77b4", "#ff7f0e", "#2ca02c", "#d62728", "#9467bd", "#8c564b", "#e377c2", "#7f7f7f", "#bcbd22"];
  sig.positions.forEach((q, j) => {
    if (sig.joint_names[j].includes("finger")) return;
    const lo = Math.min(...q), hi = Math.max(...q), span = Math.max(hi - lo, 1e-6);
    g.strokeStyle = colors[j % colors.length]; g.lineWidth = 1; g.beginPath();
    q.forEach((v, k) => { const x = xOf(sig.times_s[k], w), y = 8 + (plotH - 16) * (1 - (v - lo) / span); k ? g.lineTo(x, y) : g.moveTo(x, y); });
    g.stroke();
  });
  const gw = sig.gripper_width, glo = Math.min(...gw), ghi = Math.max(...gw), gspan = Math.max(ghi - glo, 1e-6);
  g.strokeStyle = "#000"; g.beginPath();
  gw.forEach((v, k) => { const x = xOf(sig.times_s[k], w), y = gripTop + gripH * (1 - (v - glo) / gspan); k ? g.lineTo(x, y) : g.moveTo(x, y); });
  g.stroke();
  g.fillStyle = "#555"; g.font = "11px sans-serif";
  g.fillText("joints", 2, 14); g.fillText("gripper", 2, gripTop + 12);
  if (st.pendingStart !== null) { g.strokeStyle = "#1a9c3a"; g.lineWidth = 2; g.beginPath(); g.moveTo(xOf(st.pendingStart, w), 0); g.lineTo(xOf(st.pendingStart, w), h); g.stroke(); }
  g.strokeStyle = "#d00"; g.lineWidth = 2; g.beginPath(); g.moveTo(xOf(st.t, w), 0); g.lineTo(xOf(st.t, w), h); g.stroke();
}

// ---- panels ----

let suggestTimer = null, typingTimer = null;
function renderSegments() {
  const body = $("segments").querySelector("tbody");
  body.innerHTML = "";
  const rec = current();
  st.segments.forEach((s, i) => {
    if (!rec || s.bag !== rec.name) return;
    const tr = document.createElement("tr");
    tr.className = i === st.selected ? "selected" : "";
    tr.dataset.index = i;
    const time = (key) => {
      const inp = document.createElement("input");
      inp.type = "number"; inp.step = "0.1"; inp.className = "time"; inp.value = s[key].toFixed(2);
      inp.addEventListener("change", () => commit(() => { st.segments[i][key] = round(parseFloat(inp.value)); }));
      const td = document.createElement("td"); td.appendChild(inp); return td;
    };
    const num = document.createElement("td"); num.textContent = i;
    const instr = document.createElement("input");
    instr.className = "instruction"; instr.value = s.instruction; instr.dataset.index = i;
    instr.setAttribute("list", `suggest${i}`); instr.placeholder = "what the arm did, as an instruction";
    const list = document.createElement("datalist"); list.id = `suggest${i}`;
    // Typing saves as it goes (one undo step per visit to the box), keeping the box and its focus.
    const flush = () => {
      clearTimeout(typingTimer);
      if (st.segments[i].instruction === instr.value) return;
      if (!st.editPushed) { st.undo.push(st.editBefore); if (st.undo.length > HISTORY) st.undo.shift(); st.redo = []; st.editPushed = true; }
      st.segments[i].instruction = instr.value;
      save(false);
    };
    instr.addEventListener("input", () => {
      clearTimeout(suggestTimer); suggestTimer = setTimeout(() => suggest(instr.value, list), 250);
      clearTimeout(typingTimer); typingTimer = setTimeout(flush, 400);
    });
    instr.addEventListener("change", flush);
    instr.addEventListener("blur", flush);
    instr.addEventListener("focus", () => { st.selected = i; st.editBefore = JSON.stringify(st.segments); st.editPushed = false; });
    const td = document.createElement("td"); td.append(instr, list);
    const del = document.createElement("button"); del.textContent = "delete";
    del.addEventListener("click", () => { st.selected = i; deleteSelected(); });
    const tdDel = document.createElement("td"); tdDel.appendChild(del);
    num.addEventListener("click", () => { st.selected = i; seek(s.start); });
    tr.append(num, time("start"), time("end"), td, tdDel);
    body.appendChild(tr);
  });
  const cur = proposals()[st.proposal];
  $("proposal").textContent = cur ? `proposal ${st.proposal + 1}/${proposals().length} at ${cur.t_s.toFixed(2)} s: ${cur.kind}${cur.instruction ? ` ("${cur.instruction}")` : ""}` : "";
  $("pending").textContent = st.pendingStart !== null ? `(start marked at ${st.pendingStart.toFixed(2)} s: press ] to end)` : "";
}

async function suggest(text, list) {
  if (!st.suggestions || !text.trim()) return;
  const r = await fetch("/api/suggest", { method: "POST", headers: { "content-type": "application/json" }, body: JSON.stringify({ text }) });
  if (!r.ok) return;
  list.innerHTML = "";
  for (const s of (await r.json()).suggestions) {
    const o = document.createElement("option"); o.value = s.instruction; o.label = `${s.source}, cos ${s.cosine.toFixed(2)}`; list.appendChild(o);
  }
}

function renderChecks() {
  const ul = $("checks");
  ul.innerHTML = "";
  if (!st.findings.length) { const li = document.createElement("li"); li.textContent = "no problems: dataset import will take this file"; ul.appendChild(li); }
  st.findings.forEach((f) => {
    const li = document.createElement("li");
    li.className = f.level;
    li.textContent = `segment ${f.segment}: ${f.message}`;
    li.addEventListener("click", () => {
      const s = st.segments[f.segment];
      const r = st.recordings.findIndex((x) => x.name === s.bag);
      if (r >= 0 && r !== st.rec) { st.rec = r; $("recording").value = r; buildFrames(); }
      st.selected = f.segment; seek(s.start);
    });
    ul.appendChild(li);
  });
}

function render() {
  $("time").textContent = `${st.t.toFixed(2)} s`;
  drawTimeline();
  showFrames();
  renderSegments();
  renderChecks();
}

// ---- input ----

function typing(e) { return e.target.tagName === "INPUT" || e.target.tagName === "SELECT"; }

document.addEventListener("keydown", (e) => {
  if ((e.ctrlKey || e.metaKey) && e.key.toLowerCase() === "z") { e.preventDefault(); e.shiftKey ? redo() : undo(); return; }
  if ((e.ctrlKey || e.metaKey) && e.key.toLowerCase() === "y") { e.preventDefault(); redo(); return; }
  if (e.key === "Escape") { st.pendingStart = null; document.activeElement.blur(); render(); return; }
  if (typing(e)) return;
  const frame = current() && current().cameras.length ? 1 / Math.max(1, current().cameras[0].frames / Math.max(current().duration_s, 1e-9)) : 0.1;
  const keys = {
    " ": togglePlay, "[": () => markStart(st.t), "]": () => markEnd(st.t), n: () => nextProposal(1), p: () => nextProposal(-1),
    Enter: acceptProposal, d: dismissProposal, Delete: deleteSelected, Backspace: deleteSelected,
    ArrowRight: () => seek(st.t + (e.shiftKey ? 1 : frame)), ArrowLeft: () => seek(st.t - (e.shiftKey ? 1 : frame)),
    Home: () => seek(0), End: () => seek(current().duration_s),
  };
  const f = keys[e.key];
  if (f) { e.preventDefault(); f(); }
});

const cv = $("timeline");
function canvasX(e) { const r = cv.getBoundingClientRect(); return ((e.clientX - r.left) / r.width) * cv.width; }
cv.addEventListener("mousedown", (e) => {
  const rec = current(); if (!rec || rec.error) return;
  const x = canvasX(e);
  const edge = st.segments.findIndex((s) => s.bag === rec.name && (Math.abs(xOf(s.start, cv.width) - x) < 6 || Math.abs(xOf(s.end, cv.width) - x) < 6));
  if (edge >= 0) {
    const s = st.segments[edge];
    st.drag = { index: edge, key: Math.abs(xOf(s.start, cv.width) - x) < 6 ? "start" : "end", before: JSON.stringify(st.segments) };
    st.selected = edge;
  } else {
    seek(tOf(x, cv.width));
  }
});
cv.addEventListener("mousemove", (e) => {
  if (!st.drag) return;
  st.segments[st.drag.index][st.drag.key] = round(Math.min(Math.max(0, tOf(canvasX(e), cv.width)), current().duration_s));
  render();
});
window.addEventListener("mouseup", () => {
  if (!st.drag) return;
  const d = st.drag; st.drag = null;
  const s = st.segments[d.index];
  if (s.start > s.end) [s.start, s.end] = [s.end, s.start];
  st.undo.push(d.before); st.redo = []; save();
});

$("recording").addEventListener("change", (e) => { st.rec = Number(e.target.value); st.t = 0; st.proposal = -1; st.pendingStart = null; st.frameWanted = {}; buildFrames(); render(); });
$("speed").addEventListener("change", (e) => { st.speed = Number(e.target.value); });
$("play").addEventListener("click", togglePlay);
$("undo").addEventListener("click", undo);
$("redo").addEventListener("click", redo);
load().catch((e) => showError(String(e)));
