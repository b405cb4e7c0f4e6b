// The swarm's live page: reads the coordinator's events (server-sent, from the first one on) and
// redraws the grid, the UAV table, the latency chart and the event log from them.
"use strict";

const SVG = "http://www.w3.org/2000/svg";
const S = {
  title: "", uavs: {}, grid: null, hot: [], links: [], slot: null, planSlot: null, slots: null, planner: "",
  completed: 0, failed: 0, total: 0, points: [], sessions: [], log: [], ended: false, summary: null,
};

function uav(u) {
  u = String(u);
  if (!S.uavs[u]) S.uavs[u] = { device: "-", state: "-", detail: "", jobs: 0, layersRun: 0, sent: 0, recv: 0,
    held: [], weight: null, budget: null, cell: null, from: null };
  return S.uavs[u];
}

function note(t, text, cls) {  // cls: "bad" (failures, rejections) or "muted" (progress)
  S.log.push({ t, text, cls: cls || "" });
}

const APPLY = {
  start(e) {
    S.title = e.title; S.total = e.requests;
    e.devices.forEach((d, u) => { uav(u).device = d; });
  },
  phase(e) { S.phase = e.text; if (/: (.*(refus|reject|ignored|error))/i.test(e.text)) note(e.t, e.text, "bad"); },
  worker(e) {
    const d = uav(e.uav);
    d.state = e.state; d.detail = e.detail;
    if (e.state === "gone" || e.state === "refused") note(e.t, `UAV ${e.uav} ${e.state}: ${e.detail}`, "bad");
    else if (e.state === "joining") note(e.t, `UAV ${e.uav} joining: ${e.detail}`);
  },
  slot(e) { S.slot = e.slot; S.slots = e.slots; },
  planned(e) {
    S.grid = e.grid; S.hot = e.hot; S.links = e.links; S.planner = e.planner || S.planner;
    S.slot = e.slot; S.planSlot = e.slot;
    Object.values(S.uavs).forEach((d) => {  // a UAV out of the roster keeps its last cell and holds nothing
      Object.assign(d, { inPlan: false, from: d.cell, held: [], weight: null });
    });
    for (const [u, p] of Object.entries(e.uavs)) {
      Object.assign(uav(u), { device: p.device, from: p.from, cell: p.cell, held: p.layers,
        weight: p.weight_bytes, budget: p.budget_bytes, inPlan: true });
    }
    if (e.violations.length) note(e.t, `slot ${e.slot + 1}: plan breaks ${e.violations.join("; ")}`, "bad");
  },
  request(e) {
    if (e.status === "completed") {
      S.completed += 1;
      S.points.push({ id: e.id, measured: e.measured_s, predicted: e.predicted_s });
      for (const [u, v] of Object.entries(e.uavs)) {
        const d = uav(u);
        d.jobs += v[0]; d.layersRun += v[1]; d.sent += v[2]; d.recv += v[3];
      }
    } else {
      S.failed += 1;
      note(e.t, `request ${e.id} (slot ${e.slot + 1}) failed: ${e.reason}`, "bad");
    }
  },
  begin(e) {
    S.planner = e.planner + (e.repeat ? ` (repeat ${e.repeat + 1})` : "");
    S.sessions.push({ at: S.points.length, label: S.planner });
    note(e.t, `session: ${S.planner}`, "muted");
  },
  total(e) { S.total = e.requests; },
  grow(e) { S.total += e.requests; },
  end(e) {
    S.ended = true; S.summary = e.summary;
    const rej = Object.entries(e.summary.rejected || {});
    if (rej.length) note(e.t, `samples rejected: ${rej.map(([k, v]) => `${k} ${v}`).join(", ")}`, "bad");
    note(e.t, "run finished", "muted");
  },
};

function el(tag, attrs, parent, text) {
  const n = document.createElementNS(SVG, tag);
  for (const [k, v] of Object.entries(attrs || {})) n.setAttribute(k, v);
  if (text !== undefined) n.textContent = text;
  if (parent) parent.appendChild(n);
  return n;
}

