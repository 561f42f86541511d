// snakectl dashboard: draws the fleet from /api/state (once, on load) and then from each
// `state` event of /events. Every value carries its age at the server; the page adds the
// time since it arrived, so a value goes grey (stale) once it is older than its bound,
// even if the server stops sending. Network strings go in as text, never as markup.
"use strict";

let snap = null;
let receivedAt = 0;
let linkUp = false;
const LINK_STALE_S = 3;
const $ = (id) => document.getElementById(id);
const sinceArrival = () => (Date.now() - receivedAt) / 1000;
const aged = (a) => (a == null ? null : a + sinceArrival());
const num = (v, d = 0) => (v == null ? "–" : Number(v).toLocaleString("en-US", { maximumFractionDigits: d, minimumFractionDigits: d }));
const secs = (a) => (a == null ? "–" : a < 10 ? a.toFixed(1) + " s" : Math.round(a) + " s");

function setVal(id, value, text, stale) {
  const e = $(id);
  e.dataset.value = value == null ? "" : String(value);
  e.dataset.stale = String(stale);
  e.textContent = text;
  e.classList.toggle("stale", stale);
}

function learnerState(l) {
  if (l.status !== "live") return l.status;
  const a = aged(l.age_s);
  return a != null && a > l.stale_after_s ? "stale" : "live";
}

function banner(l, status) {
  const b = $("banner");
  let text = "";
  if (status === "gone") text = "Learner gone: its liveliness token is gone. The numbers below are its last ones (" + secs(aged(l.age_s)) + " old), not live.";
  else if (status === "absent") text = "No learner in fleet " + snap.fleet + ": nothing is learning.";
  else if (status === "stale") text = "Learner stale: no stats for " + secs(aged(l.age_s)) + " (bound " + secs(l.stale_after_s) + "). The numbers below are not live.";
  if (sinceArrival() > LINK_STALE_S) text = "Dashboard server unreachable: nothing new for " + secs(sinceArrival()) + ". Everything below is old. " + text;
  b.hidden = text === "";
  b.textContent = text;
  b.className = status === "stale" ? "warn" : "";
}

function renderHeadline(l, status) {
  const stale = status !== "live" || sinceArrival() > LINK_STALE_S;
  const s = l.stats;
  const v = (f) => (s ? f(s) : null);
  setVal("policy-version", v((s) => s.policy_version), num(v((s) => s.policy_version)), stale);
  setVal("known-fraction", v((s) => s.known_fraction), s ? (100 * s.known_fraction).toFixed(1) + " %" : "–", stale);
  setVal("n-types", v((s) => s.n_types), num(v((s) => s.n_types)), stale);
  setVal("sim-transitions", v((s) => s.sim_transitions), num(v((s) => s.sim_transitions)), stale);
  setVal("real-transitions", v((s) => s.real_transitions), num(v((s) => s.real_transitions)), stale);
  setVal("ingest-rate", l.ingest_per_s, num(l.ingest_per_s), stale);
  const p = snap.policy;
  $("policy-age").textContent = p ? "v" + p.version + " arrived " + secs(aged(p.age_s)) + " ago · learner stats " + secs(aged(l.age_s)) + " old" : "no policy yet";
  const linkStale = sinceArrival() > LINK_STALE_S;
  setVal("worker-count", snap.sim_workers, String(snap.sim_workers), linkStale);
  setVal("robot-count", snap.robots, String(snap.robots), linkStale);
}

function renderNodes() {
  const body = $("nodes").tBodies[0];
  body.replaceChildren();
  for (const n of snap.nodes) {
    const tr = document.createElement("tr");
    const a = aged(n.stats_age_s);
    const stale = n.stale || a == null || a > n.stale_after_s || sinceArrival() > LINK_STALE_S;
    tr.className = "node" + (stale ? " stale" : "");
    tr.dataset.role = n.role;
    tr.dataset.id = n.id;
    tr.dataset.stale = String(stale);
    const cells = [n.role, n.id, num(n.rate), num(n.policy_version), n.policy_lag == null ? "–" : n.policy_lag.toFixed(2),
      num(n.drops), num(n.rejects), num(n.errors), n.safety || "–", secs(a)];
    for (const c of cells) {
      const td = document.createElement("td");
      td.textContent = c;
      tr.appendChild(td);
    }
    body.appendChild(tr);
  }
}

