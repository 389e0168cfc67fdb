// The Hailfleet operations dashboard: plain modern JavaScript, no dependencies.
//
// The network is drawn once (one SVG element per node and link); every update only changes
// attributes of those elements.  Updates come from the /v1/stream WebSocket (a snapshot, then
// one message per revision); while it is down the page polls the REST reads and reconnects with
// backoff.  The fleet's orders and the hails served come from /v1/dashboard/*.
// Reads need a token unless the service opens them: the page takes it from the URL's fragment
// (`/dashboard#token=...`, which browsers never send to a server), keeps it in this tab's
// sessionStorage and takes it out of the address bar at once, so it stays out of the history,
// of bookmarks and of referrers.  It goes out as `Authorization: Bearer` on REST reads and as
// the WebSocket subprotocol pair ["hailfleet.bearer", token] on the stream.
// The fragment may also carry `quiet=SECONDS`, the quiet-fleet threshold (see QUIET_S).

const POLL_MS = 2000;
const FLEET_MIN_MS = 400;
const HAILS_MIN_MS = 2000;
const TABLE_MIN_MS = 1000;
const RECONNECT_MIN_MS = 500;
const RECONNECT_MAX_MS = 10000;
const LEVELS = 50; // colour steps of the "belief still the prior's" ramp
const LOW = [220, 214, 208];
const HIGH = [128, 0, 0];
const PALETTE = [
  "#1f77b4", "#d62728", "#2ca02c", "#9467bd", "#ff7f0e",
  "#17becf", "#e377c2", "#8c564b", "#bcbd22", "#393b79",
];
const SVG_NS = "http://www.w3.org/2000/svg";

// Link colour (default): the posterior mean pedestrian rate of the link, per minute, in fixed
// classes whose bounds step by about x3 (1-3-10, half a decade): 0.01, 0.03, 0.1, 0.3, 1 and
// 3 per minute.  The bounds never move with the busiest link, so a colour means the same rate
// on every network and at every moment.  They span the rates the service meets: the lowest
// class is below the exploring prior's mean (0.015/min on paper-campus, so a link nobody has
// watched stays pale) and the top one, 3/min and more, above the busiest link of the demo
// scenarios (about 1.8/min).
const RATE_BREAKS = [0.01, 0.03, 0.1, 0.3, 1, 3];
const RATE_COLOURS = ["#d9d3cd", "#d4b9aa", "#c99982", "#ba7560", "#a44f42", "#842826", "#560510"];

// Node size: expected customers (hails) per horizon, E[c_n], on a fixed square-root scale
// (a node's area grows with E[c_n]) that saturates at NODE_CAP.  The reference sizes of the
// legend: 0.1; 0.5, where the expected-value planner first keeps a shuttle waiting
// ((E - 1)^2 < E^2); 1, 2 and 5 or more.
const NODE_REFS = [0.1, 0.5, 1, 2, 5];
const NODE_CAP = 5;

// Node labels show once neighbouring nodes (the median link) are this far apart on screen.
const LABEL_MIN_PX = 70;
const LABEL_PX = 11;

// Quiet fleet: the page calls the fleet quiet when no shuttle report has reached it (no newer
// status time in /v1/dashboard/fleet, no move of the service clock) for QUIET_S seconds of
// this page's wall clock, once some shuttle has reported.  Shuttles report at every node and
// an idle one at least every 60 s (docs/integration.md: "Keep every registered shuttle
// reporting"), so 90 s of silence at real time (9 s of event time per wall second at 10x, far
// more) means the fleet, its link or its clock has stopped, not that it is waiting.
// `#quiet=SECONDS` in the URL sets another threshold.
const QUIET_S = quietSetting(90);
// A single shuttle is "silent" (drawn faded) when its latest status is this many seconds of
// event time behind the service clock: two of the 60 s status reports missed.
const SILENT_S = 120;
// Event times from here on are read as Unix time (shown as a UTC date); smaller ones as the
// time since the clock's zero (hh:mm:ss).
const UNIX_FROM = 1e9;

const TOKEN_KEY = "hailfleet.token";
const BEARER_PROTOCOL = "hailfleet.bearer";
const token = takeToken();

function takeToken() {
  const fragment = new URLSearchParams(location.hash.slice(1));
  const query = new URLSearchParams(location.search);
  const given = fragment.get("token") || query.get("token");
  if (given) {
    sessionStorage.setItem(TOKEN_KEY, given);
    fragment.delete("token");
    query.delete("token");
    const search = query.toString();
    const hash = fragment.toString();
    history.replaceState(
      null, "", location.pathname + (search ? `?${search}` : "") + (hash ? `#${hash}` : ""),
    );
  }
  return sessionStorage.getItem(TOKEN_KEY);
}

function quietSetting(fallback) {
  const value = Number(new URLSearchParams(location.hash.slice(1)).get("quiet"));
  return Number.isFinite(value) && value > 0 ? value : fallback;
}

const $ = (id) => document.getElementById(id);

const state = {
  net: null, // {id, name, nodes, links, nodeIndex, linkIndex, xy, spacing}
  linkEls: [],
  nodeEls: [],
  labelEls: null,
  labelsStale: true,
  linkLevel: [],
  linkRate: [],
  nodeRadius: [],
  nodeRows: new Map(),
  rowOrder: [],
  nodes: [],
  links: [],
  byId: { nodes: null, links: null, node: new Map(), link: new Map() }, // for the tooltip
  fleet: [],
  colours: new Map(), // vehicle id -> its colour on this page
  hails: [],
  expected: new Map(), // horizon -> sum of E[customers] over the nodes when the page saw it begin
  plan: null,
  clock: null,
  selected: null,
  linkMode: "rate",
  sort: { key: "expected_customers", dir: -1, text: false },
  fleetKey: "",
  revision: -1,
  updates: 0,
  pending: null,
  loadingNetwork: null,
  viewBox: null,
  fitBox: null,
  scale: 1,
  viewPending: false,
};

// -- small helpers -----------------------------------------------------------------------

function svg(tag, attrs = {}) {
  const el = document.createElementNS(SVG_NS, tag);
  for (const [k, v] of Object.entries(attrs)) el.setAttribute(k, v);
  return el;
}

function fmt(value, digits = 3) {
  if (value === null || value === undefined) return "–";
  if (typeof value !== "number") return String(value);
  if (value === 0) return "0";
  const abs = Math.abs(value);
  if (abs >= 1e4 || abs < 1e-3) return value.toExponential(1);
  return value.toFixed(abs >= 100 ? 1 : digits);
}

// Event time as an operator reads a clock: "00:33:07" (days first past 24 h), or a UTC date
// for Unix times.
function clockText(t) {
  if (t === null || t === undefined || !Number.isFinite(t)) return "–";
  if (t >= UNIX_FROM) return `${new Date(t * 1000).toISOString().slice(0, 19).replace("T", " ")} UTC`;
  const s = Math.max(0, Math.floor(t));
  const pad = (n) => String(n).padStart(2, "0");
  const days = Math.floor(s / 86400);
  const hms = `${pad(Math.floor((s % 86400) / 3600))}:${pad(Math.floor((s % 3600) / 60))}:${pad(s % 60)}`;
  return days ? `${days} d ${hms}` : hms;
}

// A duration in seconds as an operator reads it: "45 s", "12 min", "3.5 h".
function ageText(s) {
  if (s < 90) return `${fmt(s, 0)} s`;
  if (s < 5400) return `${fmt(s / 60, 0)} min`;
  return `${fmt(s / 3600, 1)} h`;
}

function headers() {
  return token ? { Authorization: `Bearer ${token}` } : {};
}

