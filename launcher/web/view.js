// The live view: draws the frames that /events sends (20 per second) on canvases. Every field
// is optional: what is missing is drawn as missing, never thrown over. `window.fleetView`
// holds what is on the page now, for scripts and tests.
"use strict";

const view = (window.fleetView = {
  connected: false, frames: 0, seq: 0, t: null, arms: 0, armsWithData: 0, error: null,
  errorPoints: 0, tracking: [], edges: 0, competitive: 0, dropped: 0, problems: {}, source: null,
});
const trails = []; // per robot: [[q1, q2], ...]
let errorPts = []; // [[t, e], ...]
let last = null;
const MAX = 4096;
const colors = ["#1565c0", "#2e7d32", "#6a1b9a", "#ef6c00", "#00838f", "#ad1457", "#5d4037", "#455a64"];
const color = (i) => colors[i % colors.length];
const $ = (id) => document.getElementById(id);
const num = (x) => typeof x === "number" && isFinite(x);
const fmt = (x, d = 3) => (num(x) ? x.toFixed(d) : "-");

function canvas(id) {
  const c = $(id);
  const r = window.devicePixelRatio || 1;
  const w = c.clientWidth || 420, h = c.clientHeight || 260;
  if (c.width !== Math.round(w * r)) { c.width = Math.round(w * r); c.height = Math.round(h * r); }
  const g = c.getContext("2d");
  g.setTransform(r, 0, 0, r, 0, 0);
  g.clearRect(0, 0, w, h);
  g.font = "12px system-ui, sans-serif";
  return { g, w, h, c };
}

function missing(g, w, h, text) {
  g.fillStyle = "#c62828";
  g.textAlign = "center";
  g.fillText(text, w / 2, h / 2);
  g.textAlign = "left";
}

function push(list, p) {
  list.push(p);
  if (list.length > MAX) list.splice(0, list.length - MAX);
}

function drawArms(f) {
  const { g, w, h, c } = canvas("arms");
  const arms = Array.isArray(f.arms) ? f.arms : [];
  c.dataset.count = String(arms.length);
  view.arms = arms.length;
  view.armsWithData = arms.filter((a) => Array.isArray(a.q)).length;
  if (arms.length === 0) return missing(g, w, h, "no robots yet (no sensor samples, no sim/state)");
  const step = w / arms.length;
  const L = Math.min(step * 0.42, h * 0.36);
  const by = h * 0.55;
  arms.forEach((a, k) => {
    const bx = step * (k + 0.5);
    g.fillStyle = "#999";
    g.fillRect(bx - 8, by, 16, 6);
    if (a.tracking) { g.strokeStyle = "#e0a100"; g.lineWidth = 3; g.beginPath(); g.arc(bx, by, 10, 0, 7); g.stroke(); }
    g.fillStyle = "#1d2330";
    g.textAlign = "center";
    g.fillText(String(a.id), bx, by + 20);
    const tags = [a.tracking && "tracks J", a.braked && "braked", a.lost && "lost", a.stale && a.q && "stale"].filter(Boolean);
    if (tags.length) { g.fillStyle = a.tracking && tags.length === 1 ? "#9a6d00" : "#c62828"; g.fillText(tags.join(", "), bx, by + 34); }
    g.textAlign = "left";
    if (!Array.isArray(a.q) || !num(a.q[0]) || !num(a.q[1])) {
      g.fillStyle = "#c62828"; g.textAlign = "center"; g.fillText("no data", bx, by - 12); g.textAlign = "left";
      return;
    }
    const [q1, q2] = a.q;
    const x1 = bx + L * Math.cos(q1), y1 = by - L * Math.sin(q1);
    const x2 = x1 + L * Math.cos(q1 + q2), y2 = y1 - L * Math.sin(q1 + q2);
    // A robot keeps its colour (the trajectories' and the graph's) while it tracks J(t):
    // tracking is the gold ring at its base and the label under it.
    g.strokeStyle = a.stale || a.lost ? "#aaa" : color(k);
    g.lineWidth = 5; g.lineCap = "round";
    g.setLineDash(a.stale ? [6, 5] : []);
    g.beginPath(); g.moveTo(bx, by); g.lineTo(x1, y1); g.lineTo(x2, y2); g.stroke();
    g.setLineDash([]);
    g.fillStyle = "#1d2330";
    for (const [x, y] of [[bx, by], [x1, y1]]) { g.beginPath(); g.arc(x, y, 3.5, 0, 7); g.fill(); }
    if (a.braked) { g.strokeStyle = "#c62828"; g.lineWidth = 2; g.beginPath(); g.arc(x2, y2, 7, 0, 7); g.stroke(); }
  });
}

