"""The live map in a real browser: Playwright driving the distribution's headless Chromium against uvicorn."""

from __future__ import annotations

import os
import random
import shutil
from collections.abc import Iterator
from pathlib import Path
from typing import Any

import httpx
import pytest
from ops_helpers import API_KEY, Replica, warehouse_body

from app.domain.layout import Layout

CHROMIUM_CANDIDATES = ("/usr/bin/chromium", "/usr/bin/chromium-browser")
LAUNCH_ARGS = [
    "--headless",
    "--no-sandbox",
    "--disable-gpu",
    "--disable-quic",
    "--no-first-run",
    "--disable-background-networking",
    "--disable-component-update",
    "--disable-sync",
    "--disable-dev-shm-usage",
]
SCREENSHOT_ENV = "DISPATCH_TEST_SCREENSHOT"  # tests only: also save the screenshot there (docs/img/dashboard.png)


def _chromium() -> str | None:
    for path in CHROMIUM_CANDIDATES:
        if os.access(path, os.X_OK):
            return path
    found = shutil.which("chromium")
    return found


@pytest.fixture(scope="module")
def browser() -> Iterator[Any]:
    """Headless Chromium under Playwright (never a downloaded browser); skips, saying why, when either is missing."""
    exe = _chromium()
    if exe is None:
        pytest.skip("no Chromium at /usr/bin/chromium: install the distribution's chromium package")
    try:
        from playwright.sync_api import sync_playwright
    except ImportError:
        pytest.skip("playwright is not installed (pip install playwright)")
    with sync_playwright() as pw:
        b = pw.chromium.launch(executable_path=exe, args=LAUNCH_ARGS, headless=True)
        try:
            yield b
        finally:
            b.close()


@pytest.fixture(scope="module")
def served(tmp_path_factory: pytest.TempPathFactory) -> Iterator[Replica]:
    """One service for the module's pages (deciding in threads: the page is under test, not the decision processes)."""
    db = tmp_path_factory.mktemp("map") / "map.db"
    srv = Replica(f"sqlite:///{db}", DISPATCH_DECISION_MODE="thread").start()
    try:
        yield srv
    finally:
        srv.stop()


@pytest.fixture
def replica(served: Replica) -> Iterator[Replica]:
    """The module's service with no warehouse, as a fresh one starts (each test's warehouses are deleted after it)."""
    with served.client() as c:
        assert c.get("/v1/warehouses").json()["items"] == [], "a previous test left warehouses behind"
    yield served
    with served.client() as c:
        for wh in c.get("/v1/warehouses").json()["items"]:
            assert c.delete(f"/v1/warehouses/{wh['id']}").status_code == 204


def _positions(page: Any) -> dict[str, tuple[str, str]]:
    return page.eval_on_selector_all(
        "#map .worker",
        "els => Object.fromEntries(els.map(e => [e.dataset.id, [e.dataset.node, e.getAttribute('transform')]]))",
    )