async function api(path) {
  const response = await fetch(path, { headers: headers(), cache: "no-store" });
  if (!response.ok) {
    const error = new Error(`${path}: HTTP ${response.status}`);
    error.status = response.status;
    throw error;
  }
  return response.json();
}

function throttled(fn, minMs) {
  // Calls `fn` at most once per `minMs` and never twice at once; a call made meanwhile runs
  // once afterwards (so the last call is never lost); the first runs at once.
  let last = -Infinity;
  let running = false;
  let again = false;
  let timer = null;
  const run = async () => {
    timer = null;
    if (running) { again = true; return; }
    running = true;
    last = performance.now();
    try { await fn(); } catch (err) { reportError(err); }
    running = false;
    if (again) { again = false; schedule(); }
  };
  const schedule = () => {
    if (timer !== null) return;
    timer = setTimeout(run, Math.max(0, last + minMs - performance.now()));
  };
  return schedule;
}

function reportError(err) {
  // Network trouble shows in the status badge; log the rest as a warning, not an error.
  if (err && err.status === 401) setStatus("refused", "token required (open the URL with #token=…)");
  else if (err && err.status === 403) setStatus("refused", "this token may not read");
  console.warn("dashboard:", err && err.message ? err.message : err);
}

// -- the status badge, the quiet fleet and the connection --------------------------------

const conn = {
  ws: null, backoff: RECONNECT_MIN_MS, pollTimer: null, reconnectTimer: null,
  mode: "connecting", text: "connecting…",
};

const quiet = { key: null, since: performance.now(), reported: false, latest: null, active: false };

function setStatus(mode, text) {
  conn.mode = mode;
  conn.text = text;
  renderStatus();
}

function renderStatus() {
  // The connection's state, except that a live connection to a quiet fleet shows "quiet".
  let { mode, text } = conn;
  if (quiet.active && mode === "live") {
    mode = "quiet";
    text = `fleet quiet · no report for ${ageText(quietFor())}`;
  }
  const badge = $("status");
  if (badge.dataset.state !== mode) badge.dataset.state = mode;
  if (badge.textContent !== text) badge.textContent = text;
  document.body.dataset.status = mode;
}

function quietFor() {
  return (performance.now() - quiet.since) / 1000;
}

function noteReports(fleet) {
  // The newest report the page knows of: the latest status time and the service clock.
  let latest = null;
  for (const v of fleet) {
    if (v.state_time !== null && (latest === null || v.state_time > latest)) latest = v.state_time;
  }
  if (latest !== null) quiet.reported = true;
  const key = `${latest}|${state.clock}`;
  if (key !== quiet.key) {
    quiet.key = key;
    quiet.since = performance.now();
    quiet.latest = latest;
  }
  checkQuiet();
}

function checkQuiet() {
  const idle = quietFor();
  const active = quiet.reported && idle >= QUIET_S;
  const notice = $("notice");
  if (active) {
    notice.textContent =
      `Fleet quiet: no shuttle has reported for ${ageText(idle)} (this page's clock; quiet `
      + `after ${ageText(QUIET_S)} without a report). Latest report at event time `
      + `${clockText(quiet.latest)}: the plan, posteriors and positions shown are as of then.`;
  }
  if (active !== quiet.active) {
    quiet.active = active;
    notice.hidden = !active;
    $("clock").classList.toggle("stale", active);
    $("map").dataset.quiet = String(active);
  }
  renderStatus();
}

function streamUrl() {
  const url = new URL("/v1/stream", location.href);
  url.protocol = location.protocol === "https:" ? "wss:" : "ws:";
  return url.toString();
}

function connect() {
  conn.reconnectTimer = null;
  let ws;
  try {
    ws = token ? new WebSocket(streamUrl(), [BEARER_PROTOCOL, token]) : new WebSocket(streamUrl());
  } catch (err) {
    reportError(err);
    scheduleReconnect();
    return;
  }
  conn.ws = ws;
  ws.onopen = () => {
    conn.backoff = RECONNECT_MIN_MS;
    stopPolling();
    setStatus("live", "live");
  };
  ws.onmessage = (event) => {
    try {
      enqueue(JSON.parse(event.data));
    } catch (err) {
      reportError(err);
    }
  };
  ws.onclose = (event) => {
    conn.ws = null;
    // 4401 no or unknown token, 4403 not allowed: the REST status plus 4000.
    if (event.code === 4401 || event.code === 4403) {
      setStatus("refused", `stream refused: ${event.reason || "token"}`);
    }
    else setStatus("polling", "connection lost · polling");
    startPolling();
    scheduleReconnect();
  };
}

function scheduleReconnect() {
  if (conn.reconnectTimer !== null) return;
  conn.reconnectTimer = setTimeout(connect, conn.backoff);
  conn.backoff = Math.min(RECONNECT_MAX_MS, conn.backoff * 2);
}

function startPolling() {
  if (conn.pollTimer !== null) return;
  const tick = async () => {
    try {
      const [plan, nodes, links] = await Promise.all([
        api("/v1/plan"), api("/v1/posteriors/nodes"), api("/v1/posteriors/links"),
      ]);
      if (conn.ws && conn.ws.readyState === WebSocket.OPEN) return;
      enqueue({ type: "poll", plan, nodes, links });
      if (conn.mode !== "refused") setStatus("polling", "connection lost · polling");
    } catch (err) {
      if (err && err.status === 401) reportError(err);
      else setStatus("offline", "offline · retrying");
    }
  };
  tick();
  conn.pollTimer = setInterval(tick, POLL_MS);
}

function stopPolling() {
  if (conn.pollTimer !== null) clearInterval(conn.pollTimer);
  conn.pollTimer = null;
}

// -- scales ------------------------------------------------------------------------------

function rateClass(perMinute) {
  let c = 0;
  while (c < RATE_BREAKS.length && perMinute >= RATE_BREAKS[c]) c += 1;
  return c;
}

function nodeRadius(expected) {
  const e = Math.min(Math.max(expected || 0, 0), NODE_CAP);
  return +(state.net.spacing * (0.05 + 0.17 * Math.sqrt(e / NODE_CAP))).toFixed(3);
}

function levelColour(level) {
  const t = level / LEVELS;
  const c = LOW.map((lo, i) => Math.round(lo + (HIGH[i] - lo) * t));
  return `rgb(${c[0]},${c[1]},${c[2]})`;
}

function linkStroke(i) {
  return state.linkMode === "rate" ? RATE_COLOURS[state.linkRate[i]] : levelColour(state.linkLevel[i]);
}

function drawLinkKey() {
  const key = $("link-key");
  const kids = [];
  if (state.linkMode === "rate") {
    const labels = ["0", ...RATE_BREAKS.map(String)];
    RATE_COLOURS.forEach((colour, c) => {
      const bin = document.createElement("span");
      bin.className = "bin";
      const sw = document.createElement("i");
      sw.style.background = colour;
      bin.append(sw, c === RATE_COLOURS.length - 1 ? `${labels[c]}+` : labels[c]);
      kids.push(bin);
    });
    const unit = document.createElement("span");
    unit.className = "unit";
    unit.textContent = "pedestrians / min";
    kids.push(unit);
    key.title = "posterior mean pedestrian rate of the link; fixed class bounds 0.01, 0.03, "
      + "0.1, 0.3, 1, 3 per minute (steps of about x3), the same on every network";
  } else {
    const box = document.createElement("span");
    const ramp = document.createElement("i");
    ramp.className = "ramp";
    ramp.style.background = `linear-gradient(90deg, ${levelColour(0)}, ${levelColour(LEVELS)})`;
    const labels = document.createElement("span");
    labels.className = "ramp-labels";
    for (const text of ["0% (well observed)", "50%", "100% (prior only)"]) {
      const t = document.createElement("span");
      t.textContent = text;
      labels.appendChild(t);
    }
    box.append(ramp, labels);
    kids.push(box);
    key.title = "share of the link's rate belief that is still the prior's: the prior's weight "
      + "over the posterior's (beta), in 50 steps";
  }
  key.replaceChildren(...kids);
  key.dataset.mode = state.linkMode;
}

