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

const POLL_MS = 2000;
const FLEET_MIN_MS = 400;
const HAILS_MIN_MS = 2000;
const TABLE_MIN_MS = 1000;
const RECONNECT_MIN_MS = 500;
const RECONNECT_MAX_MS = 10000;
const LEVELS = 50; // colour steps of the link uncertainty ramp
const LOW = [220, 214, 208];
const HIGH = [128, 0, 0];
const PALETTE = [
  "#1f77b4", "#d62728", "#2ca02c", "#9467bd", "#ff7f0e",
  "#17becf", "#e377c2", "#8c564b", "#bcbd22", "#393b79",
];
const SVG_NS = "http://www.w3.org/2000/svg";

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
const $ = (id) => document.getElementById(id);

const state = {
  net: null, // {id, name, nodes, links, nodeIndex, linkIndex, xy, spacing}
  linkEls: [],
  nodeEls: [],
  linkLevel: [],
  nodeRadius: [],
  nodeRows: new Map(),
  rowOrder: [],
  nodes: [],
  links: [],
  plan: null,
  selected: null,
  sort: { key: "expected_customers", dir: -1, text: false },
  fleetKey: "",
  revision: -1,
  updates: 0,
  pending: null,
  loadingNetwork: null,
  viewBox: null,
  fitBox: null,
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
  // once afterwards (so the last call is never lost).
  let last = 0;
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

// -- the status badge and the connection -------------------------------------------------

function setStatus(mode, text) {
  const badge = $("status");
  badge.dataset.state = mode;
  badge.textContent = text;
  document.body.dataset.status = mode;
}

const conn = { ws: null, backoff: RECONNECT_MIN_MS, pollTimer: null, reconnectTimer: null };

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
      if (document.body.dataset.status !== "refused") setStatus("polling", "connection lost · polling");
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
  setViewBox(state.fitBox);
  map.style.setProperty("--link-width", data.nodes.length > 200 ? "1px" : "2.5px");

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
      x1: x1 - ox, y1: y1 - oy, x2: x2 - ox, y2: y2 - oy,
      stroke: levelColour(LEVELS), "data-link": link.id, "data-level": LEVELS,
    });
    el.appendChild(svg("title")).textContent = link.id;
    linkFrag.appendChild(el);
    return el;
  });
  state.linkLevel = data.links.map(() => LEVELS);
  $("links").replaceChildren(linkFrag);

  const nodeFrag = document.createDocumentFragment();
  const r0 = nodeRadius(0);
  state.nodeEls = data.nodes.map((node, i) => {
    const el = svg("circle", { cx: xy[i][0], cy: xy[i][1], r: r0, "data-node": node.id });
    el.appendChild(svg("title")).textContent = node.id;
    nodeFrag.appendChild(el);
    return el;
  });
  state.nodeRadius = data.nodes.map(() => r0);
  $("nodes").replaceChildren(nodeFrag);

  buildNodeTable(data.nodes);
  state.fleetKey = "";
  state.selected = null;
  $("forecast-panel").hidden = true;
  map.dataset.nodesDrawn = String(state.nodeEls.length);
  map.dataset.linksDrawn = String(state.linkEls.length);
  map.dataset.network = String(data.id);
  map.dataset.drawMs = (performance.now() - started).toFixed(1);
  $("network-name").textContent = `${data.name} · ${data.nodes.length} nodes · ${data.links.length} links`;
}

function nodeRadius(share) {
  // `share` in [0, 1]: this node's expected customers relative to the largest.
  const s = state.net.spacing;
  return +(s * (0.05 + 0.17 * Math.sqrt(share))).toFixed(3);
}

