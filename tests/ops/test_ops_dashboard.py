"""The live map in a real browser: Playwright driving the distribution's headless Chromium against uvicorn."""

from __future__ import annotations

import os
import shutil
from collections.abc import Iterator
from pathlib import Path
from typing import Any

import httpx
import pytest
from ops_helpers import API_KEY, Replica, warehouse_body

CHROMIUM_CANDIDATES = ("/usr/bin/chromium", "/usr/bin/chromium-browser")
LAUNCH_ARGS = [
    "--headless", "--no-sandbox", "--disable-gpu", "--disable-quic", "--no-first-run", "--disable-background-networking",
    "--disable-component-update", "--disable-sync", "--disable-dev-shm-usage",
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


@pytest.fixture
def replica(tmp_path: Path) -> Iterator[Replica]:
    srv = Replica(f"sqlite:///{tmp_path / 'map.db'}").start()
    try:
        yield srv
    finally:
        srv.stop()


def _positions(page: Any) -> dict[str, tuple[str, str]]:
    return page.eval_on_selector_all("#map .worker", "els => Object.fromEntries(els.map(e => [e.dataset.id, [e.dataset.node, e.getAttribute('transform')]]))")


def test_map_draws_every_worker_and_moves_them_after_an_epoch(browser: Any, replica: Replica, tmp_path: Path) -> None:
    """The page draws one marker per worker, shows an epoch's orders, moves workers on the next, explains on click, switches warehouses."""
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
        assert page.locator("#map polyline.route").count() == sum(1 for d in r0.json()["decisions"] if d["route"])
        assert _positions(page) == before  # nobody has moved yet
        r1 = c.post("/v1/warehouses/north/epoch?explain=true", json={"epoch": 1, "time": 4.0, "orders": [{"id": "o9", "node": 44}]})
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
        if os.environ.get(SCREENSHOT_ENV):
            shutil.copyfile(shot, os.environ[SCREENSHOT_ENV])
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