function drawSizeKey() {
  // The reference sizes as the map draws them at its current zoom; zoomed in so far that the
  // largest would be more than 20 px, all of them are drawn smaller by one factor (named).
  const key = $("size-key");
  if (!state.net) return;
  const MAX_PX = 20;
  const radii = NODE_REFS.map((e) => nodeRadius(e) * state.scale);
  const k = Math.min(1, MAX_PX / Math.max(...radii));
  const top = Math.max(...radii) * k;
  const kids = [];
  let x = 2;
  NODE_REFS.forEach((e, j) => {
    const r = Math.max(radii[j] * k, 0.5);
    const w = Math.max(2 * r, 20);
    const cx = x + w / 2;
    kids.push(svg("circle", { cx, cy: top + 1, r, "data-expected": e }));
    const t = svg("text", { x: cx, y: 2 * top + 12 });
    t.textContent = j === NODE_REFS.length - 1 ? `${e}+` : String(e);
    kids.push(t);
    x += w + 6;
  });
  if (k < 1) {
    const note = svg("text", { x, y: top + 4, class: "note" });
    note.textContent = `(×${fmt(k, 2)} of the map's)`;
    kids.push(note);
    x += 118;
  }
  key.setAttribute("width", String(x));
  key.setAttribute("height", String(2 * top + 15));
  key.setAttribute("viewBox", `0 0 ${x} ${2 * top + 15}`);
  key.replaceChildren(...kids);
  key.dataset.factor = k.toFixed(3);
}

// -- drawing the network once ------------------------------------------------------------

async function loadNetwork() {
  if (!state.loadingNetwork) {
    state.loadingNetwork = api("/v1/network")
      .then(drawNetwork)
      .finally(() => { state.loadingNetwork = null; });
  }
  return state.loadingNetwork;
}

function drawNetwork(data) {
  const started = performance.now();
  const nodeIndex = new Map(data.nodes.map((n, i) => [n.id, i]));
  const xy = data.nodes.map((n) => [n.x, -n.y]); // north up
  const xs = xy.map((p) => p[0]);
  const ys = xy.map((p) => p[1]);
  const [minX, maxX, minY, maxY] = [Math.min(...xs), Math.max(...xs), Math.min(...ys), Math.max(...ys)];
  const width = Math.max(maxX - minX, 1);
  const height = Math.max(maxY - minY, 1);
  // The typical distance between neighbours (the median link's), which sizes every mark.
  const lengths = data.links
    .map((l) => {
      const a = xy[nodeIndex.get(l.origin)];
      const b = xy[nodeIndex.get(l.destination)];
      return Math.hypot(b[0] - a[0], b[1] - a[1]);
    })
    .filter((d) => d > 0)
    .sort((a, b) => a - b);
  const spacing = lengths.length
    ? lengths[Math.floor(lengths.length / 2)]
    : Math.sqrt((width * height) / Math.max(data.nodes.length, 1));
  const pad = Math.max(width, height) * 0.04 + spacing * 0.3;
  state.fitBox = [minX - pad, minY - pad, width + 2 * pad, height + 2 * pad];
  state.net = {
    id: data.id, name: data.name, nodes: data.nodes, links: data.links,
    nodeIndex, linkIndex: new Map(data.links.map((l, i) => [l.id, i])), xy, spacing,
  };

  const map = $("map");
  const big = data.nodes.length > 200;
  map.style.setProperty("--link-width", big ? "1px" : "2.5px");
  map.style.setProperty("--path-width", big ? "1px" : "2.2px");

  // Each direction of a two-way street is drawn beside the other, on its right.
  const offset = spacing * 0.06;
  const linkFrag = document.createDocumentFragment();
  state.linkEls = data.links.map((link) => {
    const [x1, y1] = xy[nodeIndex.get(link.origin)];
    const [x2, y2] = xy[nodeIndex.get(link.destination)];
    const len = Math.hypot(x2 - x1, y2 - y1) || 1;
    const ox = (-(y2 - y1) / len) * offset;
    const oy = ((x2 - x1) / len) * offset;
    const el = svg("line", {
      x1: x1 - ox, y1: y1 - oy, x2: x2 - ox, y2: y2 - oy, class: link.kind === "path" ? "path" : "street",
      stroke: RATE_COLOURS[0], "data-link": link.id, "data-kind": link.kind,
      "data-level": LEVELS, "data-rate": 0,
    });
    linkFrag.appendChild(el);
    return el;
  });
  state.linkLevel = data.links.map(() => LEVELS);
  state.linkRate = data.links.map(() => 0);
  state.linkEls.forEach((el, i) => el.setAttribute("stroke", linkStroke(i)));
  $("links").replaceChildren(linkFrag);

  const nodeFrag = document.createDocumentFragment();
  const r0 = nodeRadius(0);
  state.nodeEls = data.nodes.map((node, i) => {
    const el = svg("circle", {
      cx: xy[i][0], cy: xy[i][1], r: r0, "data-node": node.id, "aria-label": `node ${node.id}`,
    });
    nodeFrag.appendChild(el);
    return el;
  });
  state.labelEls = null; // made the first time the zoom shows them (see placeLabels)
  state.nodeRadius = data.nodes.map(() => r0);
  $("nodes").replaceChildren(nodeFrag);
  $("labels").replaceChildren();

  buildNodeTable(data.nodes);
  state.fleetKey = "";
  state.selected = null;
  state.expected = loadExpected(data.id);
  $("selection").replaceChildren();
  $("forecast-panel").hidden = true;
  setViewBox(state.fitBox);
  map.dataset.nodesDrawn = String(state.nodeEls.length);
  map.dataset.linksDrawn = String(state.linkEls.length);
  map.dataset.network = String(data.id);
  map.dataset.drawMs = (performance.now() - started).toFixed(1);
  const paths = data.links.filter((l) => l.kind === "path").length;
  $("network-name").textContent =
    `${data.name} · ${data.nodes.length} nodes · ${data.links.length - paths} street and ${paths} footpath links`;
}

// -- updating styles ---------------------------------------------------------------------

function enqueue(message) {
  // Keep only the newest message; render it on the next animation frame.
  state.pending = message;
  requestAnimationFrame(renderPending);
}

async function renderPending() {
  const message = state.pending;
  if (!message) return;
  state.pending = null;
  if (!sameNetwork(message)) {
    await loadNetwork();
    if (!sameNetwork(message)) return; // the network changed again meanwhile
  }
  apply(message);
}

function sameNetwork(message) {
  const net = state.net;
  if (!net || message.nodes.length !== net.nodes.length || message.links.length !== net.links.length) {
    return false;
  }
  return message.nodes.every((n) => net.nodeIndex.has(n.node))
    && message.links.every((l) => net.linkIndex.has(l.link));
}