def test_map_draws_every_worker_and_moves_them_after_an_epoch(browser: Any, replica: Replica, tmp_path: Path) -> None:
    """The page draws one marker per worker, shows an epoch's orders, moves workers on the next, explains on click,
    switches warehouses."""
    with replica.client() as c:
        assert c.post("/v1/warehouses", json=warehouse_body("north", "myopic-ilp", humans=3, agvs=3)).status_code == 201
        assert c.post("/v1/warehouses", json=warehouse_body("south", "greedy", humans=1, agvs=1)).status_code == 201
        page = browser.new_page(viewport={"width": 1400, "height": 820})
        errors: list[str] = []
        page.on("pageerror", lambda e: errors.append(str(e)))
        page.goto(f"{replica.url}/dashboard")
        page.fill("#key", API_KEY)
        page.click("#connect button")
        page.wait_for_function("document.querySelectorAll('#map .worker').length === 6", timeout=15000)
        assert API_KEY not in page.url
        assert page.locator("#map rect.node").count() == 100  # the grid-10x10 preset's nodes
        before = _positions(page)
        orders = [{"id": f"o{i}", "node": n} for i, n in enumerate((88, 78, 68, 57, 47, 36))]
        r0 = c.post("/v1/warehouses/north/epoch", json={"epoch": 0, "time": 0.0, "orders": orders})
        assert r0.status_code == 200
        page.wait_for_function("document.querySelector('#status').textContent.includes('epoch 0')", timeout=15000)
        assigned = {o for d in r0.json()["decisions"] for o in d["new_order_ids"]}
        assert assigned and page.locator("#map [data-order]").count() == len(assigned)
        busy = [w for w in c.get("/v1/warehouses/north/state").json()["workers"] if w["route"] or w["onboard"]]
        assert (
            page.locator("#map polyline.route").count()
            == len(busy)
            == sum(1 for d in r0.json()["decisions"] if d["route"])
        )
        assert _positions(page) == before  # nobody has moved yet
        r1 = c.post(
            "/v1/warehouses/north/epoch?explain=true",
            json={"epoch": 1, "time": 4.0, "orders": [{"id": "o9", "node": 44}]},
        )
        assert r1.status_code == 200
        page.wait_for_function("document.querySelector('#status').textContent.includes('epoch 1')", timeout=15000)
        after = _positions(page)
        state = c.get("/v1/warehouses/north/state").json()
        assert {w["id"]: str(w["node"]) for w in state["workers"]} == {k: v[0] for k, v in after.items()}
        moved = [k for k in after if after[k] != before[k]]
        assert moved, "no worker moved on the map after the second epoch"
        assert page.locator("#kpis [data-kpi='orders seen'] b").text_content() == "7"
        page.locator(f"#map .worker[data-id='{moved[0]}']").click()
        assert page.locator("#explain").is_visible()
        explained = next(w for w in r1.json()["explanation"]["workers"] if w["worker_id"] == moved[0])
        rows = page.locator("#explain tbody tr")
        assert rows.count() == 1 + len(explained["alternatives"])  # the chosen action and its alternatives
        assert rows.first.locator("td").nth(1).text_content() == explained["chosen"]["action"]
        shot = tmp_path / "dashboard.png"
        page.screenshot(path=str(shot), full_page=True)
        assert shot.stat().st_size > 10_000
        page.select_option("#warehouse", "south")
        page.wait_for_function("document.querySelectorAll('#map .worker').length === 2", timeout=15000)
        assert errors == []
        page.close()


def test_page_refuses_a_wrong_key_without_showing_data(browser: Any, replica: Replica) -> None:
    """A wrong key typed in the page gets the API's refusal in the status line and draws nothing."""
    with replica.client() as c:
        c.post("/v1/warehouses", json=warehouse_body("north"))
    page = browser.new_page()
    page.goto(f"{replica.url}/dashboard")
    page.fill("#key", "not-the-key")
    page.click("#connect button")
    page.wait_for_function("document.querySelector('#status').textContent.startsWith('cannot connect')", timeout=15000)
    assert "403" in page.locator("#status").text_content()
    assert page.locator("#map .worker").count() == 0
    assert httpx.get(f"{replica.url}/dashboard").status_code == 200
    page.close()


# ---------------------------------------------------------------------- the real floor on the map
def _watch(page: Any) -> list[str]:
    """Every console error or warning, page error, failed request and HTTP error answer the page meets."""
    problems: list[str] = []
    page.on("console", lambda m: m.type in ("error", "warning") and problems.append(f"console {m.type}: {m.text}"))
    page.on("pageerror", lambda e: problems.append(f"page error: {e}"))
    page.on("requestfailed", lambda r: problems.append(f"request failed: {r.url} ({r.failure})"))
    page.on("response", lambda r: r.status >= 400 and problems.append(f"HTTP {r.status}: {r.url}"))
    return problems


def _connect(page: Any, replica: Replica, workers: int) -> None:
    page.goto(f"{replica.url}/dashboard")
    page.fill("#key", API_KEY)
    page.click("#connect button")
    page.wait_for_function(f"document.querySelectorAll('#map .worker').length === {workers}", timeout=15000)


def _wait_epoch(page: Any, epoch: int) -> None:
    page.wait_for_function(f"document.querySelector('#status').textContent.endsWith('epoch {epoch}')", timeout=15000)