function bounds(points) {
  let [x0, x1, y0, y1] = [Infinity, -Infinity, Infinity, -Infinity];
  for (const [x, y] of points) { x0 = Math.min(x0, x); x1 = Math.max(x1, x); y0 = Math.min(y0, y); y1 = Math.max(y1, y); }
  if (!isFinite(x0)) return null;
  const px = (x1 - x0) * 0.08 || 0.1, py = (y1 - y0) * 0.08 || 0.1;
  return [x0 - px, x1 + px, y0 - py, y1 + py];
}

// Round tick values over [lo, hi]: 1, 2 or 5 times a power of ten apart, about n of them.
function ticks(lo, hi, n) {
  const raw = (hi - lo) / Math.max(1, n);
  if (!(raw > 0) || !isFinite(raw)) return [];
  const p = Math.pow(10, Math.floor(Math.log10(raw)));
  const step = [1, 2, 5, 10].map((k) => k * p).find((s) => s >= raw);
  const out = [];
  for (let v = Math.ceil(lo / step) * step; v <= hi + step * 1e-9; v += step) out.push(Math.abs(v) < step * 1e-9 ? 0 : v);
  return out;
}

const ML = 46, MB = 34; // left and bottom margins of a chart, for its tick labels

// A chart's frame, its ticks with labels and the axis names; logy: y is log10 of the value.
function axes(g, w, h, b, xl, yl, logy) {
  const X = (x) => ML + ((x - b[0]) / (b[1] - b[0])) * (w - ML - 8);
  const Y = (y) => h - MB - ((y - b[2]) / (b[3] - b[2])) * (h - MB - 8);
  g.strokeStyle = "#d9dde5"; g.lineWidth = 1; g.strokeRect(ML, 8, w - ML - 8, h - MB - 8);
  g.fillStyle = "#6b7385"; g.strokeStyle = "#eef0f4";
  // As many decimals as the ticks' step needs (0, 0.5, 1; 0, 2, 4).
  const label = (vs) => {
    const step = vs.length > 1 ? vs[1] - vs[0] : 1;
    const d = Math.max(0, -Math.floor(Math.log10(step) + 1e-9));
    return (v) => v.toFixed(d);
  };
  g.textAlign = "center";
  const xs = ticks(b[0], b[1], Math.max(3, Math.floor((w - ML) / 70)));
  const xl_ = label(xs);
  for (const v of xs) {
    g.beginPath(); g.moveTo(X(v), 8); g.lineTo(X(v), h - MB); g.stroke();
    g.fillText(xl_(v), X(v), h - MB + 14);
  }
  g.fillText(xl, ML + (w - ML - 8) / 2, h - 4);
  g.textAlign = "right";
  const ys = logy ? Array.from({ length: b[3] - b[2] + 1 }, (_, i) => b[2] + i) : ticks(b[2], b[3], 4);
  const yl_ = label(ys);
  for (const v of ys) {
    g.beginPath(); g.moveTo(ML, Y(v)); g.lineTo(w - 8, Y(v)); g.stroke();
    g.fillText(logy ? "1e" + v : yl_(v), ML - 4, Y(v) + 4);
  }
  g.textAlign = "left";
  g.save(); g.translate(11, 8 + (h - MB - 8) / 2); g.rotate(-Math.PI / 2); g.textAlign = "center"; g.fillText(yl, 0, 0); g.restore();
  return { X, Y };
}