function apply(message) {
  const started = performance.now();
  const net = state.net;
  state.nodes = message.nodes;
  state.links = message.links;
  state.plan = message.plan;

  // data-level: the share of a link's rate belief that is still the prior's, the prior's
  // weight beta_0 = beta - observed_s over the posterior's beta (50: never observed; 0: well
  // observed), which falls with every observation whatever the prior.  data-rate: the class of
  // its posterior mean rate (RATE_BREAKS).  The stroke shows the one the legend selects.
  for (const l of message.links) {
    const i = net.linkIndex.get(l.link);
    const share = l.beta > 0 ? Math.min(1, Math.max(0, 1 - l.observed_s / l.beta)) : 1;
    const level = Math.round(share * LEVELS);
    const rate = rateClass(l.mean * 60);
    if (level !== state.linkLevel[i] || rate !== state.linkRate[i]) {
      state.linkLevel[i] = level;
      state.linkRate[i] = rate;
      const el = state.linkEls[i];
      el.setAttribute("stroke", linkStroke(i));
      el.dataset.level = String(level);
      el.dataset.rate = String(rate);
    }
  }

  let resized = false;
  for (const n of message.nodes) {
    const i = net.nodeIndex.get(n.node);
    const r = nodeRadius(n.expected_customers);
    if (r !== state.nodeRadius[i]) {
      state.nodeRadius[i] = r;
      state.nodeEls[i].setAttribute("r", r);
      resized = true;
    }
  }
  if (resized) placeLabels(true);
  drawSelection();

  if (typeof message.clock === "number") state.clock = message.clock;
  recordExpected(message.plan, message.nodes);
  renderPlan(message.plan, state.clock);
  if (typeof message.revision === "number") state.revision = message.revision;
  state.updates += 1;
  const map = $("map");
  map.dataset.revision = String(state.revision);
  map.dataset.updates = String(state.updates);
  map.dataset.applyMs = (performance.now() - started).toFixed(1);
  refreshFleet();
  refreshHails();
  refreshTable();
  if (state.selected) refreshForecast();
}

// What the plan's objective means, in its unit, planner by planner (app/engine/dispatch.py,
// planning.py and _served.py): each planner minimises the sum over the nodes of its cost.
function objectiveText(plan) {
  const v = plan.objective;
  switch (plan.planner) {
    case "served":
    case "pooled_served":
    case "thompson":
      return {
        value: `${fmt(v)} hails per horizon`,
        note: `waiting shuttles are expected to serve ${fmt(-v)} more hails per horizon than if they explored`
          + (plan.planner === "thompson" ? " (on one draw from the posteriors)" : ""),
        title: "sum over nodes of v·x − S(v): the explorer value forgone less the customers its "
          + "v waiting shuttles are expected to serve in the horizon (minimised)",
      };
    case "expected_value":
    case "pooled_expected_value":
      return {
        value: `${fmt(v)} customers²`,
        note: "Σ (E[customers] − waiting shuttles)² over the nodes, per horizon (minimised)",
        title: "the expected-value planner's squared mismatch, eq. ev_objective_revised",
      };
    case "chance_constrained":
      return {
        value: `${fmt(v)} customers²`,
        note: `Σ k² over the nodes: |customers − waiting shuttles| ≤ k with probability ≥ η = ${plan.eta} (minimised)`,
        title: "the chance-constrained planner's cost, eqs. cc3_objective and cc4_objective",
      };
    case "sensing":
      return { value: "0", note: "no shuttle waits: every one explores", title: "" };
    default:
      return { value: fmt(v), note: "", title: "" };
  }
}

function renderPlan(plan, clock) {
  const objective = objectiveText(plan);
  const rows = [
    ["planner", plan.planner],
    ["forgetting", plan.half_life_s === null || plan.half_life_s === undefined
      ? "off (never forgets)" : `half-life ${ageText(plan.half_life_s)}`],
    ["eta", plan.eta === null ? "–" : plan.eta],
    ["horizon", `${plan.horizon} · ${clockText(plan.horizon_start)}–${clockText(plan.horizon_end)}`],
    ["objective", objective.value, objective.note, objective.title],
    ["computed in", `${fmt(plan.compute_ms, 1)} ms`],
  ];
  const dl = $("plan");
  dl.replaceChildren(...rows.flatMap(([k, v, note, title]) => {
    const dt = document.createElement("dt");
    const dd = document.createElement("dd");
    dt.textContent = k;
    dd.textContent = String(v);
    dd.dataset.key = k;
    if (note) {
      const small = document.createElement("span");
      small.className = "note";
      small.textContent = note;
      dd.appendChild(small);
    }
    if (title) dd.title = title;
    return [dt, dd];
  }));
  const entries = Object.entries(plan.vehicles).filter(([, n]) => n > 0).sort((a, b) => b[1] - a[1]);
  const body = $("plan-vehicles").tBodies[0];
  body.replaceChildren(...entries.map(([node, n]) => {
    const tr = document.createElement("tr");
    tr.innerHTML = "<td></td><td></td>";
    tr.cells[0].textContent = node;
    tr.cells[1].textContent = String(n);
    tr.addEventListener("click", () => selectNode(node));
    return tr;
  }));
  if (!entries.length) body.innerHTML = '<tr><td colspan="2" class="muted">no vehicle to place</td></tr>';
  for (const el of $("nodes").querySelectorAll("circle.planned")) el.classList.remove("planned");
  for (const [node] of entries) {
    const i = state.net.nodeIndex.get(node);
    if (i !== undefined) state.nodeEls[i].classList.add("planned");
  }
  if (typeof clock === "number") {
    const el = $("clock");
    el.textContent = `event time ${clockText(clock)}`;
    el.title = `the service's event-time clock: ${fmt(clock, 1)} s`;
    el.dataset.seconds = String(clock);
  }
}

// -- the fleet ---------------------------------------------------------------------------

const refreshFleet = throttled(async () => {
  const fleet = await api("/v1/dashboard/fleet");
  noteReports(fleet);
  const key = JSON.stringify(fleet) + (state.plan ? state.plan.horizon : "");
  if (key === state.fleetKey || !state.net) return;
  state.fleetKey = key;
  drawFleet(fleet);
}, FLEET_MIN_MS);

function nodePoint(id) {
  const i = state.net.nodeIndex.get(id);
  return i === undefined ? null : state.net.xy[i];
}

function radiusAt(id) {
  const i = state.net.nodeIndex.get(id);
  return i === undefined ? 0 : state.nodeRadius[i];
}

function colourOf(id) {
  // A shuttle keeps its colour while the page is open: the first colour no shuttle has, in
  // the order of the fleet (by id) when the page first sees it.
  let colour = state.colours.get(id);
  if (colour === undefined) {
    const used = new Set(state.colours.values());
    colour = PALETTE.find((c) => !used.has(c)) ?? PALETTE[state.colours.size % PALETTE.length];
    state.colours.set(id, colour);
  }
  return colour;
}

function describe(v) {
  switch (v.activity) {
    case "serving":
      return v.node ? `serving a customer (last report at ${v.node})` : "serving a customer";
    case "waiting":
      return `waiting at ${v.activity_node}`;
    case "driving":
      return `driving to ${v.activity_node} (last report at ${v.node})`;
    case "exploring": {
      const n = v.route_ahead.length;
      return `exploring: ${n} link${n === 1 ? "" : "s"} ahead, to ${v.activity_node}`;
    }
    default:
      if (!v.node) return "idle: no position yet";
      if (v.kind === "route") return `idle at ${v.node}: route driven, awaiting an order`;
      if (v.kind === "serve") return `idle at ${v.node}: dropped off, awaiting an order`;
      return `idle at ${v.node}: no order yet`;
  }
}

function arrowHead(x1, y1, x2, y2, size, colour) {
  // A filled triangle with its tip at (x2, y2), pointing from (x1, y1).
  const len = Math.hypot(x2 - x1, y2 - y1) || 1;
  const [ux, uy] = [(x2 - x1) / len, (y2 - y1) / len];
  const [bx, by] = [x2 - ux * size, y2 - uy * size];
  const [px, py] = [-uy * size * 0.55, ux * size * 0.55];
  return svg("path", {
    class: "arrow", d: `M${x2},${y2}L${bx + px},${by + py}L${bx - px},${by - py}Z`, fill: colour,
  });
}

