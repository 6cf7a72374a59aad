// The live map: layout, workers, open orders and KPIs of one warehouse, updated from its WebSocket stream.
// The API key is typed into the page: REST calls send it in the X-API-Key header, the stream (a browser
// WebSocket cannot set headers) in its own ws:// URL's api_key query. It is never put in the page's URL.
//
// Routes are drawn along the aisles: the page computes the shortest paths from the layout itself, with the
// service's tie rule (docs/layouts.md): a shortest-path search from the target, expanding a node's neighbours
// left, up, right, down (by grid coordinates; by node id without them), keeping the first predecessor found.
// Fields of the real floor (a worker's status, delayed, cancelled orders) are read defensively: an absent
// field means available, not delayed, none cancelled.
"use strict";
(() => {
  const $ = (s) => document.querySelector(s);
  const SVG = "http://www.w3.org/2000/svg";
  const CELL = 34, PAD = 24, EPS = 1e-9;
  const OFFSETS = [[0, 0], [12, 0], [-12, 0], [0, 12], [0, -12], [12, 12], [-12, 12], [12, -12], [-12, -12]];
  const COLORS = { human: "#2f6fdd", agv: "#e07b1f", break: "#9aa3ad", offline: "#5f6770" };
  const ui = {
    key: "", wid: null, ws: null, layout: null, pos: new Map(), adj: [], trees: new Map(), state: null, last: null,
    selected: null, gen: 0, orderNodes: new Map(),
  };

  function el(name, attrs = {}, parent = null) {
    const e = document.createElementNS(SVG, name);
    for (const [k, v] of Object.entries(attrs)) e.setAttribute(k, v);
    if (parent) parent.appendChild(e);
    return e;
  }
  function status(text) { $("#status").textContent = text; }
  async function api(path) {
    const r = await fetch(path, { headers: { "X-API-Key": ui.key } });
    if (!r.ok) {
      let detail = r.statusText;
      try { detail = (await r.json()).detail; } catch (_) { /* not JSON */ }
      throw new Error(`${r.status} ${typeof detail === "string" ? detail : JSON.stringify(detail)}`);
    }
    return r.json();
  }
  const fmt = (x, d = 1) => (x === null || x === undefined ? "–" : Number(x).toFixed(d));
  const st = (x) => (x === null || x === undefined ? "–" : x);
  const orderId = (x) => (x !== null && typeof x === "object" ? x.order_id ?? x.id : x);

  // ------------------------------------------------------------------ shortest paths (the service's tie rule)
  function adjacency(layout) {
    const n = layout.nodes.length, byId = new Map(layout.nodes.map((nd) => [nd.id, nd]));
    const adj = Array.from({ length: n }, () => []);
    for (const [a, b, length] of layout.edges) {
      const len = length === undefined ? 1 : Number(length);
      adj[a].push([b, len]); adj[b].push([a, len]);
    }
    const rank = (u, v) => {  // left, up, right, down; by node id without coordinates
      const a = byId.get(u), b = byId.get(v);
      if ([a.row, a.col, b.row, b.col].every((x) => x !== undefined && x !== null)) {
        const dr = b.row - a.row, dc = b.col - a.col;
        return [dc < 0 ? 0 : dr < 0 ? 1 : dc > 0 ? 2 : 3, v];
      }
      return [0, v];
    };
    adj.forEach((lst, u) => lst.sort((p, q) => { const x = rank(u, p[0]), y = rank(u, q[0]); return x[0] - y[0] || x[1] - y[1]; }));
    return adj;
  }
  // A binary heap of [distance, sequence, node], smallest (distance, sequence) first.
  function heapPush(h, item) {
    h.push(item);
    for (let i = h.length - 1; i > 0;) {
      const p = (i - 1) >> 1;
      if (less(h[i], h[p])) { [h[i], h[p]] = [h[p], h[i]]; i = p; } else break;
    }
  }
  function heapPop(h) {
    const top = h[0], last = h.pop();
    if (h.length) {
      h[0] = last;
      for (let i = 0; ;) {
        const l = 2 * i + 1, r = l + 1;
        let m = i;
        if (l < h.length && less(h[l], h[m])) m = l;
        if (r < h.length && less(h[r], h[m])) m = r;
        if (m === i) break;
        [h[i], h[m]] = [h[m], h[i]]; i = m;
      }
    }
    return top;
  }
  const less = (a, b) => a[0] < b[0] || (a[0] === b[0] && a[1] < b[1]);
  // Distances to `target` and each node's next hop towards it (cached per target).
  function tree(target) {
    let t = ui.trees.get(target);
    if (t) return t;
    const n = ui.adj.length, dist = new Float64Array(n).fill(Infinity), next = new Int32Array(n).fill(-1);
    const settled = new Uint8Array(n), heap = [[0, 0, target]];
    dist[target] = 0; next[target] = target;
    let seq = 1;
    while (heap.length) {
      const [du, , u] = heapPop(heap);
      if (settled[u]) continue;
      settled[u] = 1;
      for (const [v, len] of ui.adj[u]) {
        const nd = du + len;
        if (nd < dist[v] - EPS) { dist[v] = nd; next[v] = u; heapPush(heap, [nd, seq++, v]); }
      }
    }
    t = { dist, next };
    ui.trees.set(target, t);
    return t;
  }
  // Every node of the path from a to b, both included.
  function path(a, b) {
    const out = [a];
    if (a === b) return out;
    const { next } = tree(b);
    for (let u = a; u !== b && out.length <= ui.adj.length;) { u = next[u]; out.push(u); }
    return out;
  }
  function nearestDropoff(node) {
    const drops = ui.layout.dropoffs && ui.layout.dropoffs.length ? ui.layout.dropoffs : [ui.layout.dropoff];
    let best = drops[0], bd = Infinity;
    for (const d of drops) { const x = tree(d).dist[node]; if (x < bd) { bd = x; best = d; } }  // ties: the first listed
    return best;
  }
  // The nodes a worker walks: where it stands (and the node it is heading for when between two), each stop in
  // the listed order, then the drop-off nearest the last stop (for a worker carrying orders with nothing left to
  // pick, the drop-off nearest where it stands).
  function walk(w) {
    const nodes = [w.node];
    let at = w.node;
    if (w.next_node !== null && w.next_node !== undefined && (w.to_next || 0) > EPS && w.next_node !== w.node) {
      nodes.push(w.next_node); at = w.next_node;
    }
    for (const target of [...(w.route || []).map((s) => s.node), null]) {
      const goal = target === null ? nearestDropoff(at) : target;
      nodes.push(...path(at, goal).slice(1));
      at = goal;
    }
    return nodes;
  }
  // For the console and the tests: the page's paths, to check them against the service's table.
  window.dispatchMap = {
    path: (a, b) => path(a, b),
    nextHops: (target) => Array.from(tree(target).next),
    walk: (id) => { const w = ui.state && ui.state.workers.find((x) => x.id === id); return w ? walk(w) : null; },
  };

  // ------------------------------------------------------------------ layout
  function place(layout) {
    const pos = new Map();
    const gridded = layout.nodes.every((n) => n.row !== undefined && n.col !== undefined);
    if (gridded) {
      for (const n of layout.nodes) pos.set(n.id, [PAD + n.col * CELL, PAD + n.row * CELL]);
    } else {  // an inline graph without coordinates: nodes on a circle
      const k = layout.nodes.length, r = Math.max(120, k * 6);
      layout.nodes.forEach((n, i) => pos.set(n.id, [PAD + r + r * Math.cos((2 * Math.PI * i) / k), PAD + r + r * Math.sin((2 * Math.PI * i) / k)]));
    }
    return pos;
  }
  function drawLayout() {
    const svg = $("#map");
    svg.replaceChildren();
    const xs = [...ui.pos.values()].map((p) => p[0]), ys = [...ui.pos.values()].map((p) => p[1]);
    ui.view = [Math.max(...xs) + PAD, Math.max(...ys) + PAD];
    svg.setAttribute("viewBox", `0 0 ${ui.view[0]} ${ui.view[1]}`);
    const g = el("g", { id: "layer-layout" }, svg);
    for (const [a, b] of ui.layout.edges) {
      const [x1, y1] = ui.pos.get(a), [x2, y2] = ui.pos.get(b);
      el("line", { class: "edge", x1, y1, x2, y2 }, g);
    }
    for (const n of ui.layout.nodes) {
      const [x, y] = ui.pos.get(n.id);
      const big = n.kind === "dropoff" || n.kind === "charger";
      el("rect", { class: `node ${n.kind}`, x: x - (big ? 8 : 4), y: y - (big ? 8 : 4), width: big ? 16 : 8, height: big ? 16 : 8, rx: 2, "data-node": n.id }, g);
    }
    for (const id of ["layer-routes", "layer-orders", "layer-workers", "layer-labels"]) el("g", { id }, svg);
  }

  // ------------------------------------------------------------------ the real floor, read defensively
  function slackClass(o, now) {
    const slack = o.deadline - now;
    return o.at_risk || slack < 5 ? "late" : slack < 10 ? "warn" : "ok";
  }
  function decisionsById() {
    const out = new Map();
    for (const d of (ui.last && ui.last.decisions) || []) out.set(d.worker_id, d);
    return out;
  }
  function summaryById() {
    const out = new Map();
    for (const w of (ui.last && ui.last.summary && ui.last.summary.workers) || []) out.set(w.id, w);
    return out;
  }
  // available, break or offline: the state's own field first, then the last epoch's summary and decision.
  function floor(w, dec, sum) {
    const d = dec.get(w.id) || {}, s = sum.get(w.id) || {};
    const raw = w.status ?? s.status ?? d.status ?? "available";
    return { status: raw === "break" || raw === "offline" ? raw : "available", delayed: Boolean(d.delayed ?? s.delayed ?? w.delayed), rerouted: Boolean(d.rerouted) };
  }
  // This epoch's cancellations: the summary's (or the stored request's) ids, and the answer's cancelled_on_board.
  function cancellations() {
    const m = ui.last || {}, s = m.summary || {};
    const onBoard = (m.cancelled_on_board ?? s.cancelled_on_board ?? []).map((x) => [orderId(x), (x && x.worker_id) || null]);
    const ids = new Set([...(s.cancelled ?? m.cancelled ?? (m.request && m.request.cancelled) ?? []).map(orderId)]);
    for (const [id] of onBoard) ids.delete(id);
    return { open: [...ids], onBoard };
  }

  // ------------------------------------------------------------------ labels that do not overlap
  // Where a label may sit around its anchor: [dx, dy, ax] with the box's centre at anchor + direction * distance,
  // ax shifting it sideways by its half width (above and below: also left- and right-aligned with the anchor).
  const SPOTS = [[1, 0, 0], [-1, 0, 0], [0, -1, 0], [0, 1, 0], [1, -1, 0], [-1, -1, 0], [1, 1, 0], [-1, 1, 0],
    [0, -1, 1], [0, -1, -1], [0, 1, 1], [0, 1, -1]];
  const hit = (a, b) => a[0] < b[2] && b[0] < a[2] && a[1] < b[3] && b[1] < a[3];
  // Each label in turn takes the first spot around its anchor (rings of growing distance, twelve spots each) whose
  // box overlaps no placed label and no marker; a label far from its anchor gets a leader line; none free: hidden.
  function placeLabels(items, obstacles, layer) {
    const placed = [], h = 10;
    for (const it of items) {
      const g = el("g", { class: `label ${it.cls || ""}`, "data-label": it.key }, layer);
      const t = el("text", { x: 0, y: 0 }, g);
      t.textContent = it.text;
      let w = 0;
      try { w = t.getComputedTextLength(); } catch (_) { /* not laid out */ }
      w = (w || it.text.length * 5.4) + 4;
      let box = null, far = false;
      for (let ring = 0; ring < 12 && !box; ring++) {
        const d = it.r + 2 + ring * 6;
        for (const [dx, dy, ax] of SPOTS) {
          const cx = it.x + dx * (d + w / 2) + (ax * w) / 2, cy = it.y + dy * (d + h / 2);
          const b = [cx - w / 2, cy - h / 2, cx + w / 2, cy + h / 2];
          if (b[0] < 0 || b[1] < 0 || b[2] > ui.view[0] || b[3] > ui.view[1]) continue;
          if (placed.some((p) => hit(p, b)) || obstacles.some((o) => hit(o, b))) continue;
          box = b; far = ring >= 1; break;
        }
      }
      if (!box) { g.setAttribute("display", "none"); g.classList.add("unplaced"); continue; }
      placed.push(box);
      if (far) el("line", { class: "leader", x1: it.x, y1: it.y, x2: (box[0] + box[2]) / 2, y2: (box[1] + box[3]) / 2 }, g);
      el("rect", { class: "label-bg", x: box[0], y: box[1], width: box[2] - box[0], height: h, rx: 2 }, g);
      g.appendChild(t);  // the text above its background
      t.setAttribute("x", box[0] + 2); t.setAttribute("y", box[1] + h / 2);
      if (it.color) t.style.fill = it.color;
    }
  }

  // ------------------------------------------------------------------ live state
  function render() {
    const s = ui.state;
    if (!s) return;
    const now = s.last_time ?? 0;
    const routes = $("#layer-routes"), orders = $("#layer-orders"), workers = $("#layer-workers"), labels = $("#layer-labels");
    routes.replaceChildren(); orders.replaceChildren(); workers.replaceChildren(); labels.replaceChildren();
    const dec = decisionsById(), sum = summaryById(), cancel = cancellations();
    const cancelledOnBoard = new Set(cancel.onBoard.map(([id]) => id));
    const stack = new Map(), obstacles = [], workerLabels = [], stopLabels = [], crowd = new Map();
    for (const w of s.workers) crowd.set(w.node, (crowd.get(w.node) || 0) + 1);
    for (const w of s.workers) {
      const [x, y] = ui.pos.get(w.node);
      const k = stack.get(w.node) || 0; stack.set(w.node, k + 1);
      const [dx, dy] = OFFSETS[k % OFFSETS.length];  // workers on one node side by side, smaller
      const z = crowd.get(w.node) > 1 ? 0.72 : 1;
      const f = floor(w, dec, sum);
      const away = f.status !== "available";
      const color = COLORS[away ? f.status : w.kind];
      const route = w.route || [], onboard = w.onboard || [];
      if (!away && (route.length || onboard.length)) {
        const nodes = walk(w);
        el("polyline", {
          class: "route", stroke: COLORS[w.kind], "data-worker": w.id, "data-path": nodes.join(" "),
          points: nodes.map((n) => ui.pos.get(n).join(",")).join(" "),
        }, routes);
        route.forEach((stop, i) => {
          const [sx, sy] = ui.pos.get(stop.node);
          stopLabels.push({ key: `${w.id}:${stop.order_id}`, text: `${i + 1}·${stop.order_id}`, x: sx, y: sy, r: 6, cls: "stop", color: COLORS[w.kind] });
        });
      }
      const cls = ["worker", w.kind, f.status !== "available" ? f.status : "", f.delayed ? "delayed" : "", ui.selected === w.id ? "sel" : ""];
      const g = el("g", {
        class: cls.filter(Boolean).join(" "), "data-id": w.id, "data-node": w.node, "data-status": f.status,
        "data-delayed": f.delayed, transform: `translate(${x + dx},${y + dy})${z < 1 ? ` scale(${z})` : ""}`,
      }, workers);
      if (f.delayed) el("circle", { class: "delay-ring", r: 11.5 }, g);
      if (w.kind === "agv") el("rect", { class: "body", x: -8, y: -8, width: 16, height: 16, rx: 3, fill: color }, g);
      else el("circle", { class: "body", r: 8, fill: color }, g);
      if (f.status === "break") {  // a pause sign
        el("rect", { class: "icon", x: -3.5, y: -4, width: 2.5, height: 8 }, g); el("rect", { class: "icon", x: 1, y: -4, width: 2.5, height: 8 }, g);
      } else if (f.status === "offline") {  // a cross
        el("path", { class: "icon-line", d: "M-4,-4L4,4M4,-4L-4,4" }, g);
      }
      if (w.kind === "agv") {
        el("rect", { class: "battery-bg", x: -8, y: 10, width: 16, height: 3 }, g);
        el("rect", { class: `battery${w.battery < 20 ? " low" : ""}`, x: -8, y: 10, width: (16 * Math.max(0, Math.min(100, w.battery))) / 100, height: 3 }, g);
      }
      if (f.delayed) { el("circle", { class: "badge delayed", cx: 8, cy: -8, r: 4.5 }, g); const b = el("text", { class: "badge-text", x: 8, y: -8 }, g); b.textContent = "!"; }
      const dropped = onboard.filter((o) => cancelledOnBoard.has(o));
      for (const [id, wid] of cancel.onBoard) if (wid === w.id && !dropped.includes(id)) dropped.push(id);
      if (dropped.length) { el("circle", { class: "badge cancelled", cx: -8, cy: -8, r: 4.5 }, g); const b = el("text", { class: "badge-text", x: -8, y: -8 }, g); b.textContent = "×"; }
      const title = el("title", {}, g);
      title.textContent = `${w.id} (${w.kind}, ${f.status}${f.delayed ? ", delayed" : ""}${f.rerouted ? ", rerouted" : ""}) node ${w.node}, `
        + `battery ${fmt(w.battery)}%, carrying ${onboard.length}, ${route.length} pick-up(s)${dropped.length ? `, cancelled on board: ${dropped.join(", ")}` : ""}`;
      g.addEventListener("click", () => select(w.id));
      const box = [x + dx - 9 * z, y + dy - 9 * z, x + dx + 9 * z, y + dy + (w.kind === "agv" ? 14 : 9) * z];
      obstacles.push(box);
      workerLabels.push({ key: w.id, text: away ? `${w.id} · ${f.status}` : w.id, x: x + dx, y: y + dy, r: 9 * z, cls: `worker-label ${f.status}` });
    }
    for (const o of s.open_orders.filter((o) => o.status === "assigned")) {
      const [x, y] = ui.pos.get(o.node);
      const c = slackClass(o, now);
      const d = el("rect", { class: `order ${c}`, x: x - 4, y: y - 4, width: 8, height: 8, transform: `rotate(45 ${x} ${y})`, "data-order": o.id }, orders);
      d.setAttribute("fill", { ok: "#4caf50", warn: "#f0a30a", late: "#d9342b" }[c]);
      obstacles.push([x - 6, y - 6, x + 6, y + 6]);
    }
    const cancelLabels = [];
    for (const id of cancel.open) {  // cancelled before its pick: a cross where it was
      const node = ui.orderNodes.get(id);
      if (node === undefined || !ui.pos.has(node)) continue;
      const [x, y] = ui.pos.get(node);
      el("path", { class: "cancelled-order", d: `M${x - 4},${y - 4}L${x + 4},${y + 4}M${x + 4},${y - 4}L${x - 4},${y + 4}`, "data-cancelled": id }, orders);
      cancelLabels.push({ key: `x:${id}`, text: `${id} cancelled`, x, y, r: 6, cls: "cancelled" });
    }
    placeLabels([...workerLabels, ...stopLabels, ...cancelLabels], obstacles, labels);

    const wt = $("#workers tbody");
    wt.replaceChildren(...s.workers.map((w) => {
      const tr = document.createElement("tr");
      tr.dataset.id = w.id;
      const f = floor(w, dec, sum);
      tr.className = [ui.selected === w.id ? "sel" : "", f.status !== "available" ? "away" : ""].filter(Boolean).join(" ");
      const d = dec.get(w.id);
      const floorText = [f.status, f.delayed ? "delayed" : "", f.rerouted ? "rerouted" : ""].filter(Boolean).join(", ");
      const cells = [w.id, w.kind, floorText, w.kind === "agv" ? `${fmt(w.battery)}%${w.charging ? " ⚡" : ""}` : "–",
        `${(w.onboard || []).length}+${(w.route || []).length}`, d ? d.action : "–", (w.route || []).map((x) => `${x.order_id}@${x.node}`).join(" → ") || "idle"];
      for (const c of cells) { const td = document.createElement("td"); td.textContent = c; tr.appendChild(td); }
      tr.addEventListener("click", () => select(w.id));
      return tr;
    }));
    const ot = $("#orders tbody");
    ot.replaceChildren(...s.open_orders.map((o) => {
      const tr = document.createElement("tr");
      for (const c of [o.id, o.node, `${fmt(o.deadline - now)} min`, o.worker_id || "–", o.status + (o.at_risk ? " (at risk)" : "")]) {
        const td = document.createElement("td"); td.textContent = c; tr.appendChild(td);
      }
      tr.className = slackClass(o, now) === "late" ? "risk" : "";
      return tr;
    }));
    const cl = $("#cancelled");
    const items = [...cancel.open.map((id) => `${id}`), ...cancel.onBoard.map(([id, wid]) => {
      const holder = wid || (s.workers.find((w) => (w.onboard || []).includes(id)) || {}).id;
      return `${id} (on board${holder ? ` ${holder}` : ""}: back at the drop-off)`;
    })];
    cl.textContent = items.length ? `Cancelled this epoch: ${items.join("; ")}` : "";
    cl.hidden = !items.length;
    if (ui.selected) showExplain(ui.selected);
  }
  function kpis(m) {
    const e = ui.last;
    const items = [
      ["epoch", st(ui.state?.last_epoch)], ["orders seen", m.orders_seen], ["filled", m.orders_delivered],
      ["late", m.orders_late], ["fallbacks", m.fallbacks], ["decision ms", e && e.solve ? fmt(e.solve.solve_ms) : "–"],
      ["open", m.orders_open], ["rejected", m.orders_rejected], ["at risk", m.orders_at_risk],
    ];
    $("#kpis").replaceChildren(...items.map(([name, v]) => {
      const d = document.createElement("div"); d.className = "kpi"; d.dataset.kpi = name;
      const b = document.createElement("b"); b.textContent = v ?? "–";
      const sp = document.createElement("span"); sp.textContent = name;
      d.append(b, sp); return d;
    }));
  }

  function select(id) {
    ui.selected = ui.selected === id ? null : id;
    render();
    if (!ui.selected) $("#explain").hidden = true;
  }
  function showExplain(id) {
    const box = $("#explain");
    const ex = ui.last && ui.last.explanation;
    box.replaceChildren();
    const h = document.createElement("h2"); h.textContent = `Why ${id}?`; box.appendChild(h);
    const w = ex && ex.workers && ex.workers.find((x) => x.worker_id === id);
    if (!w) {
      const p = document.createElement("p");
      p.textContent = ex ? "no explanation for this worker" : "this epoch was answered without explain=true: no explanation recorded";
      box.appendChild(p);
    } else {
      const rows = [["chosen", w.chosen], ...w.alternatives.map((a) => ["alternative", a])];
      const t = document.createElement("table");
      t.innerHTML = "<thead><tr><th></th><th>action</th><th>orders</th><th>immediate</th><th>value</th><th>total</th></tr></thead>";
      const tb = document.createElement("tbody");
      for (const [label, a] of rows) {
        const tr = document.createElement("tr");
        for (const c of [label, a.action, (a.order_ids || []).join(", ") || "–", fmt(a.immediate, 2), fmt(a.value, 2), fmt(a.score, 2)]) {
          const td = document.createElement("td"); td.textContent = c; tr.appendChild(td);
        }
        tb.appendChild(tr);
      }
      t.appendChild(tb); box.appendChild(t);
    }
    if (ex && ex.unassigned && ex.unassigned.length) {
      const p = document.createElement("p");
      p.textContent = "Left unassigned: " + ex.unassigned.map((u) => `${u.order_id} (${String(u.reason).replaceAll("_", " ")})`).join("; ");
      box.appendChild(p);
    }
    box.hidden = false;
  }

  // ------------------------------------------------------------------ data flow
  async function refresh(gen) {
    const [state, metrics] = await Promise.all([api(`/v1/warehouses/${ui.wid}/state`), api(`/v1/warehouses/${ui.wid}/metrics`)]);
    if (gen !== ui.gen) return;  // another warehouse was selected meanwhile
    if (!ui.last && state.last_epoch !== null && state.last_epoch !== undefined) {
      // opened mid-day: the last answer (statuses, delays, cancellations) until the stream sends the next one
      const rec = await api(`/v1/warehouses/${ui.wid}/epochs/${state.last_epoch}`);
      if (gen !== ui.gen) return;
      if (!ui.last) ui.last = { ...rec.response, request: rec.request };
    }
    for (const o of state.open_orders) ui.orderNodes.set(o.id, o.node);  // where a later cancellation is drawn
    ui.state = state;
    render();
    kpis(metrics);
    status(`live · ${ui.wid} · epoch ${st(state.last_epoch)}`);
  }
  async function open(wid) {
    const gen = ++ui.gen;
    if (ui.ws) { ui.ws.onclose = null; ui.ws.close(); ui.ws = null; }
    ui.wid = wid; ui.last = null; ui.selected = null; ui.state = null; ui.orderNodes = new Map();
    $("#explain").hidden = true;
    ui.layout = await api(`/v1/warehouses/${wid}/layout`);
    if (gen !== ui.gen) return;
    ui.pos = place(ui.layout);
    ui.adj = adjacency(ui.layout);
    ui.trees = new Map();
    drawLayout();
    await refresh(gen);
    listen(wid, gen, null);
  }
  // The stream of the selected warehouse. Behind a load balancer any replica serves it (each sends every
  // epoch); a dropped connection (a replica restarting, an idle timeout) reconnects and resumes after the
  // last epoch seen (?from_epoch=), so no epoch is missed or shown twice.
  const FINAL = new Set([1000, 1001, 1008, 4404, 4422]);  // closed on purpose: deleted, refused, bad input
  function listen(wid, gen, fromEpoch) {
    const proto = location.protocol === "https:" ? "wss" : "ws";
    const resume = fromEpoch === null ? "" : `&from_epoch=${fromEpoch}`;
    const ws = new WebSocket(`${proto}://${location.host}/v1/warehouses/${encodeURIComponent(wid)}/stream?api_key=${encodeURIComponent(ui.key)}${resume}`);
    ui.ws = ws;
    let next = fromEpoch;
    const again = () => refresh(gen).catch((e) => status(String(e)));
    ws.onmessage = (ev) => {
      const msg = JSON.parse(ev.data);
      if (msg.type === "epoch") {
        ui.last = msg; next = msg.epoch + 1; again();
      } else if (msg.type === "fleet") {
        again();  // a worker added, replaced or removed: re-read the fleet
      } else if (msg.type === "hello") {
        if (next === null) next = msg.last_epoch === null ? 0 : msg.last_epoch + 1;
        if (ui.state && msg.last_epoch !== ui.state.last_epoch) again();  // an epoch answered between the first read and the subscription
      }
    };
    ws.onclose = (ev) => {
      if (gen !== ui.gen) return;
      status(`stream closed (${ev.code}${ev.reason ? ": " + ev.reason : ""})${FINAL.has(ev.code) ? "" : ", reconnecting"}`);
      if (!FINAL.has(ev.code)) setTimeout(() => { if (gen === ui.gen) listen(wid, gen, next); }, 1000);
    };
  }
  async function connect(ev) {
    ev.preventDefault();
    ui.key = $("#key").value.trim();
    sessionStorage.setItem("dispatch-key", ui.key);
    try {
      const list = await api("/v1/warehouses?limit=500");
      const sel = $("#warehouse");
      sel.replaceChildren(...list.items.map((w) => { const o = document.createElement("option"); o.value = w.id; o.textContent = `${w.id} (${w.policy})`; return o; }));
      sel.disabled = list.items.length === 0;
      if (!list.items.length) { status("connected: no warehouse yet"); return; }
      await open(sel.value);
    } catch (e) { status(`cannot connect: ${e.message}`); }
  }
  $("#connect").addEventListener("submit", connect);
  $("#warehouse").addEventListener("change", (ev) => open(ev.target.value).catch((e) => status(String(e))));
  const saved = sessionStorage.getItem("dispatch-key");
  if (saved) $("#key").value = saved;
})();
