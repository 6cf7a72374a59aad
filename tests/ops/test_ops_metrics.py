"""`/metrics` in the Prometheus format, its key setting, and the one JSON log line per epoch."""

from __future__ import annotations

import io
import json
import logging

import httpx
import pytest
from ops_helpers import settings, warehouse_body
from prometheus_client.parser import text_string_to_metric_families

from app.logging_setup import JsonFormatter, configure, use_json
from app.main import create_app


def samples(text: str) -> dict[tuple[str, tuple[tuple[str, str], ...]], float]:
    """Every sample of an exposition, keyed by (name, sorted labels)."""
    out = {}
    for fam in text_string_to_metric_families(text):
        for s in fam.samples:
            out[(s.name, tuple(sorted(s.labels.items())))] = s.value
    return out


async def _day(client: httpx.AsyncClient) -> list[dict]:
    assert (await client.post("/v1/warehouses", json=warehouse_body("w1", "myopic-ilp"))).status_code == 201
    answers = []
    orders = [[{"id": f"o{i}", "node": 33 + i} for i in range(3)], [{"id": "o9", "node": 88}], []]
    for e, batch in enumerate(orders):
        r = await client.post("/v1/warehouses/w1/epoch", json={"epoch": e, "time": 30.0 * e, "orders": batch})
        assert r.status_code == 200, r.text
        answers.append(r.json())
    return answers


async def test_metrics_count_epochs_decisions_and_orders_per_warehouse(client: httpx.AsyncClient) -> None:
    """After three epochs the exposition's counters equal the answers and the stored order outcomes."""
    answers = await _day(client)
    retry = await client.post("/v1/warehouses/w1/epoch", json={"epoch": 2, "time": 60.0, "orders": []})
    assert retry.headers["Idempotent-Replayed"] == "true"  # a replayed retry is not counted again
    r = await client.get("/metrics")
    assert r.status_code == 200 and r.headers["content-type"].startswith("text/plain")
    got = samples(r.text)
    w, p = ("warehouse", "w1"), ("policy", "myopic-ilp")
    assert got[("dispatch_epochs_total", (p, w))] == 3
    assert got[("dispatch_epoch_seconds_count", (p, w))] == 3
    assert got[("dispatch_solve_seconds_count", (p, w))] == 3
    assert got[("dispatch_epoch_seconds_sum", (p, w))] >= got[("dispatch_solve_seconds_sum", (p, w))] > 0
    assert got[("dispatch_fallbacks_total", (p, w))] == sum(a["solve"]["fallback"] for a in answers)
    for action in ("assign", "charge", "hold"):
        want = sum(1 for a in answers for d in a["decisions"] if d["action"] == action)
        assert got[("dispatch_decisions_total", (("action", action), w))] == want
    stored = (await client.get("/v1/warehouses/w1/metrics")).json()
    outcome = {k[1][0][1]: v for k, v in got.items() if k[0] == "dispatch_orders_total"}
    assert outcome["received"] == stored["orders_seen"] == 4
    assert outcome["rejected"] == stored["orders_rejected"] == sum(len(a["unassigned_order_ids"]) for a in answers)
    assert outcome["assigned"] == stored["orders_assigned"]
    assert (
        outcome["delivered_on_time"] == stored["orders_on_time"] and outcome["delivered_late"] == stored["orders_late"]
    )
    assert outcome["delivered_on_time"] + outcome["delivered_late"] == stored["orders_delivered"] > 0
    assert got[("dispatch_last_epoch", (w,))] == 2
    assert got[("dispatch_orders_open", (w,))] == stored["orders_open"]
    model = [k for k in got if k[0] == "dispatch_model_info"]
    assert model == [("dispatch_model_info", (("model_version", "none"), p, w))]


async def test_a_deleted_warehouse_leaves_no_series_and_bearer_keys_work(client: httpx.AsyncClient) -> None:
    """Deleting a warehouse removes its series from /metrics, and the key works as a bearer token too."""
    await _day(client)
    key = client.headers["X-API-Key"]
    async with httpx.AsyncClient(transport=client._transport, base_url="http://test") as bearer:  # noqa: SLF001
        r = await bearer.get("/metrics", headers={"Authorization": f"Bearer {key}"})
        assert r.status_code == 200
        assert any(("warehouse", "w1") in labels for _, labels in samples(r.text))
        assert (await client.delete("/v1/warehouses/w1")).status_code == 204
        r = await bearer.get("/metrics", headers={"Authorization": f"Bearer {key}"})
    assert r.status_code == 200
    assert not any(("warehouse", "w1") in labels for _, labels in samples(r.text))