function drawFleet(fleet) {
  const net = state.net;
  const s = net.spacing;
  state.fleet = fleet;
  const routes = document.createDocumentFragment();
  const marks = document.createDocumentFragment();
  const items = [];
  const present = new Set(fleet.map((v) => v.id));
  for (const id of state.colours.keys()) if (!present.has(id)) state.colours.delete(id);
  const entries = fleet.map((v) => {
    const at = v.x !== null && v.y !== null ? [v.x, -v.y] : v.node ? nodePoint(v.node) : null;
    const silent = state.clock !== null && v.state_time !== null && state.clock - v.state_time > SILENT_S;
    return { v, colour: colourOf(v.id), at, pos: at, r: s * 0.14, silent };
  });

  // Shuttles at one point are fanned out on a circle around it, with a badge counting them,
  // rather than drawn on top of one another.
  const groups = new Map();
  for (const e of entries) {
    if (!e.at) continue;
    const key = `${e.at[0].toFixed(1)},${e.at[1].toFixed(1)}`;
    if (!groups.has(key)) groups.set(key, []);
    groups.get(key).push(e);
  }
  for (const group of groups.values()) {
    if (group.length < 2) continue;
    const [cx, cy] = group[0].at;
    const node = group[0].v.node;
    const p = node ? nodePoint(node) : null;
    const under = p && Math.hypot(p[0] - cx, p[1] - cy) < s * 0.01 ? radiusAt(node) : 0;
    const R = Math.max(under + s * 0.13, s * 0.24);
    group.forEach((e, j) => {
      const a = -Math.PI / 2 + (2 * Math.PI * j) / group.length;
      e.pos = [cx + R * Math.cos(a), cy + R * Math.sin(a)];
      e.r = s * 0.105;
    });
    const a = -Math.PI / 4 + Math.PI / group.length;
    const [bx, by] = [cx + (R + s * 0.2) * Math.cos(a), cy + (R + s * 0.2) * Math.sin(a)];
    const badge = svg("g", { class: "badge", "data-count": group.length, "data-node": node || "" });
    badge.appendChild(svg("circle", { class: "badge-dot", cx: bx, cy: by, r: s * 0.1 }));
    const t = svg("text", { class: "badge-text", x: bx, y: by, "font-size": s * 0.13 });
    t.textContent = String(group.length);
    badge.appendChild(t);
    badge.appendChild(svg("title")).textContent =
      `${group.length} shuttles at ${node || "one place"}: ${group.map((e) => e.v.name).join(", ")}`;
    marks.appendChild(badge);
  }

  // Several shuttles driving to one node share its target ring, one arc each.
  const drivers = new Map();
  for (const e of entries) {
    if (e.v.activity === "driving" && e.v.activity_node) {
      if (!drivers.has(e.v.activity_node)) drivers.set(e.v.activity_node, []);
      drivers.get(e.v.activity_node).push(e);
    }
  }

  for (const e of entries) {
    const { v, colour, pos } = e;
    const faded = e.silent ? " silent" : "";
    if (v.activity === "waiting" && pos) {
      routes.appendChild(svg("circle", {
        class: `ring${faded}`, cx: pos[0], cy: pos[1], r: e.r + s * 0.07, stroke: colour,
        "data-vehicle": v.id,
      }));
    } else if (v.activity === "driving" && v.activity_node) {
      const p = nodePoint(v.activity_node);
      if (p) {
        const sharing = drivers.get(v.activity_node);
        const j = sharing.indexOf(e);
        const ringR = radiusAt(v.activity_node) + s * 0.09;
        const ring = svg("circle", {
          class: `ring target${faded}`, cx: p[0], cy: p[1], r: ringR, stroke: colour,
          "data-vehicle": v.id, "data-target": v.activity_node,
        });
        if (sharing.length > 1) {
          ring.setAttribute("pathLength", "100");
          const arc = 100 / sharing.length;
          ring.style.strokeDasharray = `${arc * 0.85} ${100 - arc * 0.85}`;
          ring.style.strokeDashoffset = String(-arc * j);
        }
        routes.appendChild(ring);
        if (pos) {
          const d = Math.hypot(p[0] - pos[0], p[1] - pos[1]);
          const end = d > ringR + e.r ? 1 - (ringR + s * 0.02) / d : 1;
          const [ex, ey] = [pos[0] + (p[0] - pos[0]) * end, pos[1] + (p[1] - pos[1]) * end];
          routes.appendChild(svg("line", {
            class: `wait-line${faded}`, x1: pos[0], y1: pos[1], x2: ex, y2: ey, stroke: colour,
            "data-vehicle": v.id,
          }));
          if (d > ringR + e.r) routes.appendChild(arrowHead(pos[0], pos[1], ex, ey, s * 0.12, colour));
        }
      }
    } else if (v.activity === "exploring" && v.route_ahead.length) {
      const points = [];
      for (const id of v.route_ahead) {
        const i = net.linkIndex.get(id);
        if (i === undefined) continue;
        const link = net.links[i];
        if (!points.length) points.push(nodePoint(link.origin));
        points.push(nodePoint(link.destination));
      }
      if (points.length > 1) {
        routes.appendChild(svg("polyline", {
          class: faded.trim(), points: points.map((p) => `${p[0]},${p[1]}`).join(" "), stroke: colour,
          "data-vehicle": v.id,
        }));
        const [a, b] = [points[points.length - 2], points[points.length - 1]];
        routes.appendChild(arrowHead(a[0], a[1], b[0], b[1], s * 0.16, colour));
      }
    }
    const what = describe(v);
    if (pos) {
      const serving = v.activity === "serving";
      const r = e.r;
      const mark = serving
        ? svg("rect", {
          x: pos[0] - r, y: pos[1] - r, width: 2 * r, height: 2 * r,
          transform: `rotate(45 ${pos[0]} ${pos[1]})`,
        })
        : svg("circle", { cx: pos[0], cy: pos[1], r });
      mark.setAttribute("class", `vehicle ${v.activity}${faded}`);
      if (v.activity === "idle") mark.setAttribute("stroke", colour);
      else mark.setAttribute("fill", colour);
      mark.dataset.vehicle = v.id;
      mark.dataset.kind = serving ? "serve" : v.kind;
      mark.dataset.activity = v.activity;
      mark.appendChild(svg("title")).textContent = `${v.name} (${v.id}): ${what}`;
      marks.appendChild(mark);
    }
    const li = document.createElement("li");
    li.innerHTML = '<span class="chip"></span><span class="name"></span><span class="muted"></span>';
    li.children[0].style.background = colour;
    li.children[0].style.borderColor = colour;
    li.children[1].textContent = v.name;
    // An explorer keeps its route across horizons (it gets a new one when it has driven it):
    // only a wait order from an earlier horizon is out of date.
    const stale = state.plan && v.horizon !== null && v.horizon < state.plan.horizon
      && (v.activity === "waiting" || v.activity === "driving");
    let text = stale ? `${what} (order of horizon ${v.horizon})` : what;
    if (e.silent) text += ` · no report for ${ageText(state.clock - v.state_time)}`;
    li.children[2].textContent = text;
    li.title = v.id;
    li.dataset.vehicle = v.id;
    li.dataset.activity = v.activity;
    li.classList.toggle("silent", e.silent);
    items.push(li);
  }
  if (!items.length) {
    const li = document.createElement("li");
    li.className = "empty";
    li.textContent = "no shuttle registered yet";
    items.push(li);
  } else if (!quiet.reported) {
    const li = document.createElement("li");
    li.className = "empty";
    li.textContent = "no shuttle has reported yet";
    items.push(li);
  }
  $("routes").replaceChildren(routes);
  $("vehicles").replaceChildren(marks);
  $("fleet").replaceChildren(...items);
  $("fleet-count").textContent = `(${fleet.length})`;
  $("map").dataset.vehicles = String(fleet.length);
}