function drawTrajectories(f) {
  const { g, w, h } = canvas("traj");
  const all = trails.flat();
  const b = bounds(all);
  if (!b) return missing(g, w, h, "no trajectory yet");
  const { X, Y } = axes(g, w, h, b, "q1 (rad)", "q2 (rad)", false);
  trails.forEach((tr, k) => {
    if (!tr || tr.length === 0) return;
    g.strokeStyle = color(k); g.lineWidth = 1.5; g.beginPath();
    tr.forEach(([x, y], i) => (i ? g.lineTo(X(x), Y(y)) : g.moveTo(X(x), Y(y))));
    g.stroke();
    const [x, y] = tr[tr.length - 1];
    g.fillStyle = color(k); g.beginPath(); g.arc(X(x), Y(y), 3.5, 0, 7); g.fill();
    g.fillText(String(k + 1), X(x) + 5, Y(y) - 4);
  });
}

function drawError() {
  const { g, w, h } = canvas("err");
  const pts = errorPts.filter(([t, e]) => num(t) && num(e) && e > 0).map(([t, e]) => [t, Math.log10(e)]);
  view.errorPoints = pts.length;
  if (pts.length === 0) return missing(g, w, h, "no formation error yet (sim/progress)");
  const b = bounds(pts);
  b[0] = Math.max(0, b[0]);
  b[2] = Math.floor(b[2]); b[3] = Math.ceil(b[3]);
  if (b[3] === b[2]) b[3] += 1;
  b[2] = Math.min(b[2], -3); // the 1e-3 line in view
  const { X, Y } = axes(g, w, h, b, "t (s)", "error (rad)", true);
  g.strokeStyle = "#c62828"; g.lineWidth = 1.5; g.setLineDash([8, 5]);
  g.beginPath(); g.moveTo(ML, Y(-3)); g.lineTo(w - 8, Y(-3)); g.stroke(); g.setLineDash([]);
  g.fillStyle = "#c62828"; g.fillText("1e-3: in formation below", ML + 6, Y(-3) - 4);
  g.strokeStyle = "#1565c0"; g.lineWidth = 1.8; g.beginPath();
  pts.forEach(([x, y], i) => (i ? g.lineTo(X(x), Y(y)) : g.moveTo(X(x), Y(y))));
  g.stroke();
}