async def test_a_warehouse_created_again_under_its_id_is_counted_from_zero(client: httpx.AsyncClient) -> None:
    """A warehouse deleted and created again under the same id has its epochs counted afresh in /metrics."""
    await _day(client)
    assert (await client.delete("/v1/warehouses/w1")).status_code == 204
    answers = await _day(client)
    got = samples((await client.get("/metrics")).text)
    w, p = ("warehouse", "w1"), ("policy", "myopic-ilp")
    assert got[("dispatch_epochs_total", (p, w))] == 3
    assert got[("dispatch_epoch_seconds_count", (p, w))] == 3
    assert got[("dispatch_last_epoch", (w,))] == 2
    for action in ("assign", "charge", "hold"):
        want = sum(1 for a in answers for d in a["decisions"] if d["action"] == action)
        assert got[("dispatch_decisions_total", (("action", action), w))] == want
    outcome = {k[1][0][1]: v for k, v in got.items() if k[0] == "dispatch_orders_total"}
    assert outcome["received"] == 4


async def test_metrics_need_the_key_unless_configured_open(client: httpx.AsyncClient, db_url: str) -> None:
    """Without the key /metrics is 401, with a wrong one 403; DISPATCH_METRICS_REQUIRE_KEY=false opens it."""
    assert (await client.get("/metrics", headers={"X-API-Key": ""})).status_code == 403
    async with httpx.AsyncClient(transport=client._transport, base_url="http://test") as anon:  # noqa: SLF001
        assert (await anon.get("/metrics")).status_code == 401
        assert (await anon.get("/metrics", headers={"X-API-Key": "wrong"})).status_code == 403
    if db_url.startswith("postgresql"):
        return  # the setting does not depend on the backend: checked once
    application = create_app(settings(db_url, metrics_require_key=False))
    transport = httpx.ASGITransport(app=application)
    async with (
        application.router.lifespan_context(application),
        httpx.AsyncClient(transport=transport, base_url="http://t") as anon,
    ):
        r = await anon.get("/metrics")
    assert r.status_code == 200 and "dispatch_epochs" in r.text


async def test_one_json_log_line_per_epoch(client: httpx.AsyncClient, caplog: pytest.LogCaptureFixture) -> None:
    """Each answered epoch logs one record whose JSON rendering names the warehouse, epoch, policy, ms and counts."""
    with caplog.at_level(logging.INFO, logger="dispatch.epoch"):
        answers = await _day(client)
    records = [r for r in caplog.records if r.name == "dispatch.epoch"]
    assert len(records) == 3
    lines = [json.loads(JsonFormatter().format(r)) for r in records]
    assert [x["epoch"] for x in lines] == [0, 1, 2]
    first = lines[0]
    assert (
        first["event"] == "epoch"
        and first["warehouse"] == "w1"
        and first["policy"] == "myopic-ilp"
        and first["level"] == "info"
    )
    assert first["ms"] > 0 and first["orders"]["received"] == 3
    assert first["orders"]["assigned"] + first["orders"]["rejected"] == 3
    assert sum(first["decisions"].values()) == len(answers[0]["decisions"]) == 4


def test_log_format_json_or_text_by_setting_and_terminal() -> None:
    """configure writes JSON lines to a pipe, plain text to a terminal (auto), and obeys an explicit format."""

    class Tty(io.StringIO):
        def isatty(self) -> bool:
            return True

    assert (
        use_json("auto", io.StringIO())
        and not use_json("auto", Tty())
        and use_json("json", Tty())
        and not use_json("text", io.StringIO())
    )
    pipe, tty = io.StringIO(), Tty()
    logger = logging.getLogger("dispatch.test")
    root = logging.getLogger()
    saved = list(root.handlers), root.level
    try:
        configure("info", "auto", pipe)
        logger.info("hello %s", "there", extra={"warehouse": "w9"})
        configure("info", "auto", tty)
        logger.info("plain")
    finally:
        for h in list(root.handlers):
            if getattr(h, "_dispatch", False):
                root.removeHandler(h)
        root.handlers[:] = saved[0]
        root.setLevel(saved[1])
    line = json.loads(pipe.getvalue().strip())
    assert line["msg"] == "hello there" and line["warehouse"] == "w9" and line["logger"] == "dispatch.test"
    assert "INFO dispatch.test: plain" in tty.getvalue() and not tty.getvalue().lstrip().startswith("{")