// -- hails per horizon -------------------------------------------------------------------

function expectedKey(networkId) {
  return `hailfleet.expected.${networkId}`;
}

function loadExpected(networkId) {
  try {
    return new Map(JSON.parse(sessionStorage.getItem(expectedKey(networkId)) || "[]"));
  } catch {
    return new Map();
  }
}

function recordExpected(plan, nodes) {
  // The customers expected over the nodes in a horizon, as the page first sees it begin (the
  // beliefs its plan was made with, give or take the reports since): kept per horizon in this
  // tab, the latest 500.
  if (!plan || typeof plan.horizon !== "number" || state.expected.has(plan.horizon)) return;
  state.expected.set(plan.horizon, nodes.reduce((sum, n) => sum + n.expected_customers, 0));
  while (state.expected.size > 500) state.expected.delete(state.expected.keys().next().value);
  try {
    sessionStorage.setItem(expectedKey(state.net.id), JSON.stringify([...state.expected]));
  } catch { /* storage full or off: the chart keeps what it has in memory */ }
  if (state.hails.length) drawHails(state.hails);
}

const refreshHails = throttled(async () => {
  state.hails = await api("/v1/dashboard/hails");
  drawHails(state.hails);
}, HAILS_MIN_MS);

function niceCeil(x) {
  for (const step of [1, 2, 5, 10, 20, 50, 100, 200, 500, 1000]) if (x <= step) return step;
  return Math.ceil(x / 1000) * 1000;
}

function drawHails(points) {
  const chart = $("hails-chart");
  const W = Math.max(Math.round(chart.clientWidth) || 320, 200);
  const H = 120;
  const [left, right, top, bottom] = [26, 8, 8, 28];
  chart.setAttribute("viewBox", `0 0 ${W} ${H}`);
  const total = points.reduce((sum, p) => sum + p.served, 0);
  $("hails-total").textContent = `(${total} served in all)`;
  const label = (x, y, text, anchor = "start", cls = "chart-label") => {
    const t = svg("text", { x, y, class: cls, "text-anchor": anchor });
    t.textContent = text;
    return t;
  };
  if (!points.length) {
    chart.replaceChildren(label(W / 2, H / 2, "no horizon yet", "middle"));
    return;
  }
  const first = points[0].horizon;
  const last = points[points.length - 1].horizon;
  const span = Math.max(last - first + 1, 12);
  const expected = points.map((p) => state.expected.get(p.horizon) ?? null);
  const seen = expected.filter((e) => e !== null);
  // The scale fits the served and the latest expected; an older expectation above it (the
  // prior's, before anything was seen, can be many times the rest) is drawn at the top and
  // its value written there.
  const max = niceCeil(Math.max(1, ...points.map((p) => p.served), seen.length ? seen[seen.length - 1] : 0));
  const bw = (W - left - right) / span;
  const base = H - bottom;
  const y = (value) => base - ((base - top) * Math.min(value, max)) / max;
  const kids = [
    svg("line", { class: "chart-grid", x1: left, y1: y(max), x2: W - right, y2: y(max) }),
    svg("line", { class: "chart-grid", x1: left, y1: y(max / 2), x2: W - right, y2: y(max / 2) }),
    svg("line", { class: "chart-axis", x1: left, y1: base, x2: W - right, y2: base }),
  ];
  const plan = state.plan;
  const horizonS = points.length > 1 ? points[1].horizon_start - points[0].horizon_start
    : plan ? plan.horizon_end - plan.horizon_start : 0;
  for (const p of points) {
    const x = left + (p.horizon - first) * bw;
    const h = base - y(p.served);
    const bar = svg("rect", {
      class: "chart-bar", x: x + bw * 0.12, y: base - h, width: Math.max(bw * 0.76, 0.5), height: h,
      "data-horizon": p.horizon, "data-served": p.served,
    });
    const e = state.expected.get(p.horizon);
    bar.appendChild(svg("title")).textContent =
      `horizon ${p.horizon} (from ${clockText(p.horizon_start)}): ${p.served} served`
      + (e === undefined ? "" : `, ${fmt(e, 2)} expected`);
    kids.push(bar);
  }
  // Expected: a step per horizon the page saw begin, joined where horizons follow each other.
  let d = "";
  let previous = null;
  points.forEach((p, k) => {
    const e = expected[k];
    if (e === null) { previous = null; return; }
    const x = left + (p.horizon - first) * bw;
    d += `${previous === p.horizon - 1 ? "L" : "M"}${x.toFixed(1)},${y(e).toFixed(1)}H${(x + bw).toFixed(1)}`;
    if (e > max && (k === 0 || !(expected[k - 1] > max))) {
      kids.push(label(x + 1, top + 7, `${fmt(e, 1)}↑`, "start", "chart-label expected"));
    }
    previous = p.horizon;
  });
  if (d) kids.push(svg("path", { class: "chart-expected", d }));
  const lastSeen = points.map((p, k) => [p, expected[k]]).filter(([, e]) => e !== null).pop();
  if (lastSeen) {
    const [p, e] = lastSeen;
    const x = left + (p.horizon - first + 1) * bw;
    const near = x > W - right - 30;
    kids.push(label(near ? x - bw - 2 : x + 2, Math.max(y(e) - 2, top + 7), fmt(e, 1), near ? "end" : "start", "chart-label expected"));
  }
  chart.dataset.expected = String(seen.length);
  kids.push(label(left - 4, y(max) + 3, String(max), "end"), label(left - 4, y(max / 2) + 3, String(max / 2), "end"));
  kids.push(label(left - 4, base + 3, "0", "end"));
  // Ticks: the first horizon, then every `step` horizons; the horizon and when it starts.
  const step = [1, 2, 3, 6, 12, 24, 48, 96, 288].find((k) => span / k <= 6) || Math.ceil(span / 6);
  for (let h = first; h <= first + span - 1; h += step) {
    const x = left + (h - first) * bw;
    kids.push(svg("line", { class: "chart-axis", x1: x, y1: base, x2: x, y2: base + 3 }));
    const start = points[0].horizon_start + (h - first) * horizonS;
    const anchor = h === first ? "start" : "middle";
    const tick = label(x, base + 12, h === first ? `horizon ${h}` : String(h), anchor);
    tick.dataset.horizon = String(h);
    kids.push(tick, label(x, base + 23, clockText(start).replace(/:00$/, ""), anchor));
  }
  chart.replaceChildren(...kids);
  chart.dataset.first = String(first);
  chart.dataset.last = String(last);
  chart.dataset.bars = String(points.length);
}

// -- the table of node posteriors --------------------------------------------------------

const COLUMNS = [
  ["node", (n) => n.node],
  ["expected_customers", (n) => fmt(n.expected_customers)],
  ["rate_mean", (n) => fmt(n.rate_mean * 60)],
  ["rate_variance", (n) => fmt(n.rate_variance)],
  ["fraction_mean", (n) => fmt(n.fraction_mean)],
  ["customers", (n) => String(n.customers)],
  ["non_customers", (n) => String(n.non_customers)],
];

function buildNodeTable(nodes) {
  state.nodeRows = new Map();
  const frag = document.createDocumentFragment();
  for (const node of nodes) {
    const tr = document.createElement("tr");
    tr.dataset.node = node.id;
    for (let c = 0; c < COLUMNS.length; c++) tr.appendChild(document.createElement("td"));
    tr.cells[0].textContent = node.id;
    state.nodeRows.set(node.id, tr);
    frag.appendChild(tr);
  }
  state.rowOrder = nodes.map((n) => n.id);
  $("node-table").tBodies[0].replaceChildren(frag);
}

