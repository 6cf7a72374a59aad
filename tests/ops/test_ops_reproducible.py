"""The same requests give the same answers: a NeurADP day posted twice to fresh warehouses, and to another process."""

from __future__ import annotations

from collections.abc import Iterator
from dataclasses import replace
from pathlib import Path
from typing import Any

import pytest
from ops_helpers import API_KEY, Replica

from app.domain.params import BASELINE
from app.domain.warehouse import Warehouse
from sim_client.arrivals import OrderGenerator
from sim_client.fleet import generate_fleet
from sim_client.simulator import simulate_day
from sim_client.transports import make_dispatcher

#: the busy part of the day (epochs 150-185), shifted to start at minute 0
START, EPOCHS = 150, 36
#: a limit short enough that the busiest searches stop before optimality: where a clock-bound search varies
TIME_LIMIT_S = 0.02


class Recording:
    """An HTTP client that keeps every epoch request and answer it carries."""

    def __init__(self, inner: Any) -> None:
        self.inner = inner
        self.bodies: list[dict[str, Any]] = []
        self.answers: list[dict[str, Any]] = []

    def post(self, path: str, **kw: Any) -> Any:
        r = self.inner.post(path, **kw)
        if path.endswith("/epoch"):
            assert r.status_code == 200, r.text
            self.bodies.append(kw["json"])
            self.answers.append(r.json())
        return r

    def __getattr__(self, name: str) -> Any:
        return getattr(self.inner, name)


def _play(replica: Replica) -> Recording:
    """The window played closed loop (the simulator as the WMS) on a fresh warehouse of ``replica``."""
    wh = Warehouse.from_scenario(BASELINE)
    shift = START * BASELINE.epoch_minutes
    day = OrderGenerator(BASELINE, 0).day(0)[START : START + EPOCHS]
    epochs = [[replace(o, arrival=o.arrival - shift, deadline=o.deadline - shift) for o in batch] for batch in day]
    disp = make_dispatcher(
        "neuradp", "http", replica.url, api_key=API_KEY, policy_options={"time_limit_s": TIME_LIMIT_S}, timeout_s=120.0
    )
    rec = Recording(disp.client)
    disp.client = rec  # type: ignore[assignment]
    try:
        simulate_day(wh, disp, epochs, generate_fleet(wh, 0, 0), day=0)
    finally:
        disp.client = rec.inner
        disp.close()
    return rec


def _same(answer: dict[str, Any]) -> dict[str, Any]:
    """An answer without its timing and its warehouse's (generated) id."""
    return {**answer, "warehouse_id": None, "solve": {k: v for k, v in answer["solve"].items() if k != "solve_ms"}}


@pytest.fixture(scope="module")
def two_processes(tmp_path_factory: pytest.TempPathFactory) -> Iterator[tuple[Replica, Replica]]:
    """Two uvicorn processes on SQLite files of their own, with different hash seeds (Python's set and dict order of
    strings)."""
    tmp: Path = tmp_path_factory.mktemp("reproducible")
    started = [Replica(f"sqlite:///{tmp / f'{n}.db'}", log=tmp / f"{n}.log", PYTHONHASHSEED=str(n)) for n in (1, 2)]
    try:
        for r in started:
            r.launch()
        for r in started:
            r.wait_ready(120)
        yield started[0], started[1]
    finally:
        for r in started:
            r.stop()


def test_the_same_day_twice_to_fresh_warehouses_gets_identical_answers(two_processes: tuple[Replica, Replica]) -> None:
    """A NeurADP window posted to two fresh warehouses of one process and to a third in another process gets the same
    answer at every epoch."""
    one, other = two_processes
    first, again, elsewhere = _play(one), _play(one), _play(other)
    assert len(first.answers) == EPOCHS
    assert any(not a["solve"]["optimal"] for a in first.answers), (
        "no search stopped early: the limit does not test what it should"
    )
    for run in (again, elsewhere):
        for e, (want, got) in enumerate(zip(first.answers, run.answers, strict=True)):
            assert _same(got) == _same(want), f"epoch {e} answered differently"
        assert run.bodies == first.bodies  # the same answers, so the simulated floor reported the same telemetry
