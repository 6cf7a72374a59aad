"""Issue 9: a WMS that follows every answer literally, with its own travel times and battery books, over real HTTP."""

from __future__ import annotations

import random
from collections.abc import Iterator
from pathlib import Path

import httpx
import pytest
from literal_wms import run_day
from service_helpers import API_KEY, Server

from app.domain.params import BASELINE
from sim_client.arrivals import OrderGenerator

SEED, DAY = 11, 0
#: every shipped policy, a full 288-epoch day each, with and without telemetry (about 80 s in all: the
#: heuristics answer in about a millisecond, NeurADP and Myopic-ILP in 10-60 ms)
POLICIES = ("neuradp", "myopic-ilp", "hf-20", "hf-40", "hf-60", "rf-20", "rf-40", "rf-60")


def _orders() -> list[list[dict]]:
    days = OrderGenerator(BASELINE, SEED).day(DAY)
    return [[{"id": o.id, "node": o.node, "deadline": o.deadline, "human_only": o.human_only} for o in epoch] for epoch in days]


def _fleet(seed: int) -> list[dict]:
    """5 humans and 5 AGVs on random shelf nodes of grid-10x10 (rows 1-8: ids 10-89), AGV batteries 20-100 %."""
    rng = random.Random(seed)
    fleet: list[dict] = [{"id": f"h{i}", "kind": "human", "node": rng.randint(10, 89)} for i in range(5)]
    fleet += [{"id": f"a{i}", "kind": "agv", "node": rng.randint(10, 89), "battery": float(rng.randint(20, 100))} for i in range(5)]
    return fleet


@pytest.fixture(scope="module")
def served(tmp_path_factory: pytest.TempPathFactory) -> Iterator[httpx.Client]:
    srv = Server(Path(tmp_path_factory.mktemp("literal")) / "literal.db").start()
    try:
        with httpx.Client(base_url=srv.url, headers={"X-API-Key": API_KEY}, timeout=120) as c:
            yield c
    finally:
        srv.stop()


ORDERS = _orders()
CASES = [(p, tel) for p in POLICIES for tel in (True, False)]


@pytest.mark.parametrize(("policy", "telemetry"), CASES, ids=[f"{p}-{'telemetry' if t else 'no-telemetry'}" for p, t in CASES])
def test_a_literal_wms_day_keeps_every_agv_charged_and_every_order_on_time(served: httpx.Client, policy: str, telemetry: bool) -> None:
    """Following every answer literally (own shortest paths and battery books): no AGV below 0 %, no order late or lost, none assigned twice."""
    wid = f"lit-{policy}-{'t' if telemetry else 'n'}"
    fleet = _fleet(SEED + len(wid))
    r = served.post("/v1/warehouses", json={"id": wid, "layout": "grid-10x10", "fleet": fleet, "policy": {"name": policy}})
    assert r.status_code == 201, r.text
    tally = run_day(served, wid, fleet, ORDERS, telemetry=telemetry)
    figures = tally.as_dict()
    print(policy, "telemetry" if telemetry else "no telemetry", figures)
    assert figures["epochs"] == BASELINE.epochs
    assert figures["assigned"] > 0 and figures["orders_sent"] > 0
    assert tally.not_executable == []
    assert figures["agvs_below_zero"] == 0, figures
    assert figures["late"] == 0 and figures["undelivered"] == 0, figures
    assert figures["assigned_twice"] == 0, figures