const refreshTable = throttled(() => renderTable(), TABLE_MIN_MS);

function renderTable() {
  const { key, dir, text } = state.sort;
  const nodes = [...state.nodes];
  nodes.sort((a, b) => {
    const d = text ? String(a[key]).localeCompare(String(b[key]), undefined, { numeric: true }) : a[key] - b[key];
    return d * dir || a.node.localeCompare(b.node, undefined, { numeric: true });
  });
  for (const n of nodes) {
    const tr = state.nodeRows.get(n.node);
    if (!tr) continue;
    for (let c = 1; c < COLUMNS.length; c++) {
      const value = COLUMNS[c][1](n);
      if (tr.cells[c].textContent !== value) tr.cells[c].textContent = value;
    }
  }
  const order = nodes.map((n) => n.node);
  if (order.length !== state.rowOrder.length || order.some((id, i) => id !== state.rowOrder[i])) {
    const frag = document.createDocumentFragment();
    for (const id of order) {
      const tr = state.nodeRows.get(id);
      if (tr) frag.appendChild(tr);
    }
    $("node-table").tBodies[0].appendChild(frag);
    state.rowOrder = order;
  }
  for (const th of $("node-table").tHead.rows[0].cells) {
    if (th.dataset.key === key) th.setAttribute("aria-sort", dir > 0 ? "ascending" : "descending");
    else th.removeAttribute("aria-sort");
  }
}

function sortBy(th) {
  const key = th.dataset.key;
  const text = th.dataset.type === "text";
  if (state.sort.key === key) state.sort.dir = -state.sort.dir;
  else state.sort = { key, dir: text ? 1 : -1, text };
  renderTable();
}

// -- the selected node and its forecast --------------------------------------------------

function drawSelection() {
  // A black reticle on a white halo around the selected node: no shuttle is drawn in black
  // or white, and no shuttle mark has ticks.
  const g = $("selection");
  const id = state.selected;
  const i = id === null || !state.net ? undefined : state.net.nodeIndex.get(id);
  if (i === undefined) {
    if (g.firstChild) g.replaceChildren();
    return;
  }
  const [cx, cy] = state.net.xy[i];
  const s = state.net.spacing;
  const R = state.nodeRadius[i] + s * 0.06;
  const [a, b] = [R + s * 0.02, R + s * 0.13];
  const ticks = `M${cx},${cy - a}V${cy - b}M${cx},${cy + a}V${cy + b}`
    + `M${cx - a},${cy}H${cx - b}M${cx + a},${cy}H${cx + b}`;
  g.dataset.node = id;
  g.replaceChildren(
    svg("circle", { class: "halo", cx, cy, r: R }),
    svg("path", { class: "halo", d: ticks }),
    svg("circle", { class: "ring", cx, cy, r: R }),
    svg("path", { class: "ticks", d: ticks }),
  );
}

function selectNode(id) {
  const net = state.net;
  if (!net || !net.nodeIndex.has(id)) return;
  if (state.selected !== null) {
    state.nodeEls[net.nodeIndex.get(state.selected)]?.classList.remove("selected");
    state.nodeRows.get(state.selected)?.classList.remove("selected");
  }
  state.selected = id;
  state.nodeEls[net.nodeIndex.get(id)].classList.add("selected");
  state.nodeRows.get(id)?.classList.add("selected");
  drawSelection();
  $("forecast-node").textContent = id;
  $("forecast-panel").hidden = false;
  $("forecast-chart").replaceChildren();
  refreshForecast();
}

function clearSelection() {
  if (state.selected !== null) {
    state.nodeEls[state.net.nodeIndex.get(state.selected)]?.classList.remove("selected");
    state.nodeRows.get(state.selected)?.classList.remove("selected");
  }
  state.selected = null;
  drawSelection();
  $("forecast-panel").hidden = true;
}

const refreshForecast = throttled(async () => {
  const id = state.selected;
  if (id === null) return;
  const forecast = await api(`/v1/nodes/${encodeURIComponent(id)}/forecast?max_count=20`);
  if (state.selected === id) drawForecast(forecast);
}, 1000);

function evidenceText(forecast) {
  if (forecast.evidence_age_s === null || forecast.evidence_age_s === undefined) {
    return "no evidence yet: this is the prior's forecast";
  }
  const fading = forecast.half_life_s
    ? ` (weighs ${fmt(2 ** (-forecast.evidence_age_s / forecast.half_life_s))} now)` : "";
  return `newest evidence ${ageText(forecast.evidence_age_s)} old${fading}`;
}

function drawForecast(forecast) {
  const chart = $("forecast-chart");
  $("forecast-evidence").textContent = evidenceText(forecast);
  const [W, H, left, bottom] = [320, 130, 26, 14];
  const pmf = forecast.pmf;
  const max = Math.max(...pmf, 1e-12);
  const bw = (W - left) / pmf.length;
  const mean = pmf.reduce((sum, p, k) => sum + p * k, 0);
  $("forecast-summary").textContent =
    `customers over one horizon (${fmt(forecast.horizon_s, 0)} s): mean ${fmt(mean)}, ` +
    `P(0) = ${fmt(pmf[0])}, P(≤${pmf.length - 1}) = ${fmt(forecast.cdf[forecast.cdf.length - 1])}`;
  const kids = [svg("line", { class: "chart-axis", x1: left, y1: H - bottom, x2: W, y2: H - bottom })];
  pmf.forEach((p, k) => {
    const h = ((H - bottom - 6) * p) / max;
    const bar = svg("rect", {
      class: "chart-bar", x: left + k * bw + bw * 0.12, y: H - bottom - h, width: bw * 0.76, height: h,
      "data-count": k,
    });
    bar.appendChild(svg("title")).textContent = `P(${k}) = ${p.toFixed(4)}`;
    kids.push(bar);
    if (k % 5 === 0) {
      const t = svg("text", { x: left + (k + 0.5) * bw, y: H - 2, class: "chart-label", "text-anchor": "middle" });
      t.textContent = String(k);
      kids.push(t);
    }
  });
  const top = svg("text", { x: left - 3, y: 10, class: "chart-label", "text-anchor": "end" });
  top.textContent = max.toFixed(2);
  kids.push(top);
  chart.replaceChildren(...kids);
  chart.dataset.bars = String(pmf.length);
}

// -- the tooltip ---------------------------------------------------------------------------

function tooltipRows(title, rows) {
  const frag = document.createDocumentFragment();
  const b = document.createElement("b");
  b.textContent = title;
  const table = document.createElement("table");
  for (const [k, v] of rows) {
    const tr = table.insertRow();
    tr.insertCell().textContent = k;
    tr.insertCell().textContent = v;
  }
  frag.append(b, table);
  return frag;
}

function posteriors() {
  // The latest posteriors by id, indexed when the tooltip first needs them after an update.
  const by = state.byId;
  if (by.nodes !== state.nodes) {
    by.nodes = state.nodes;
    by.node = new Map(state.nodes.map((n) => [n.node, n]));
  }
  if (by.links !== state.links) {
    by.links = state.links;
    by.link = new Map(state.links.map((l) => [l.link, l]));
  }
  return by;
}

function nodeTooltip(id) {
  const n = posteriors().node.get(id);
  const rows = [];
  if (n) {
    rows.push(
      ["expected hails", `${fmt(n.expected_customers, 2)} per horizon`],
      ["pedestrians", `${fmt(n.rate_mean * 60, 2)} per min`],
      ["customer share", fmt(n.fraction_mean, 3)],
      ["seen", `${fmt(n.customers, 0)} customers picked up, ${fmt(n.non_customers, 0)} others`],
      ["evidence", n.evidence_age_s === null || n.evidence_age_s === undefined
        ? "none yet (the prior)" : `${ageText(n.evidence_age_s)} old`],
    );
  }
  const planned = state.plan && state.plan.vehicles ? state.plan.vehicles[id] || 0 : 0;
  rows.push(["plan", planned ? `${planned} shuttle${planned === 1 ? "" : "s"} to wait here` : "no shuttle to wait here"]);
  const here = state.fleet.filter((v) => v.node === id || v.activity_node === id);
  if (here.length) rows.push(["shuttles", here.map((v) => `${v.name}: ${describe(v)}`).join("; ")]);
  return tooltipRows(`node ${id}`, rows);
}