// Three stacked panels over samples (sim + real): return (sim, real), known fraction, types.
function renderCurve(stale) {
  const pts = snap.curve;
  const W = 560, H = 330, L = 48, R = 10, ph = 92, gap = 18;
  const x = (p) => p.sim_samples + p.real_samples;
  const xmin = pts.length ? Math.min(...pts.map(x)) : 0;
  const xmax = Math.max(xmin + 1, ...pts.map(x));
  const rets = pts.flatMap((p) => [p.sim_return, p.real_return]).filter((r) => r != null);
  const lo = Math.min(0, ...rets), hi = Math.max(0, ...rets);
  const pad = Math.max((hi - lo) * 0.05, 1e-3);
  const tmax = Math.max(1, ...pts.map((p) => p.n_types)) + 1;
  const panels = [
    { label: "return", y0: lo - pad, y1: hi + pad, series: [["sim", "#1f5fbf", (p) => p.sim_return], ["real", "#c0392b", (p) => p.real_return]] },
    { label: "known", y0: 0, y1: 1, series: [["known", "#222", (p) => p.known_fraction]] },
    { label: "types", y0: 0, y1: tmax, series: [["types", "#7b3fa0", (p) => p.n_types]] },
  ];
  let svg = '<svg xmlns="http://www.w3.org/2000/svg" viewBox="0 0 ' + W + " " + H + '">';
  panels.forEach((pan, i) => {
    const top = 6 + i * (ph + gap), bot = top + ph;
    const sx = (v) => L + (W - L - R) * ((v - xmin) / (xmax - xmin));
    const sy = (v) => bot - ph * ((v - pan.y0) / (pan.y1 - pan.y0 || 1));
    svg += '<line class="axis" x1="' + L + '" y1="' + bot + '" x2="' + (W - R) + '" y2="' + bot + '"/>';
    svg += '<line class="axis" x1="' + L + '" y1="' + top + '" x2="' + L + '" y2="' + bot + '"/>';
    svg += '<text x="' + (L + 6) + '" y="' + (top + 10) + '" style="font-weight:600">' + pan.label + "</text>";
    svg += '<text x="' + (L - 4) + '" y="' + (top + 10) + '" text-anchor="end">' + +pan.y1.toFixed(2) + "</text>";
    svg += '<text x="' + (L - 4) + '" y="' + bot + '" text-anchor="end">' + +pan.y0.toFixed(2) + "</text>";
    pan.series.forEach(([name, color, f], k) => {
      const line = pts.filter((p) => f(p) != null).map((p) => sx(x(p)).toFixed(1) + "," + sy(f(p)).toFixed(1)).join(" ");
      if (line) svg += '<polyline data-series="' + name + '" fill="none" stroke="' + (stale ? "#aab" : color) + '" stroke-width="1.6" points="' + line + '"/>';
      svg += '<text x="' + (W - R - 40 * (k + 1)) + '" y="' + (top + 10) + '" style="fill:' + color + '">' + name + "</text>";
    });
  });
  svg += '<text x="' + (W - R) + '" y="' + (H - 2) + '" text-anchor="end">samples (sim + real): ' + num(xmin) + " to " + num(xmax) + "</text></svg>";
  const c = $("curve");
  c.innerHTML = svg;
  c.dataset.points = String(pts.length);
  c.classList.toggle("stale", stale);
}

function renderMap(stale) {
  const m = snap.map, img = $("map-img"), box = $("map");
  if (!m) {
    $("map-panel").hidden = true;
    return;
  }
  $("map-panel").hidden = false;
  box.classList.toggle("stale", stale);
  box.dataset.version = m.version == null ? "" : String(m.version);
  if (m.svg && img.dataset.svg !== m.svg) {
    img.src = "data:image/svg+xml;charset=utf-8," + encodeURIComponent(m.svg);
    img.dataset.svg = m.svg;
  }
  img.hidden = !m.svg;
  const score = $("map-score");
  score.dataset.matched = m.matched == null ? "" : String(m.matched);
  score.dataset.ari = m.ari == null ? "" : String(m.ari);
  score.textContent = m.matched == null ? (m.error || "no cell has a known type yet")
    : "policy v" + m.version + ": " + m.known_cells + "/" + m.cells + " cells known, " + (100 * m.matched).toFixed(1) + " % agree with the terrain (best type matching), ARI " + m.ari.toFixed(3) + (stale ? " (stale)" : "");
  $("map-note").textContent = m.error && m.svg == null ? m.error : "";
  const list = $("poses");
  list.replaceChildren();
  for (const p of snap.poses) {
    const li = document.createElement("li");
    const a = aged(p.age_s);
    const old = a > p.stale_after_s;
    li.dataset.robot = p.robot;
    li.dataset.x = String(p.x);
    li.dataset.y = String(p.y);
    li.dataset.stale = String(old);
    li.className = old ? "stale" : "";
    li.textContent = p.robot + ": x " + p.x.toFixed(2) + " m, y " + p.y.toFixed(2) + " m, heading " + (p.theta * 180 / Math.PI).toFixed(0) + "°, " + secs(a) + " old (" + p.source + ")" + (old ? ", not drawn" : "");
    list.appendChild(li);
  }
}

function render() {
  if (!snap) return;
  const l = snap.learner;
  const status = learnerState(l);
  document.body.dataset.loaded = "1";
  document.body.dataset.learner = status;
  $("fleet").textContent = "fleet " + snap.fleet;
  setVal("learner-status", status, "learner " + status, false);
  const link = sinceArrival() > LINK_STALE_S ? "lost" : linkUp ? "live" : "stale";
  setVal("link", link, "updates " + (linkUp ? "live" : link === "lost" ? "lost" : "connecting"), false);
  banner(l, status);
  renderHeadline(l, status);
  renderNodes();
  const stale = status !== "live" || sinceArrival() > LINK_STALE_S;
  renderCurve(stale);
  renderMap(stale);
  const b = snap.bad_inputs;
  $("bad-inputs").textContent = b.stats + " stats, " + b.policies + " policies, " + b.poses + " poses";
}

function take(s, via) {
  snap = s;
  receivedAt = Date.now();
  document.body.dataset.via = via;
  render();
}

function subscribe() {
  const es = new EventSource("/events");
  es.addEventListener("state", (ev) => {
    linkUp = true;
    take(JSON.parse(ev.data), "events");
  });
  es.onerror = () => {
    linkUp = false;
    render();
  };
}

// Synchronous on purpose: the first render happens before the load event, so a page that
// is just loaded (or a headless browser dumping it at load) already shows the fleet.
function load() {
  const r = new XMLHttpRequest();
  r.open("GET", "/api/state", false);
  r.send();
  if (r.status !== 200) throw new Error("/api/state answered " + r.status);
  take(JSON.parse(r.responseText), "state");
}

setInterval(render, 500);
try {
  load();
} catch (e) {
  const b = $("banner");
  b.hidden = false;
  b.textContent = "Cannot load the dashboard's state: " + e;
}
subscribe();