function bytes(n) {
  if (n === null || n === undefined) return "-";
  const u = ["B", "KiB", "MiB", "GiB"];
  let i = 0;
  while (n >= 1024 && i < u.length - 1) { n /= 1024; i += 1; }
  return `${i ? n.toFixed(1) : n} ${u[i]}`;
}

function rate(bps) {
  const u = ["b/s", "kb/s", "Mb/s", "Gb/s"];
  let i = 0;
  while (bps >= 1000 && i < u.length - 1) { bps /= 1000; i += 1; }
  return `${bps.toPrecision(3)} ${u[i]}`;
}

function drawGrid() {
  const svg = document.getElementById("grid");
  svg.replaceChildren();
  if (!S.grid) return;
  svg.dataset.slot = S.planSlot;  // the slot whose plan is drawn
  const { rows, cols, cell_m } = S.grid;
  const px = 80, R = 14, W = cols * px, H = rows * px;
  svg.setAttribute("viewBox", `-4 -4 ${W + 8} ${H + 8}`);
  svg.style.aspectRatio = `${W + 8} / ${H + 8}`;
  document.getElementById("grid-note").textContent = `${rows}x${cols} cells of ${cell_m} m`;
  const centre = (c) => [(c % cols + 0.5) * px, (Math.floor(c / cols) + 0.5) * px];
  const defs = el("defs", {}, svg);
  for (const [id, cls, orient] of [["arrow-trail", "trail", "auto"], ["arrow-link", "link", "auto"],
    ["arrow-link-start", "link", "auto-start-reverse"]]) {
    const m = el("marker", { id, viewBox: "0 0 10 10", refX: 9, refY: 5, markerWidth: 9, markerHeight: 9,
      markerUnits: "userSpaceOnUse", orient }, defs);
    el("path", { d: "M0,0 L10,5 L0,10 z", class: `${cls}-head`, fill: `var(--${cls})` }, m);
  }
  const hot = new Set(S.hot);
  for (let c = 0; c < rows * cols; c += 1) {
    const [x, y] = centre(c);
    el("rect", { x: x - px / 2, y: y - px / 2, width: px, height: px, class: hot.has(c) ? "cell hot" : "cell",
      "data-cell": c }, svg);
    el("text", { x: x - px / 2 + 3, y: y - px / 2 + 11, class: "cellno" }, svg, c);
  }
  const shorten = (a, b, r) => {  // the segment a->b, cut by r at both ends (outside the markers)
    const dx = b[0] - a[0], dy = b[1] - a[1], d = Math.hypot(dx, dy) || 1;
    return [[a[0] + dx * r / d, a[1] + dy * r / d], [b[0] - dx * r / d, b[1] - dy * r / d], dx / d, dy / d];
  };
  for (const [u, d] of Object.entries(S.uavs)) {
    if (d.cell === null || d.from === null || d.from === d.cell) continue;
    const [a, b] = shorten(centre(d.from), centre(d.cell), R + 2);
    el("circle", { cx: centre(d.from)[0], cy: centre(d.from)[1], r: R - 4, class: "ghost", "data-uav": u }, svg);
    el("line", { x1: a[0], y1: a[1], x2: b[0], y2: b[1], class: "trail", "data-uav": u, "data-from": d.from,
      "data-to": d.cell, "marker-end": "url(#arrow-trail)" }, svg);
  }
  const pairs = new Map();  // one line per pair of UAVs, an arrowhead for each direction used
  for (const l of S.links) {
    const key = [Math.min(l.from, l.to), Math.max(l.from, l.to)].join("-");
    if (!pairs.has(key)) pairs.set(key, []);
    pairs.get(key).push(l);
  }
  for (const links of pairs.values()) {
    const [lo, hi] = [Math.min(links[0].from, links[0].to), Math.max(links[0].from, links[0].to)];
    const p = S.uavs[lo], q = S.uavs[hi];
    if (!p || !q || p.cell === null || q.cell === null) continue;
    const [a, b, ux, uy] = shorten(centre(p.cell), centre(q.cell), R + 3);
    const fwd = links.find((l) => l.from === lo), back = links.find((l) => l.from === hi);
    // a bend to one side keeps the line clear of a UAV sitting between the two; the label on the curve
    const bend = 0.2 * Math.hypot(b[0] - a[0], b[1] - a[1]);
    const mid = [(a[0] + b[0]) / 2, (a[1] + b[1]) / 2];
    const side = (mid[0] - W / 2) * -uy + (mid[1] - H / 2) * ux > 0 ? -1 : 1;  // bend towards the middle
    const cx = mid[0] - side * uy * bend * 2, cy = mid[1] + side * ux * bend * 2;
    const attrs = { d: `M${a[0]},${a[1]} Q${cx},${cy} ${b[0]},${b[1]}`, class: "link", "data-uavs": `${lo},${hi}` };
    if (fwd) Object.assign(attrs, { "marker-end": "url(#arrow-link)", "data-rate-fwd": fwd.rate_bps });
    if (back) Object.assign(attrs, { "marker-start": "url(#arrow-link-start)", "data-rate-back": back.rate_bps });
    el("path", attrs, svg);
    const same = fwd && back && Math.abs(fwd.rate_bps - back.rate_bps) <= 1e-3 * fwd.rate_bps;
    const text = same || !(fwd && back) ? rate((fwd || back).rate_bps)
      : `${lo}\u2192${hi} ${rate(fwd.rate_bps)}, ${hi}\u2192${lo} ${rate(back.rate_bps)}`;
    const ox = -side * uy, oy = side * ux;  // the label beside the curve's middle, on its outer side
    const label = el("text", { x: mid[0] / 2 + cx / 2 + ox * 5, y: mid[1] / 2 + cy / 2 + oy * 8 + 4,
      class: "linklabel", "text-anchor": ox > 0.5 ? "start" : ox < -0.5 ? "end" : "middle" }, svg, text);
    el("title", {}, label, links.map((l) => `UAV ${l.from} -> ${l.to}: ${rate(l.rate_bps)}, ${l.transfers} ` +
      `transfer(s), ${bytes(l.bytes)} planned this slot`).join("\n"));
  }
  for (const [u, d] of Object.entries(S.uavs)) {
    if (d.cell === null) continue;
    const [x, y] = centre(d.cell);
    const g = el("g", { class: d.inPlan ? "uav" : "uav gone", "data-uav": u, "data-cell": d.cell }, svg);
    el("circle", { cx: x, cy: y, r: R }, g);
    el("text", { x, y }, g, u);
    el("title", {}, g, `UAV ${u} (${d.device}) in cell ${d.cell}` + (d.from !== d.cell ? `, from ${d.from}` : ""));
  }
}