function linkTooltip(id) {
  const link = state.net.links[state.net.linkIndex.get(id)];
  const l = posteriors().link.get(id);
  const rows = [["kind", link.kind === "path" ? "footpath" : "street"], ["length", `${fmt(link.length, 0)} m`]];
  if (l) {
    const share = l.beta > 0 ? Math.min(1, Math.max(0, 1 - l.observed_s / l.beta)) : 1;
    rows.push(
      ["pedestrians", `${fmt(l.mean * 60, 3)} per min`],
      ["counted", `${fmt(l.pedestrians, 0)} in ${ageText(l.observed_s)} observed`],
      ["belief", `${Math.round(share * 100)}% still the prior's`],
    );
  }
  return tooltipRows(`link ${id}`, rows);
}

function installTooltip() {
  const map = $("map");
  const tip = $("tooltip");
  const hide = () => {
    if (!tip.hidden) tip.hidden = true;
    tip.dataset.for = "";
  };
  map.addEventListener("pointermove", (event) => {
    if (!state.net || map.classList.contains("dragging")) { hide(); return; }
    const node = event.target.closest("#nodes circle[data-node]");
    const link = node ? null : event.target.closest("#links line[data-link]");
    if (!node && !link) { hide(); return; }
    const key = node ? `node:${node.dataset.node}` : `link:${link.dataset.link}`;
    if (tip.dataset.for !== key) {
      tip.replaceChildren(node ? nodeTooltip(node.dataset.node) : linkTooltip(link.dataset.link));
      tip.dataset.for = key;
    }
    tip.hidden = false;
    const box = map.parentElement.getBoundingClientRect();
    let x = event.clientX - box.left + 14;
    let y = event.clientY - box.top + 14;
    if (x + tip.offsetWidth > box.width - 4) x = Math.max(4, x - tip.offsetWidth - 28);
    if (y + tip.offsetHeight > box.height - 4) y = Math.max(4, y - tip.offsetHeight - 28);
    tip.style.left = `${x}px`;
    tip.style.top = `${y}px`;
  });
  map.addEventListener("pointerleave", hide);
}

// -- zoom and pan ------------------------------------------------------------------------

function setViewBox(box) {
  state.viewBox = box;
  $("map").setAttribute("viewBox", box.join(" "));
  if (!state.viewPending) {
    state.viewPending = true;
    requestAnimationFrame(() => { state.viewPending = false; viewChanged(); });
  }
}

function placeLabels(moved) {
  // Node labels, right of each node: made when first shown, moved with the nodes' sizes only
  // while shown (a city's thousands of labels cost nothing while zoomed out).
  const net = state.net;
  if (moved) state.labelsStale = true;
  if (!net || !$("map").classList.contains("labelled")) return;
  if (state.labelEls === null) {
    const frag = document.createDocumentFragment();
    state.labelEls = net.nodes.map((node, i) => {
      const t = svg("text", { y: net.xy[i][1], dx: "0.3em", dy: "0.35em", "data-node": node.id });
      t.textContent = node.id;
      frag.appendChild(t);
      return t;
    });
    $("labels").replaceChildren(frag);
    state.labelsStale = true;
  }
  if (!state.labelsStale) return;
  state.labelsStale = false;
  state.labelEls.forEach((t, i) => t.setAttribute("x", net.xy[i][0] + state.nodeRadius[i]));
}

function viewChanged() {
  // What depends on the zoom: the labels (shown once nodes are far enough apart on screen,
  // always LABEL_PX high) and the legend's reference sizes.
  const map = $("map");
  const m = map.getScreenCTM();
  if (!m || !state.net || !m.a) return;
  state.scale = m.a;
  const labelled = state.net.spacing * state.scale >= LABEL_MIN_PX;
  map.classList.toggle("labelled", labelled);
  map.dataset.labelled = String(labelled);
  map.dataset.scale = state.scale.toFixed(4);
  const labels = $("labels");
  labels.setAttribute("font-size", (LABEL_PX / state.scale).toFixed(4));
  labels.setAttribute("stroke-width", (3 / state.scale).toFixed(4));
  placeLabels(false);
  drawSizeKey();
}

function installZoom() {
  const map = $("map");
  const toUser = (event) => {
    const m = map.getScreenCTM();
    if (!m) return null;
    const p = new DOMPoint(event.clientX, event.clientY).matrixTransform(m.inverse());
    return [p.x, p.y];
  };
  map.addEventListener("wheel", (event) => {
    if (!state.viewBox) return;
    event.preventDefault();
    const p = toUser(event);
    if (!p) return;
    const k = Math.exp(Math.sign(event.deltaY) * 0.15);
    const [x, y, w, h] = state.viewBox;
    setViewBox([p[0] - (p[0] - x) * k, p[1] - (p[1] - y) * k, w * k, h * k]);
  }, { passive: false });
  let drag = null;
  map.addEventListener("pointerdown", (event) => {
    if (event.target.closest("#nodes circle") || !state.viewBox) return;
    drag = { start: toUser(event), box: [...state.viewBox] };
    map.classList.add("dragging");
  });
  map.addEventListener("pointermove", (event) => {
    if (!drag || !drag.start) return;
    const p = toUser(event);
    if (!p) return;
    const [x, y, w, h] = state.viewBox;
    setViewBox([x - (p[0] - drag.start[0]), y - (p[1] - drag.start[1]), w, h]);
  });
  const end = () => { drag = null; map.classList.remove("dragging"); };
  map.addEventListener("pointerup", end);
  map.addEventListener("pointerleave", end);
  map.addEventListener("dblclick", () => { if (state.fitBox) setViewBox(state.fitBox); });
  new ResizeObserver(() => viewChanged()).observe(map);
}

// -- start -------------------------------------------------------------------------------

function install() {
  $("nodes").addEventListener("click", (event) => {
    const el = event.target.closest("circle[data-node]");
    if (el) selectNode(el.dataset.node);
  });
  $("node-table").tBodies[0].addEventListener("click", (event) => {
    const tr = event.target.closest("tr[data-node]");
    if (tr) selectNode(tr.dataset.node);
  });
  for (const th of $("node-table").tHead.rows[0].cells) th.addEventListener("click", () => sortBy(th));
  $("forecast-close").addEventListener("click", clearSelection);
  $("link-measure").addEventListener("change", (event) => {
    state.linkMode = event.target.value === "prior" ? "prior" : "rate";
    state.linkEls.forEach((el, i) => el.setAttribute("stroke", linkStroke(i)));
    drawLinkKey();
  });
  $("link-measure").value = state.linkMode;
  $("silent-s").textContent = ageText(SILENT_S);
  drawLinkKey();
  installZoom();
  installTooltip();
  setInterval(checkQuiet, 1000);
}

async function start() {
  install();
  for (let wait = RECONNECT_MIN_MS; ; wait = Math.min(RECONNECT_MAX_MS, wait * 2)) {
    try {
      await loadNetwork();
      break;
    } catch (err) {
      reportError(err);
      if (!err || err.status !== 401) setStatus("offline", "offline · retrying");
      await new Promise((resolve) => setTimeout(resolve, wait));
    }
  }
  connect();
}

start();