function levelColour(level) {
  const t = level / LEVELS;
  const c = LOW.map((lo, i) => Math.round(lo + (HIGH[i] - lo) * t));
  return `rgb(${c[0]},${c[1]},${c[2]})`;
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

  // A link's shade is the share of its rate belief that is still the prior's: the prior's
  // weight beta_0 = beta - observed_s over the posterior's beta (dark: never observed; pale:
  // well observed).  Unlike the variance it falls with every observation, whatever the prior.
  for (const l of message.links) {
    const i = net.linkIndex.get(l.link);
    const share = l.beta > 0 ? Math.min(1, Math.max(0, 1 - l.observed_s / l.beta)) : 1;
    const level = Math.round(share * LEVELS);
    if (level !== state.linkLevel[i]) {
      state.linkLevel[i] = level;
      const el = state.linkEls[i];
      el.setAttribute("stroke", levelColour(level));
      el.dataset.level = String(level);
    }
  }

  let maxExpected = 0;
  for (const n of message.nodes) if (n.expected_customers > maxExpected) maxExpected = n.expected_customers;
  for (const n of message.nodes) {
    const i = net.nodeIndex.get(n.node);
    const r = nodeRadius(maxExpected > 0 ? n.expected_customers / maxExpected : 0);
    if (r !== state.nodeRadius[i]) {
      state.nodeRadius[i] = r;
      state.nodeEls[i].setAttribute("r", r);
    }
  }

  renderPlan(message.plan, message.clock);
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

function renderPlan(plan, clock) {
  const rows = [
    ["planner", plan.planner],
    ["forgetting", plan.half_life_s === null || plan.half_life_s === undefined
      ? "off (never forgets)" : `half-life ${ageText(plan.half_life_s)}`],
    ["eta", plan.eta === null ? "–" : plan.eta],
    ["horizon", `${plan.horizon} (${fmt(plan.horizon_start, 0)}–${fmt(plan.horizon_end, 0)} s)`],
    ["objective", fmt(plan.objective)],
    ["computed in", `${fmt(plan.compute_ms, 1)} ms`],
  ];
  const dl = $("plan");
  dl.replaceChildren(...rows.flatMap(([k, v]) => {
    const dt = document.createElement("dt");
    const dd = document.createElement("dd");
    dt.textContent = k;
    dd.textContent = String(v);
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
  if (typeof clock === "number") $("clock").textContent = `clock ${fmt(clock, 1)} s`;
}

// -- the fleet ---------------------------------------------------------------------------

const refreshFleet = throttled(async () => {
  const fleet = await api("/v1/dashboard/fleet");
  const key = JSON.stringify(fleet);
  if (key === state.fleetKey || !state.net) return;
  state.fleetKey = key;
  drawFleet(fleet);
}, FLEET_MIN_MS);

function nodePoint(id) {
  const i = state.net.nodeIndex.get(id);
  return i === undefined ? null : state.net.xy[i];
}

function drawFleet(fleet) {
  const net = state.net;
  const s = net.spacing;
  const routes = document.createDocumentFragment();
  const marks = document.createDocumentFragment();
  const items = [];
  const waiting = new Map(); // vehicles drawn waiting at each node so far: rings nest
  fleet.forEach((v, k) => {
    const colour = PALETTE[k % PALETTE.length];
    const at = v.x !== null && v.y !== null ? [v.x, -v.y] : v.node ? nodePoint(v.node) : null;
    let what = "no position yet";
    if (v.state === "serving" || v.kind === "serve") {
      what = "serving";
    } else if (v.kind === "wait" && v.target) {
      what = `waiting at ${v.target}`;
      const p = nodePoint(v.target);
      if (p) {
        const nth = waiting.get(v.target) ?? 0;
        waiting.set(v.target, nth + 1);
        routes.appendChild(svg("circle", {
          class: "ring", cx: p[0], cy: p[1], r: s * (0.26 + 0.07 * nth), stroke: colour,
          "data-vehicle": v.id,
        }));
        if (at) {
          routes.appendChild(svg("line", {
            class: "wait-line", x1: at[0], y1: at[1], x2: p[0], y2: p[1], stroke: colour,
          }));
        }
      }
    } else if (v.kind === "route" && v.route.length) {
      what = `exploring ${v.route.length} links`;
      const points = [];
      for (const id of v.route) {
        const i = net.linkIndex.get(id);
        if (i === undefined) continue;
        const link = net.links[i];
        if (!points.length) points.push(nodePoint(link.origin));
        points.push(nodePoint(link.destination));
      }
      if (points.length > 1) {
        routes.appendChild(svg("polyline", {
          points: points.map((p) => `${p[0]},${p[1]}`).join(" "), stroke: colour,
          "data-vehicle": v.id,
        }));
        const [cx, cy] = points[0];
        const d = s * 0.22;
        routes.appendChild(svg("path", {
          class: "cross", d: `M${cx - d},${cy - d}L${cx + d},${cy + d}M${cx - d},${cy + d}L${cx + d},${cy - d}`,
          stroke: colour,
        }));
      }
    } else if (v.kind === "idle") {
      what = at ? "no order yet" : "no position yet";
    }
    if (at) {
      const serving = what === "serving";
      const r = s * 0.14;
      const mark = serving
        ? svg("rect", {
          x: at[0] - r, y: at[1] - r, width: 2 * r, height: 2 * r,
          transform: `rotate(45 ${at[0]} ${at[1]})`,
        })
        : svg("circle", { cx: at[0], cy: at[1], r });
      mark.setAttribute("class", serving ? "vehicle serving" : "vehicle");
      mark.setAttribute("fill", colour);
      mark.dataset.vehicle = v.id;
      mark.dataset.kind = serving ? "serve" : v.kind;
      mark.appendChild(svg("title")).textContent = `${v.name} (${v.id}): ${what}`;
      marks.appendChild(mark);
    }
    const li = document.createElement("li");
    li.innerHTML = '<span class="chip"></span><span class="name"></span><span class="muted"></span>';
    li.children[0].style.background = colour;
    li.children[1].textContent = v.name;
    // An explorer keeps its route across horizons (it gets a new one when it has driven it):
    // only a wait order from an earlier horizon is out of date.
    const stale = state.plan && v.horizon !== null && v.horizon < state.plan.horizon
      && v.kind !== "route";
    li.children[2].textContent = stale ? `${what} (order of horizon ${v.horizon})` : what;
    li.title = v.id;
    items.push(li);
  });
  $("routes").replaceChildren(routes);
  $("vehicles").replaceChildren(marks);
  $("fleet").replaceChildren(...items);
  $("fleet-count").textContent = `(${fleet.length})`;
  $("map").dataset.vehicles = String(fleet.length);
}

// -- hails served ------------------------------------------------------------------------

const refreshHails = throttled(async () => {
  drawHails(await api("/v1/dashboard/hails"));
}, HAILS_MIN_MS);

function drawHails(points) {
  const chart = $("hails-chart");
  const [W, H, left, bottom] = [320, 110, 22, 14];
  const total = points.reduce((sum, p) => sum + p.served, 0);
  $("hails-total").textContent = `(${total} in all)`;
  if (!points.length) {
    const t = svg("text", { x: W / 2, y: H / 2, "text-anchor": "middle", class: "chart-label" });
    t.textContent = "no hail served yet";
    chart.replaceChildren(t);
    return;
  }
  const first = points[0].horizon;
  const span = Math.max(points[points.length - 1].horizon - first + 1, 12);
  const max = Math.max(...points.map((p) => p.served));
  const bw = (W - left) / span;
  const kids = [
    svg("line", { class: "chart-axis", x1: left, y1: H - bottom, x2: W, y2: H - bottom }),
  ];
  for (const p of points) {
    const h = ((H - bottom - 4) * p.served) / max;
    const bar = svg("rect", {
      class: "chart-bar", x: left + (p.horizon - first) * bw + bw * 0.1, y: H - bottom - h,
      width: Math.max(bw * 0.8, 0.5), height: h,
    });
    bar.appendChild(svg("title")).textContent = `horizon ${p.horizon} (from ${p.horizon_start} s): ${p.served}`;
    kids.push(bar);
  }
  const label = (x, y, text, anchor = "start") => {
    const t = svg("text", { x, y, class: "chart-label", "text-anchor": anchor });
    t.textContent = text;
    return t;
  };
  kids.push(label(left - 3, 10, String(max), "end"), label(left - 3, H - bottom, "0", "end"));
  kids.push(label(left, H - 2, `horizon ${first}`), label(W, H - 2, `${first + span - 1}`, "end"));
  chart.replaceChildren(...kids);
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

// -- a node's forecast -------------------------------------------------------------------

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
  $("forecast-node").textContent = id;
  $("forecast-panel").hidden = false;
  $("forecast-chart").replaceChildren();
  refreshForecast();
}

const refreshForecast = throttled(async () => {
  const id = state.selected;
  if (id === null) return;
  const forecast = await api(`/v1/nodes/${encodeURIComponent(id)}/forecast?max_count=20`);
  if (state.selected === id) drawForecast(forecast);
}, 1000);

// A duration in seconds as an operator reads it: "45 s", "12 min", "3.5 h".
function ageText(s) {
  if (s < 90) return `${fmt(s, 0)} s`;
  if (s < 5400) return `${fmt(s / 60, 0)} min`;
  return `${fmt(s / 3600, 1)} h`;
}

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

// -- zoom and pan ------------------------------------------------------------------------

function setViewBox(box) {
  state.viewBox = box;
  $("map").setAttribute("viewBox", box.join(" "));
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
  $("forecast-close").addEventListener("click", () => {
    if (state.selected !== null) {
      state.nodeEls[state.net.nodeIndex.get(state.selected)]?.classList.remove("selected");
      state.nodeRows.get(state.selected)?.classList.remove("selected");
    }
    state.selected = null;
    $("forecast-panel").hidden = true;
  });
  installZoom();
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