function drawChart() {
  const svg = document.getElementById("chart");
  svg.replaceChildren();
  const W = 640, H = 240, L = 48, R = 10, T = 10, B = 26;
  svg.setAttribute("viewBox", `0 0 ${W} ${H}`);
  svg.dataset.points = S.points.length;
  const pts = S.points;
  const top = Math.max(1e-6, ...pts.map((p) => Math.max(p.measured || 0, p.predicted || 0)));
  const mag = 10 ** Math.floor(Math.log10(top / 4));
  const step = mag * ([1, 2, 5, 10].find((m) => top / (mag * m) <= 5));
  const ymax = step * Math.ceil(top / step);
  const n = Math.max(pts.length, 2);
  const X = (i) => L + (W - L - R) * (n === 1 ? 0.5 : i / (n - 1));
  const Y = (s) => T + (H - T - B) * (1 - s / ymax);
  for (let k = 0; k * step <= ymax * (1 + 1e-9); k += 1) {
    const v = k * step;
    el("line", { x1: L, x2: W - R, y1: Y(v), y2: Y(v), class: "gridline" }, svg);
    el("text", { x: L - 4, y: Y(v) + 3, class: "tick", "text-anchor": "end" }, svg, +(v * 1e3).toPrecision(3));
  }
  el("line", { x1: L, x2: L, y1: T, y2: H - B, class: "axis" }, svg);
  el("line", { x1: L, x2: W - R, y1: H - B, y2: H - B, class: "axis" }, svg);
  el("text", { x: (L + W) / 2, y: H - 6, class: "tick", "text-anchor": "middle" }, svg,
    `completed requests, in order (${pts.length})`);
  for (const s of S.sessions) {
    if (!s.at) continue;
    el("line", { x1: X(s.at - 0.5), x2: X(s.at - 0.5), y1: T, y2: H - B, class: "session" }, svg);
  }
  for (const key of ["predicted", "measured"]) {
    const ok = pts.map((p, i) => [i, p[key]]).filter(([, v]) => v !== null && v !== undefined);
    el("polyline", { points: ok.map(([i, v]) => `${X(i)},${Y(v)}`).join(" "), class: `series ${key}` }, svg);
    if (pts.length <= 400) {
      for (const [i, v] of ok) {
        const c = el("circle", { cx: X(i), cy: Y(v), r: 3, class: key, "data-request": pts[i].id }, svg);
        el("title", {}, c, `request ${pts[i].id}: ${key} ${(v * 1e3).toFixed(3)} ms`);
      }
    }
  }
}