def _expected_walk(lay: Layout, w: dict[str, Any]) -> list[int]:
    """The nodes the service's worker walks: its position, each stop in order, the drop-off nearest the last one."""
    at = w["node"]
    nodes = [at]
    if w["next_node"] is not None and w["to_next"] > 1e-9 and w["next_node"] != at:
        at = w["next_node"]
        nodes.append(at)
    for goal in [s["node"] for s in w["route"]] + [None]:
        goal = int(lay.nearest_dropoff[at]) if goal is None else goal
        while at != goal:
            at = int(lay.next_hop[at, goal])
            nodes.append(at)
    return nodes


def _node_centres(page: Any) -> dict[int, tuple[float, float]]:
    js = (
        "els => els.map(e => [+e.dataset.node, +e.getAttribute('x') + e.getAttribute('width') / 2,"
        " +e.getAttribute('y') + e.getAttribute('height') / 2])"
    )
    return {n: (x, y) for n, x, y in page.eval_on_selector_all("#map rect.node", js)}


def _overlap(a: dict[str, float], b: dict[str, float], slack: float = 0.01) -> bool:
    return (
        a["x"] + slack < b["x"] + b["width"]
        and b["x"] + slack < a["x"] + a["width"]
        and a["y"] + slack < b["y"] + b["height"]
        and b["y"] + slack < a["y"] + a["height"]
    )


# the screen box of each element, named by its label, worker or order
RECTS = """els => els.map(e => {
  const r = e.getBoundingClientRect(), owner = e.closest('[data-label],[data-id],[data-order]');
  const id = owner.dataset.label || owner.dataset.id || owner.dataset.order;
  return {x: r.x, y: r.y, width: r.width, height: r.height, id};
})"""


def test_no_console_error_or_failed_request_over_several_epochs(browser: Any, replica: Replica) -> None:
    """Over several epochs, a warehouse switch and a reload mid-day the page logs no error or warning and no request
    of it fails."""
    with replica.client() as c:
        assert c.post("/v1/warehouses", json=warehouse_body("north", "myopic-ilp", humans=3, agvs=3)).status_code == 201
        assert c.post("/v1/warehouses", json=warehouse_body("south", "greedy", humans=1, agvs=1)).status_code == 201
        page = browser.new_page(viewport={"width": 1400, "height": 820})
        problems = _watch(page)
        _connect(page, replica, 6)
        nodes = (88, 78, 68, 57, 47, 36, 15, 84, 33, 62, 44, 75)
        for epoch in range(4):
            orders = [{"id": f"e{epoch}o{i}", "node": n} for i, n in enumerate(nodes[epoch * 3 : epoch * 3 + 3])]
            explain = "?explain=true" if epoch % 2 else ""
            r = c.post(
                f"/v1/warehouses/north/epoch{explain}", json={"epoch": epoch, "time": 5.0 * epoch, "orders": orders}
            )
            assert r.status_code == 200, r.text
            _wait_epoch(page, epoch)
        page.locator("#map .worker").first.click()
        assert page.locator("#explain").is_visible()
        page.select_option("#warehouse", "south")
        page.wait_for_function("document.querySelectorAll('#map .worker').length === 2", timeout=15000)
        page.select_option("#warehouse", "north")
        _wait_epoch(page, 3)
        page.reload()  # opened mid-day: the key is still in the tab, the last answer is read back
        page.click("#connect button")
        _wait_epoch(page, 3)
        assert c.post("/v1/warehouses/north/epoch", json={"epoch": 4, "time": 20.0, "orders": []}).status_code == 200
        _wait_epoch(page, 4)
        page.wait_for_timeout(300)
        assert problems == []
        page.close()