function drawGraph(f) {
  const { g, w, h } = canvas("graph");
  const n = num(f.robots) ? f.robots : 0;
  const edges = Array.isArray(f.edges) ? f.edges : [];
  view.edges = edges.length;
  view.competitive = edges.filter((e) => num(e.weight) && e.weight < 0).length;
  if (!f.graph_source) return missing(g, w, h, "no graph: neither the chaos proxy's state nor the scenario has told it");
  if (n === 0) return missing(g, w, h, "no robots");
  const cx = w / 2, cy = h / 2, r = Math.min(w, h) * 0.38;
  const at = (i) => [cx + r * Math.cos((2 * Math.PI * (i - 1)) / n - Math.PI / 2), cy + r * Math.sin((2 * Math.PI * (i - 1)) / n - Math.PI / 2)];
  const absent = new Set(Array.isArray(f.absent) ? f.absent : []);
  for (const e of edges) {
    if (!(e.from >= 1 && e.from <= n && e.to >= 1 && e.to <= n)) continue;
    const [x0, y0] = at(e.from), [x1, y1] = at(e.to);
    const a = Math.atan2(y1 - y0, x1 - x0);
    const ex = x1 - 13 * Math.cos(a), ey = y1 - 13 * Math.sin(a);
    g.strokeStyle = g.fillStyle = e.weight < 0 ? "#c62828" : "#1565c0";
    g.lineWidth = Math.min(4, 0.8 + Math.abs(e.weight));
    g.setLineDash(absent.has(e.from) ? [4, 4] : []);
    g.beginPath(); g.moveTo(x0, y0); g.lineTo(ex, ey); g.stroke();
    g.setLineDash([]);
    g.beginPath(); g.moveTo(ex, ey);
    g.lineTo(ex - 9 * Math.cos(a - 0.4), ey - 9 * Math.sin(a - 0.4));
    g.lineTo(ex - 9 * Math.cos(a + 0.4), ey - 9 * Math.sin(a + 0.4));
    g.fill();
  }
  g.fillStyle = "#6b7385";
  g.fillText("from " + f.graph_source, 6, h - 6);
  const tracking = new Set(view.tracking);
  for (let i = 1; i <= n; i++) {
    const [x, y] = at(i);
    g.fillStyle = absent.has(i) ? "#bbb" : tracking.has(i) ? "#e0a100" : "#fff";
    g.strokeStyle = "#1d2330"; g.lineWidth = 1.5;
    g.beginPath(); g.arc(x, y, 11, 0, 7); g.fill(); g.stroke();
    g.fillStyle = "#1d2330"; g.textAlign = "center"; g.fillText(String(i), x, y + 4); g.textAlign = "left";
  }
}