function drawTable() {
  const body = document.querySelector("#uavs tbody");
  body.replaceChildren();
  for (const [u, d] of Object.entries(S.uavs)) {
    const tr = document.createElement("tr");
    tr.dataset.uav = u;
    const cells = [u, d.device, d.state + (d.detail ? ` (${d.detail})` : ""), d.cell ?? "-", d.jobs,
      d.held.length ? d.held.join(",") : "-", bytes(d.sent), bytes(d.recv),
      `${bytes(d.weight)} / ${bytes(d.budget)}`];
    cells.forEach((v, i) => {
      const td = document.createElement("td");
      td.textContent = v;
      if (i === 2) { td.className = `state-${d.state}`; td.title = d.detail; td.textContent = d.state; }
      tr.appendChild(td);
    });
    body.appendChild(tr);
  }
}

function drawText() {
  const set = (id, v) => { document.getElementById(id).textContent = v; };
  set("title", S.title || "splitinfer swarm");
  set("slot", S.slot === null ? "-" : `${S.slot + 1}/${S.slots ?? "?"}`);
  set("planner", S.planner || "-");
  set("completed", S.completed);
  set("failed", S.failed);
  set("total", S.total);
  set("phase", S.phase || "");
  const log = document.getElementById("log");
  while (log.children.length < S.log.length) {  // newest first
    const e = S.log[log.children.length];
    const li = document.createElement("li");
    li.className = e.cls;
    const t = document.createElement("span");
    t.className = "t";
    t.textContent = `${e.t.toFixed(1)} s`;
    li.append(t, e.text);
    log.prepend(li);
  }
  const s = S.summary;
  if (s) {
    const ms = (v) => (v === null || v === undefined ? "-" : `${(v * 1e3).toFixed(2)} ms`);
    set("summary", `Run finished: ${s.completed ?? S.completed} completed, ${s.failed ?? S.failed} failed` +
      ` of ${s.requests ?? S.total}` + (s.measured_p50_s === undefined ? "." : `; latency p50` +
      ` ${ms(s.measured_p50_s)} (${s.clock}), predicted ${ms(s.predicted_p50_s)}; frames rejected` +
      ` ${s.rejected_frames ?? 0}.`));
  }
}

let pending = false;
function render() {
  pending = false;
  drawGrid(); drawTable(); drawChart(); drawText();
  document.body.dataset.ended = S.ended;
}

function schedule() {
  if (!pending) { pending = true; requestAnimationFrame(render); }
}

function connect() {
  const conn = document.getElementById("conn");
  const es = new EventSource("/events");
  es.onopen = () => { conn.textContent = S.ended ? "run finished" : "live"; conn.className = "conn live"; };
  es.onmessage = (m) => {
    const e = JSON.parse(m.data);
    (APPLY[e.type] || (() => {}))(e);
    document.body.dataset.events = Number(m.lastEventId) + 1;
    if (S.ended) { conn.textContent = "run finished"; conn.className = "conn ended"; }
    schedule();
  };
  es.onerror = () => {
    conn.textContent = S.ended ? "run finished (server closed)" : "connection lost, retrying";
    conn.className = S.ended ? "conn ended" : "conn lost";
  };
}

window.dashboardState = S;
render();
connect();