def test_routes_are_drawn_along_the_aisles_the_worker_walks(browser: Any, replica: Replica) -> None:
    """Each route polyline passes through every node of the service's path (position, stops in order, drop-off),
    never straight across the shelves."""
    with replica.client() as c:
        assert c.post("/v1/warehouses", json=warehouse_body("north", "myopic-ilp", humans=3, agvs=3)).status_code == 201
        lay = Layout.from_dict(c.get("/v1/warehouses/north/layout").json())
        edges = {frozenset((a, b)) for a, b, _ in lay.edges}
        page = browser.new_page(viewport={"width": 1400, "height": 820})
        problems = _watch(page)
        _connect(page, replica, 6)
        orders = [{"id": f"o{i}", "node": n} for i, n in enumerate((88, 17, 55, 82, 38, 64))]
        assert c.post("/v1/warehouses/north/epoch", json={"epoch": 0, "time": 0.0, "orders": orders}).status_code == 200
        _wait_epoch(page, 0)
        # h0 reported between two nodes: its route starts with the edge it is on
        tele = [{"id": "h0", "node": 11, "next_node": 1, "to_next": 0.2}]
        body1 = {"epoch": 1, "time": 2.0, "orders": [{"id": "o9", "node": 86}], "workers": tele}
        assert c.post("/v1/warehouses/north/epoch", json=body1).status_code == 200
        _wait_epoch(page, 1)
        state = c.get("/v1/warehouses/north/state").json()
        busy = {w["id"]: w for w in state["workers"] if w["route"] or w["onboard"]}
        assert len(busy) >= 3
        centres = _node_centres(page)
        drawn = page.eval_on_selector_all(
            "#map polyline.route", "els => els.map(e => [e.dataset.worker, e.dataset.path, e.getAttribute('points')])"
        )
        assert {wid for wid, _, _ in drawn} == set(busy)
        detours = 0
        for wid, path, points in drawn:
            want = _expected_walk(lay, busy[wid])
            assert [int(n) for n in path.split()] == want, wid
            pts = [tuple(float(v) for v in p.split(",")) for p in points.split()]
            assert pts == [centres[n] for n in want], wid  # a vertex on every node of the path
            assert all(frozenset(p) in edges for p in zip(want, want[1:], strict=False)), wid  # along edges only
            detours += len(want) > len(busy[wid]["route"]) + 2
        assert detours == len(drawn)  # every route passes through intermediate aisle nodes
        assert page.evaluate("dispatchMap.walk('h0')")[:2] == [11, 1]
        assert problems == []
        page.close()


def _ladder_layout() -> dict[str, Any]:
    """An inline graph without coordinates, ids shuffled against the geometry, mixed edge lengths, two drop-offs:
    ties everywhere."""
    rows, cols = 3, 6
    ids = list(range(rows * cols))
    random.Random(7).shuffle(ids)
    at = {(r, k): ids[r * cols + k] for r in range(rows) for k in range(cols)}
    edges: list[list[float]] = []
    for r in range(rows):
        for k in range(cols):
            if k + 1 < cols:
                edges.append([at[r, k], at[r, k + 1], 2.0 if (r, k) == (1, 2) else 1.0])
            if r + 1 < rows:
                edges.append([at[r, k], at[r + 1, k], 0.5 if k == 4 else 1.0])
    drops = [at[0, 0], at[2, cols - 1]]
    nodes = [
        {"id": i, "kind": "dropoff" if i in drops else "aisle" if i % 5 == 0 else "shelf"} for i in range(rows * cols)
    ]
    return {"nodes": nodes, "edges": edges, "dropoffs": drops}


def test_page_paths_break_ties_as_the_service_does(browser: Any, replica: Replica) -> None:
    """The page's next hop towards every target equals the service's table on two presets and on an inline graph
    without coordinates."""
    ladder = _ladder_layout()
    shelf = next(n["id"] for n in ladder["nodes"] if n["kind"] == "shelf")
    with replica.client() as c:
        assert c.post("/v1/warehouses", json=warehouse_body("a-grid", "greedy", humans=1, agvs=1)).status_code == 201
        big = {**warehouse_body("b-big", "greedy", humans=1, agvs=1), "layout": "grid-20x20"}
        assert c.post("/v1/warehouses", json=big).status_code == 201
        inline = {
            "id": "c-ladder",
            "layout": ladder,
            "fleet": [{"id": "h0", "kind": "human", "node": shelf}],
            "policy": {"name": "greedy"},
        }
        created = c.post("/v1/warehouses", json=inline)
        assert created.status_code == 201, created.text
        page = browser.new_page()
        problems = _watch(page)
        _connect(page, replica, 2)
        for wid in ("a-grid", "b-big", "c-ladder"):
            lay = Layout.from_dict(c.get(f"/v1/warehouses/{wid}/layout").json())
            page.select_option("#warehouse", wid)
            page.wait_for_function(f"document.querySelectorAll('#map rect.node').length === {lay.n}", timeout=15000)
            table = page.evaluate(f"[...Array({lay.n}).keys()].map(t => dispatchMap.nextHops(t))")
            assert table == lay.next_hop.T.tolist(), wid  # column t of the service's table: every node's hop towards t
        assert problems == []
        page.close()


