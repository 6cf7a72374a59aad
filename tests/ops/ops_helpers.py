"""Helpers of the operations tests: settings, a warehouse, uvicorn replicas on a given database URL."""

from __future__ import annotations

import os
from pathlib import Path
from typing import Any

import httpx
from api_helpers import ROOT, fleet

from app.domain.params import BASELINE
from app.launch import ServerProcess
from app.settings import Settings
from sim_client.arrivals import OrderGenerator

API_KEY = "ops-test-key"


def warehouse_body(wid: str = "w1", policy: str = "greedy", humans: int = 2, agvs: int = 2) -> dict[str, Any]:
    return {"id": wid, "layout": "grid-10x10", "fleet": fleet(humans, agvs), "policy": {"name": policy}}


def settings(url: str, **kw: Any) -> Settings:
    return Settings(database_url=url, api_key=API_KEY, log_level="warning", **kw)


class Replica(ServerProcess):
    """``uvicorn app.main:app`` in a subprocess on 127.0.0.1, on the database ``url``."""

    def __init__(self, url: str, log: Path | None = None, **env: str) -> None:
        base = {"DISPATCH_DATABASE_URL": url, "DISPATCH_API_KEY": API_KEY, "DISPATCH_LOG_LEVEL": "warning"}
        super().__init__({**os.environ, **base, **env}, cwd=ROOT, log=log)

    def client(self) -> httpx.Client:
        return httpx.Client(base_url=self.url, headers={"X-API-Key": API_KEY}, timeout=60.0)


def epoch_bodies(n: int, seed: int) -> list[dict[str, Any]]:
    """The first ``n`` epochs of a simulated baseline day (orders only: workers follow their plans)."""
    day = OrderGenerator(BASELINE, seed).day(0)[:n]
    return [
        {
            "epoch": e,
            "time": e * BASELINE.epoch_minutes,
            "orders": [
                {"id": o.id, "node": o.node, "arrival": o.arrival, "deadline": o.deadline, "human_only": o.human_only}
                for o in batch
            ],
        }
        for e, batch in enumerate(day)
    ]
