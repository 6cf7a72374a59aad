// The live map: layout, workers, open orders and KPIs of one warehouse, updated from its WebSocket stream.
// The API key is typed into the page: REST calls send it in the X-API-Key header, the stream (a browser
// WebSocket cannot set headers) in its own ws:// URL's api_key query. It is never put in the page's URL.
"use strict";
(() => {
  const $ = (s) => document.querySelector(s);
  const SVG = "http://www.w3.org/2000/svg";
  const CELL = 34, PAD = 24;
  const OFFSETS = [[0, 0], [11, 0], [-11, 0], [0, 11], [0, -11], [11, 11], [-11, 11], [11, -11], [-11, -11]];
  const ui = { key: "", wid: null, ws: null, layout: null, pos: new Map(), state: null, last: null, selected: null, gen: 0 };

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
    svg.setAttribute("viewBox", `0 0 ${Math.max(...xs) + PAD} ${Math.max(...ys) + PAD}`);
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
    el("g", { id: "layer-routes" }, svg);
    el("g", { id: "layer-orders" }, svg);
    el("g", { id: "layer-workers" }, svg);
  }

  // ------------------------------------------------------------------ live state
  function slackClass(o, now) {
    const slack = o.deadline - now;
    return o.at_risk || slack < 5 ? "late" : slack < 10 ? "warn" : "ok";
  }
  function decisionsById() {
    const out = new Map();
    for (const d of (ui.last && ui.last.decisions) || []) out.set(d.worker_id, d);
    return out;
  }
  function render() {
    const st = ui.state;
    if (!st) return;
    const now = st.last_time ?? 0;
    const routes = $("#layer-routes"), orders = $("#layer-orders"), workers = $("#layer-workers");
    routes.replaceChildren(); orders.replaceChildren(); workers.replaceChildren();
    const dec = decisionsById();
    const stack = new Map();
    for (const w of st.workers) {
      const [x, y] = ui.pos.get(w.node);
      const k = stack.get(w.node) || 0; stack.set(w.node, k + 1);
      const [dx, dy] = OFFSETS[k % OFFSETS.length];  // workers on one node side by side
      const color = w.kind === "agv" ? "#e07b1f" : "#2f6fdd";
      if (w.route.length) {
        const pts = [[x, y], ...w.route.map((s) => ui.pos.get(s.node)), ui.pos.get(ui.layout.dropoff)];
        el("polyline", { class: "route", stroke: color, points: pts.map((p) => p.join(",")).join(" "), "data-worker": w.id }, routes);
      }
      const g = el("g", { class: `worker ${w.kind}${ui.selected === w.id ? " sel" : ""}`, "data-id": w.id, "data-node": w.node, transform: `translate(${x + dx},${y + dy})` }, workers);
      if (w.kind === "agv") el("rect", { class: "body", x: -8, y: -8, width: 16, height: 16, rx: 3, fill: color }, g);
      else el("circle", { r: 8, fill: color }, g);
      const t = el("text", {}, g); t.textContent = w.id.slice(-2);
      if (w.kind === "agv") {
        el("rect", { class: "battery-bg", x: -8, y: 10, width: 16, height: 3 }, g);
        el("rect", { class: `battery${w.battery < 20 ? " low" : ""}`, x: -8, y: 10, width: (16 * w.battery) / 100, height: 3 }, g);
      }
      const title = el("title", {}, g);
      title.textContent = `${w.id} (${w.kind}) node ${w.node}, battery ${fmt(w.battery)}%, carrying ${w.onboard.length}, ${w.route.length} pick-up(s)`;
      g.addEventListener("click", () => select(w.id));
    }
    for (const o of st.open_orders.filter((o) => o.status === "assigned")) {
      const [x, y] = ui.pos.get(o.node);
      const d = el("rect", { class: `order ${slackClass(o, now)}`, x: x - 4, y: y - 4, width: 8, height: 8, transform: `rotate(45 ${x} ${y})`, "data-order": o.id }, orders);
      d.setAttribute("fill", { ok: "#4caf50", warn: "#f0a30a", late: "#d9342b" }[slackClass(o, now)]);
    }
    const wt = $("#workers tbody");
    wt.replaceChildren(...st.workers.map((w) => {
      const tr = document.createElement("tr");
      tr.dataset.id = w.id;
      if (ui.selected === w.id) tr.className = "sel";
      const d = dec.get(w.id);
      const cells = [w.id, w.kind, w.kind === "agv" ? `${fmt(w.battery)}%${w.charging ? " ⚡" : ""}` : "–", `${w.onboard.length}+${w.route.length}`,
        d ? d.action : "–", w.route.map((s) => `${s.order_id}@${s.node}`).join(" → ") || "idle"];
      for (const c of cells) { const td = document.createElement("td"); td.textContent = c; tr.appendChild(td); }
      tr.addEventListener("click", () => select(w.id));
      return tr;
    }));
    const ot = $("#orders tbody");
    ot.replaceChildren(...st.open_orders.map((o) => {
      const tr = document.createElement("tr");
      for (const c of [o.id, o.node, `${fmt(o.deadline - now)} min`, o.worker_id || "–", o.status + (o.at_risk ? " (at risk)" : "")]) {
        const td = document.createElement("td"); td.textContent = c; tr.appendChild(td);
      }
      tr.className = slackClass(o, now) === "late" ? "risk" : "";
      return tr;
    }));
    if (ui.selected) showExplain(ui.selected);
  }
  function kpis(m) {
    const e = ui.last;
    const items = [
      ["epoch", st(ui.state?.last_epoch)], ["orders seen", m.orders_seen], ["filled", m.orders_delivered],
      ["late", m.orders_late], ["fallbacks", m.fallbacks], ["decision ms", e ? fmt(e.solve.solve_ms) : "–"],
      ["open", m.orders_open], ["rejected", m.orders_rejected], ["at risk", m.orders_at_risk],
    ];
    $("#kpis").replaceChildren(...items.map(([name, v]) => {
      const d = document.createElement("div"); d.className = "kpi"; d.dataset.kpi = name;
      const b = document.createElement("b"); b.textContent = v ?? "–";
      const s = document.createElement("span"); s.textContent = name;
      d.append(b, s); return d;
    }));
  }
  const st = (x) => (x === null || x === undefined ? "–" : x);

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
      p.textContent = "Left unassigned: " + ex.unassigned.map((u) => `${u.order_id} (${u.reason.replaceAll("_", " ")})`).join("; ");
      box.appendChild(p);
    }
    box.hidden = false;
  }

  // ------------------------------------------------------------------ data flow
  async function refresh(gen) {
    const [state, metrics] = await Promise.all([api(`/v1/warehouses/${ui.wid}/state`), api(`/v1/warehouses/${ui.wid}/metrics`)]);
    if (gen !== ui.gen) return;  // another warehouse was selected meanwhile
    ui.state = state;
    render();
    kpis(metrics);
    status(`live · ${ui.wid} · epoch ${st(state.last_epoch)}`);
  }
  async function open(wid) {
    const gen = ++ui.gen;
    if (ui.ws) { ui.ws.onclose = null; ui.ws.close(); ui.ws = null; }
    ui.wid = wid; ui.last = null; ui.selected = null; ui.state = null;
    $("#explain").hidden = true;
    ui.layout = await api(`/v1/warehouses/${wid}/layout`);
    if (gen !== ui.gen) return;
    ui.pos = place(ui.layout);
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
    ws.onmessage = (ev) => {
      const msg = JSON.parse(ev.data);
      if (msg.type === "hello" && next === null) next = msg.last_epoch === null ? 0 : msg.last_epoch + 1;
      if (msg.type === "epoch") { ui.last = msg; next = msg.epoch + 1; refresh(gen).catch((e) => status(String(e))); }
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