function esc(s) {
  return String(s).replace(/[&<>"]/g, (c) => ({ "&": "&amp;", "<": "&lt;", ">": "&gt;", '"': "&quot;" })[c]);
}

function drawLinks(f) {
  const links = Array.isArray(f.links) ? f.links.slice() : [];
  view.dropped = links.reduce((s, l) => s + (num(l.dropped) ? l.dropped : 0), 0);
  if (!(f.received && f.received.chaos_state)) {
    $("links").innerHTML = playback(f)
      ? '<p class="dim">not in the recording: it holds no answer of the chaos proxy\'s state (chaos/state)</p>'
      : '<p class="none">no data: the chaos proxy\'s state (chaos/state) has not answered</p>';
    return;
  }
  if (links.length === 0) { $("links").innerHTML = "<p>no link has carried a message yet</p>"; return; }
  links.sort((a, b) => b.dropped - a.dropped || a.to - b.to || a.from - b.from);
  const rows = links.slice(0, 14).map((l) => {
    const all = l.forwarded + l.dropped;
    const pct = all > 0 ? ((100 * l.dropped) / all).toFixed(1) : "-";
    return `<tr class="${l.dropped > 0 ? "hit" : ""}"><td>${l.from} &rarr; ${l.to}</td><td>${l.forwarded}</td><td>${l.dropped}</td><td>${pct}</td><td>${l.delayed}</td></tr>`;
  });
  $("links").innerHTML = `<table><tr><th>link</th><th>forwarded</th><th>dropped</th><th>drop %</th><th>delayed</th></tr>${rows.join("")}</table>` +
    (links.length > 14 ? `<p>${links.length - 14} more links; ${view.dropped} dropped in all</p>` : `<p>${view.dropped} dropped in all</p>`);
}

// Playing a recording (`fleet view --play`): a feed it does not hold is not a fault.
const playback = (f) => typeof f.source === "string" && f.source.startsWith("recording");

function drawFeeds(f) {
  const received = f.received || {}, ages = f.ages_s || {}, problems = f.problems || {};
  view.problems = problems;
  const feeds = ["sensor", "progress", "sim_state", "chaos_state", "tender"].map((k) => {
    const age = ages[k];
    const absent = !num(age);
    const cls = absent && playback(f) ? "dim" : absent || (age > 2 && !f.done) ? "none" : "";
    const newest = num(age) ? age.toFixed(1) + " s ago" : playback(f) ? "not recorded" : "never";
    return `<tr><td class="${cls}">${k}</td><td>${received[k] || 0}</td><td class="${cls}">${newest}</td></tr>`;
  });
  const probs = Object.entries(problems).map(([k, p]) => `<li class="none">${esc(k)}: ${p.count} refused (last: ${esc(p.last)})</li>`);
  $("feeds").innerHTML = `<table><tr><th>feed</th><th>samples</th><th>newest</th></tr>${feeds.join("")}</table>` +
    (probs.length ? `<p>refused samples:</p><ul>${probs.join("")}</ul>` : "<p>no refused samples</p>");
}

let dirty = false;
function draw() {
  if (!last || !dirty) return;
  dirty = false;
  const f = last;
  try { drawArms(f); } catch (e) { console.error(e); }
  try { drawTrajectories(f); } catch (e) { console.error(e); }
  try { drawError(); } catch (e) { console.error(e); }
  try { drawGraph(f); } catch (e) { console.error(e); }
  try { drawLinks(f); } catch (e) { console.error(e); }
  try { drawFeeds(f); } catch (e) { console.error(e); }
}

function onFrame(f) {
  if (!f || typeof f !== "object") return;
  if (num(f.t) && num(view.t) && f.t < view.t - 1) { trails.length = 0; errorPts = []; } // a new run
  last = f;
  dirty = true;
  view.frames += 1;
  view.seq = f.seq;
  view.t = num(f.t) ? f.t : null;
  view.source = f.source || null;
  view.tracking = Array.isArray(f.tracking) ? f.tracking.slice() : [];
  (Array.isArray(f.arms) ? f.arms : []).forEach((a, k) => {
    if (!Array.isArray(a.q) || !num(a.q[0]) || !num(a.q[1])) return;
    const tr = (trails[k] = trails[k] || []);
    const p = tr[tr.length - 1];
    if (!p || p[0] !== a.q[0] || p[1] !== a.q[1]) push(tr, [a.q[0], a.q[1]]);
  });
  if (Array.isArray(f.error) && num(f.error[0]) && num(f.error[1])) {
    const p = errorPts[errorPts.length - 1];
    if (!p || f.error[0] > p[0]) push(errorPts, [f.error[0], f.error[1]]);
    view.error = f.error[1];
  }
  $("source").textContent = f.source || "-";
  $("source").title = f.source || "";
  $("scenario").textContent = f.scenario || "-";
  $("mode").textContent = f.mode || "-";
  $("t").textContent = `${fmt(f.t, 2)} / ${num(f.horizon) ? f.horizon.toFixed(1) : "?"} s${f.done ? " (done)" : ""}`;
  $("error").textContent = Array.isArray(f.error) ? Number(f.error[1]).toExponential(3) + " rad" : "no data";
  $("tracking").textContent = view.tracking.length ? view.tracking.join(", ") : "none";
}

function onInit(h) {
  if (!h || typeof h !== "object") return;
  trails.length = 0;
  (Array.isArray(h.trails) ? h.trails : []).forEach((tr, k) => (trails[k] = Array.isArray(tr) ? tr.slice(-MAX) : []));
  errorPts = Array.isArray(h.error) ? h.error.slice(-MAX) : [];
}

function parse(e) {
  try { return JSON.parse(e.data); } catch (err) { console.error("bad event", err); return null; }
}

function connect() {
  const es = new EventSource("/events");
  es.addEventListener("init", (e) => onInit(parse(e)));
  es.addEventListener("frame", (e) => onFrame(parse(e)));
  es.onopen = () => { view.connected = true; $("status").textContent = "connected"; $("status").className = "ok"; };
  es.onerror = () => { view.connected = false; $("status").textContent = "disconnected: retrying"; $("status").className = "bad"; };
}

connect();
(function loop() { draw(); requestAnimationFrame(loop); })();
setInterval(draw, 250); // where animation frames are throttled (a hidden tab)
window.addEventListener("resize", () => { dirty = true; draw(); });
