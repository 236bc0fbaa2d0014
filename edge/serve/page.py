"""The one page: a surveyor's view of a recording and a helper's view of the wearer.

Plain HTML with its style and script inline (nothing else to fetch).  Every
value shown sits in an element with ``data-field="section.name"`` (a path
into ``/api/state``, :mod:`edge.serve.schema`); the script fills them from the
server-sent ``state`` events, so the fields the page expects are readable
from the page itself (the browser tests compare them with the schema).
Large type and high contrast for a phone held in one hand; buttons send
``POST`` with the token.
"""

from __future__ import annotations

PAGE = """<!doctype html>
<html lang="en">
<head>
<meta charset="utf-8">
<meta name="viewport" content="width=device-width, initial-scale=1">
<meta name="referrer" content="no-referrer">
<title>edge</title>
<style>
  :root { color-scheme: dark; --fg: #f4f4f4; --dim: #a8a8a8; --bg: #111; --card: #1d1d1d; --hi: #ffd23f; --bad: #ff6b6b; }
  * { box-sizing: border-box; }
  [hidden] { display: none !important; }
  body { margin: 0; font: 18px/1.35 system-ui, sans-serif; background: var(--bg); color: var(--fg); }
  header { padding: 10px 14px; display: flex; justify-content: space-between; align-items: baseline; }
  header h1 { font-size: 20px; margin: 0; }
  #link { font-size: 14px; color: var(--dim); }
  #link.down { color: var(--bad); }
  main { display: grid; gap: 12px; padding: 0 12px 16px; grid-template-columns: minmax(0, 1fr); }
  @media (min-width: 900px) {
    main { max-width: 1200px; margin: 0 auto; }
    section { display: grid; grid-template-columns: minmax(0, 1.2fr) minmax(0, 1fr); gap: 0 24px; align-content: start; }
    section > * { grid-column: 2; }
    section > h2 { grid-column: 1 / -1; }
    #thumb, .strip, .ends { grid-column: 1; }
    #thumb { grid-row: 2 / span 6; }
    .strip { grid-row: 2; align-self: center; }
    .ends { grid-row: 3; }
    #wearer .big { grid-row: 2; }
  }
  section { background: var(--card); border-radius: 10px; padding: 12px 14px; }
  section h2 { font-size: 16px; margin: 0 0 8px; color: var(--dim); text-transform: uppercase; letter-spacing: .05em; }
  dl { display: grid; grid-template-columns: auto 1fr; gap: 4px 12px; margin: 0; }
  dt { color: var(--dim); }
  dd { margin: 0; font-variant-numeric: tabular-nums; font-weight: 600; }
  .big { font-size: 30px; font-weight: 700; margin: 4px 0 10px; overflow-wrap: anywhere; }
  .name { font-size: 16px; color: var(--dim); overflow-wrap: anywhere; margin: -6px 0 10px; }
  dd { overflow-wrap: anywhere; }
  #thumb { width: 100%; aspect-ratio: 16 / 9; object-fit: cover; background: #000; border-radius: 6px; display: block; }
  .buttons { display: flex; gap: 10px; margin-top: 12px; }
  button { flex: 1; font: inherit; font-weight: 700; padding: 14px 0; border-radius: 8px; border: 0; color: #111; background: var(--hi); }
  button#stop { background: var(--bad); }
  button:disabled { opacity: .4; }
  .strip { position: relative; height: 34px; margin: 10px 0 4px; background: #333; border-radius: 17px; }
  .strip .marker { position: absolute; top: 3px; width: 28px; height: 28px; margin-left: -14px; border-radius: 50%; background: var(--hi); left: 0%; }
  .ends { display: flex; justify-content: space-between; font-size: 14px; color: var(--dim); }
  .faults.on { color: var(--bad); }
  #result { min-height: 1.4em; color: var(--dim); font-size: 15px; }
</style>
</head>
<body data-uses="mode version thumbnail">
<header><h1>edge <span data-field="mode"></span></h1><span id="link">connecting</span></header>
<main>
<section id="surveyor">
  <h2>Recording</h2>
  <img id="thumb" alt="camera">
  <p class="big" data-field="surveyor.state">starting</p>
  <p class="name" data-field="surveyor.pass_name"></p>
  <dl>
    <dt>time</dt><dd data-field="surveyor.elapsed_s" data-format="clock">-</dd>
    <dt>frames</dt><dd data-field="surveyor.frames">-</dd>
    <dt>fps</dt><dd data-field="surveyor.fps" data-format="1">-</dd>
    <dt>drops</dt><dd data-field="surveyor.drops">-</dd>
    <dt>wheel</dt><dd><span data-field="surveyor.distance_m" data-format="2">-</span> m</dd>
    <dt>speed</dt><dd><span data-field="surveyor.speed_mps" data-format="2">-</span> m/s</dd>
    <dt>clock</dt><dd data-field="surveyor.ntp">-</dd>
    <dt>disk</dt><dd data-field="surveyor.disk_free_bytes" data-format="gb">-</dd>
    <dt>marks</dt><dd data-field="surveyor.marks">0</dd>
    <dt>passes</dt><dd data-field="surveyor.passes">0</dd>
    <dt>warnings</dt><dd class="faults" data-field="surveyor.warnings" data-format="list"></dd>
  </dl>
  <div class="buttons">
    <button id="start" data-action="start">Start</button>
    <button id="mark" data-action="mark">Mark</button>
    <button id="stop" data-action="stop">Stop</button>
  </div>
  <p id="result"></p>
</section>
<section id="wearer">
  <h2>Wearer</h2>
  <p class="big"><span data-field="wearer.route_name">-</span>, <span data-field="wearer.position_m" data-format="0">-</span> m</p>
  <div class="strip"><div class="marker" id="marker"></div></div>
  <div class="ends"><span>0 m</span><span><span data-field="wearer.route_length_m" data-format="0">?</span> m</span></div>
  <dl>
    <dt>certainty</dt><dd data-field="wearer.certainty">-</dd>
    <dt>spread</dt><dd><span data-field="wearer.uncertainty_m" data-format="1">-</span> m</dd>
    <dt>said</dt><dd data-field="wearer.last_spoken.text">-</dd>
    <dt>faults</dt><dd class="faults" data-field="wearer.faults" data-format="list">none</dd>
    <dt>frame</dt><dd data-field="wearer.frame">-</dd>
  </dl>
  <div class="buttons"><button id="ask" data-ask="where">Where am I?</button></div>
</section>
</main>
<script>
"use strict";
const token = new URLSearchParams(location.search).get("token") || "";
const q = "token=" + encodeURIComponent(token);
let lastThumb = 0;

function get(state, path) {
  return path.split(".").reduce((v, k) => (v == null ? undefined : v[k]), state);
}
function format(v, how) {
  if (v === undefined || v === null) return "-";
  if (how === "clock") { const s = Math.floor(v); return [s / 3600, s / 60 % 60, s % 60].map(n => String(Math.floor(n)).padStart(2, "0")).join(":"); }
  if (how === "gb") return (v / 1e9).toFixed(1) + " GB";
  if (how === "list") return v.length ? v.map(x => String(x).replace(/_/g, " ")).join("; ") : "none";
  if (how !== undefined && /^[0-9]$/.test(how)) return Number(v).toFixed(Number(how));
  return String(v);
}
function render(state) {
  document.querySelectorAll("[data-field]").forEach(el => {
    const v = get(state, el.dataset.field);
    el.textContent = format(v, el.dataset.format);
    if (el.classList.contains("faults")) el.classList.toggle("on", Array.isArray(v) && v.length > 0);
  });
  document.getElementById("surveyor").hidden = state.mode !== "record";
  document.getElementById("wearer").hidden = state.mode !== "localize";
  const s = state.surveyor, w = state.wearer;
  document.getElementById("start").disabled = s.state !== "waiting";
  document.getElementById("stop").disabled = s.state !== "recording";
  document.getElementById("mark").disabled = s.state !== "recording";
  if (w.position_m != null && w.route_length_m) {
    const share = Math.max(0, Math.min(1, w.position_m / w.route_length_m));
    document.getElementById("marker").style.left = (100 * share).toFixed(1) + "%";
  }
  const now = Date.now();
  if (state.thumbnail && now - lastThumb > 500) {
    lastThumb = now;
    document.getElementById("thumb").src = "/api/thumbnail.jpg?" + q + "&v=" + state.version;
  }
}
function post(path) {
  return fetch(path + "?" + q, {method: "POST", headers: {"Authorization": "Bearer " + token}})
    .then(r => r.json());
}
document.querySelectorAll("[data-action]").forEach(b => b.addEventListener("click", () => {
  post("/api/control/" + b.dataset.action).then(j => {
    document.getElementById("result").textContent = j.ok ? j.action + ": " + (j.detail || "ok") : (j.error || "refused");
  });
}));
document.querySelectorAll("[data-ask]").forEach(b => b.addEventListener("click", () => post("/api/ask")));
const link = document.getElementById("link");
const events = new EventSource("/api/events?" + q);
events.addEventListener("state", e => { link.textContent = "live"; link.className = ""; render(JSON.parse(e.data)); });
events.onerror = () => { link.textContent = "reconnecting"; link.className = "down"; };
</script>
</body>
</html>
"""