def test_labels_do_not_overlap_in_a_crowded_scene(browser: Any, replica: Replica) -> None:
    """With 18 workers stacked on six nodes and a route per worker, every worker and stop label is shown and no two
    labels (nor a label and a marker) overlap."""
    humans = [
        {"id": f"picker-{i}", "kind": "human", "node": n}
        for i, n in enumerate((11, 11, 11, 12, 12, 12, 21, 21, 21, 22, 22, 22))
    ]
    agvs = [
        {"id": f"agv-{i}", "kind": "agv", "node": n, "battery": 90.0} for i, n in enumerate((13, 13, 23, 23, 31, 31))
    ]
    with replica.client() as c:
        body = {"id": "crowd", "layout": "grid-10x10", "fleet": humans + agvs, "policy": {"name": "greedy"}}
        assert c.post("/v1/warehouses", json=body).status_code == 201
        page = browser.new_page(viewport={"width": 1400, "height": 900})
        problems = _watch(page)
        _connect(page, replica, 18)
        orders = [
            {"id": f"SO-{i:03d}", "node": n}
            for i, n in enumerate(
                (14, 15, 24, 25, 32, 33, 34, 41, 42, 43, 44, 51, 52, 53, 61, 62, 71, 72, 16, 26, 35, 45, 54, 63)
            )
        ]
        answer = c.post("/v1/warehouses/crowd/epoch", json={"epoch": 0, "time": 0.0, "orders": orders}).json()
        _wait_epoch(page, 0)
        stops = sum(len(d["route"]) for d in answer["decisions"])
        assert stops >= 18
        assert page.locator("#map .label").count() == 18 + stops
        assert page.locator("#map .label.unplaced").count() == 0
        labels = page.eval_on_selector_all("#map .label .label-bg", RECTS)
        markers = page.eval_on_selector_all("#map .worker .body, #map [data-order]", RECTS)
        clashes = [(a["id"], b["id"]) for i, a in enumerate(labels) for b in labels[i + 1 :] if _overlap(a, b)]
        assert clashes == []
        covered = [(a["id"], m["id"]) for a in labels for m in markers if _overlap(a, m)]
        assert covered == []
        assert problems == []
        page.close()


def test_break_offline_delayed_and_cancelled_are_drawn(browser: Any, replica: Replica, tmp_path: Path) -> None:
    """Workers on break or offline are greyed and labelled without a route, a delayed worker is marked, cancelled
    orders are shown, and fleet changes are followed."""
    with replica.client() as c:
        assert c.post("/v1/warehouses", json=warehouse_body("north", "myopic-ilp", humans=4, agvs=3)).status_code == 201
        page = browser.new_page(viewport={"width": 1400, "height": 860})
        problems = _watch(page)
        _connect(page, replica, 7)
        orders = [{"id": f"SO-{i}", "node": n} for i, n in enumerate((31, 41, 32, 77, 86, 68, 57, 45, 74, 83, 36, 65))]
        assert c.post("/v1/warehouses/north/epoch", json={"epoch": 0, "time": 0.0, "orders": orders}).status_code == 200
        _wait_epoch(page, 0)
        s0 = {w["id"]: w for w in c.get("/v1/warehouses/north/state").json()["workers"]}
        # epoch 1: the worker nearest its first stop picks it
        picker = min((w for w in s0.values() if w["route"]), key=lambda w: w["route"][0]["eta"])
        first = picker["route"][0]
        tele1 = [{"id": picker["id"], "node": first["node"], "picked": [first["order_id"]]}]
        r1 = c.post("/v1/warehouses/north/epoch", json={"epoch": 1, "time": 3.0, "orders": [], "workers": tele1})
        assert r1.status_code == 200, r1.text
        _wait_epoch(page, 1)
        s1 = {w["id"]: w for w in c.get("/v1/warehouses/north/state").json()["workers"]}
        assert first["order_id"] in s1[picker["id"]]["onboard"]
        others = [w for w in s1.values() if w["id"] != picker["id"] and w["route"]]
        assert len(others) >= 3, "the scene needs three more busy workers"
        on_break, slow, keeps = others[0], others[1], others[2]
        offline = next(
            w
            for w in s1.values()
            if w["kind"] == "agv" and w["id"] not in (picker["id"], on_break["id"], slow["id"], keeps["id"])
        )
        unpicked = keeps["route"][-1]["order_id"]
        tele2 = [
            {"id": on_break["id"], "node": on_break["node"], "status": "break"},
            {"id": offline["id"], "node": offline["node"], "battery": offline["battery"], "status": "offline"},
            {"id": slow["id"], "node": slow["node"]},  # no progress since the last epoch: later than planned
            {"id": picker["id"], "node": s1[picker["id"]]["node"]},  # still carrying what it picked
        ]
        body2 = {"epoch": 2, "time": 6.0, "orders": [], "workers": tele2, "cancelled": [first["order_id"], unpicked]}
        r2 = c.post("/v1/warehouses/north/epoch", json=body2)
        assert r2.status_code == 200, r2.text
        answer = r2.json()
        _wait_epoch(page, 2)
        decisions = {d["worker_id"]: d for d in answer["decisions"]}
        assert decisions[on_break["id"]]["status"] == "break" and decisions[offline["id"]]["status"] == "offline"
        assert decisions[slow["id"]]["delayed"] is True
        assert answer["cancelled_on_board"] == [first["order_id"]]
        drawn = page.eval_on_selector_all(
            "#map .worker",
            "els => Object.fromEntries(els.map(e => [e.dataset.id, [e.dataset.status, e.dataset.delayed]]))",
        )
        for wid, d in decisions.items():
            assert drawn[wid][0] == d["status"] and drawn[wid][1] == str(d["delayed"]).lower(), wid
        available = set(
            page.eval_on_selector_all(
                "#map .worker:not(.break):not(.offline) .body", "els => els.map(e => e.getAttribute('fill'))"
            )
        )
        for w, status in ((on_break, "break"), (offline, "offline")):
            marker = page.locator(f"#map .worker[data-id='{w['id']}']")
            assert status in marker.get_attribute("class").split()
            assert marker.locator(".body").get_attribute("fill") not in available  # greyed
            assert marker.locator(".icon, .icon-line").count() >= 1  # a pause sign or a cross
            assert page.locator(f"#map .label[data-label='{w['id']}'] text").text_content() == f"{w['id']} · {status}"
            assert page.locator(f"#map polyline[data-worker='{w['id']}']").count() == 0  # it stands still
            assert page.locator(f"#workers tr[data-id='{w['id']}'] td").nth(2).text_content().startswith(status)
        assert page.locator(f"#map .worker[data-id='{slow['id']}'] .badge.delayed").count() == 1
        assert page.locator(f"#map .worker[data-id='{slow['id']}'] .delay-ring").count() == 1
        assert page.locator(f"#map [data-cancelled='{unpicked}']").count() == 1  # a cross where the order was
        carrier = page.locator(f"#map .worker[data-id='{picker['id']}']")
        assert carrier.locator(".badge.cancelled").count() == 1  # it carries a cancelled order
        note = page.locator("#cancelled").text_content()
        assert unpicked in note and f"{first['order_id']} (on board {picker['id']}" in note
        legend = page.locator("#legend").text_content()
        assert all(t in legend for t in ("on break", "offline", "delayed", "cancelled"))
        shot = tmp_path / "dashboard.png"
        page.screenshot(path=str(shot), full_page=True)
        if os.environ.get(SCREENSHOT_ENV):
            shutil.copyfile(shot, os.environ[SCREENSHOT_ENV])
        # a fleet change on the stream: the map re-reads the fleet
        added = c.put("/v1/warehouses/north/workers/late-shift", json={"kind": "human", "node": 15, "capacity": 2})
        assert added.status_code == 201, added.text
        page.wait_for_function("document.querySelector(\"#map .worker[data-id='late-shift']\") !== null", timeout=15000)
        assert c.delete("/v1/warehouses/north/workers/late-shift").status_code in (200, 204)
        page.wait_for_function("document.querySelector(\"#map .worker[data-id='late-shift']\") === null", timeout=15000)
        assert problems == []
        page.close()
