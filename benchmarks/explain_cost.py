"""Benchmark: the cost of ``?explain=true`` on ``POST /v1/warehouses/{id}/epoch``.

Two identical warehouses in one embedded service (real app, SQLite file) answer the same
simulated day, epoch by epoch, one without and one with ``explain=true``, alternately, so both
see the same machine load. Prints each side's request latency median and p99 (ms, request to
answer through the ASGI app, database commit included) and the p99 ratio, per policy.

    .venv/bin/python benchmarks/explain_cost.py --policy neuradp --policy myopic-ilp --days 1
"""

from __future__ import annotations

import argparse
import asyncio
import statistics
import tempfile
import time
from pathlib import Path

import httpx
from _common import p99

from app.domain.params import BASELINE
from app.domain.warehouse import Warehouse
from app.main import create_app
from app.settings import Settings
from sim_client.arrivals import OrderGenerator
from sim_client.fleet import generate_fleet

ROOT = Path(__file__).resolve().parents[1]

KEY = "bench-key"


async def run(policy: str, days: int, seed: int) -> dict[str, list[float]]:
    sc = BASELINE
    wh = Warehouse.from_scenario(sc)
    out: dict[str, list[float]] = {"off": [], "on": []}
    with tempfile.TemporaryDirectory() as d:
        app = create_app(
            Settings(database_url=f"sqlite:///{d}/bench.db", api_key=KEY, log_level="warning", log_format="text")
        )
        async with (
            app.router.lifespan_context(app),
            httpx.AsyncClient(
                transport=httpx.ASGITransport(app=app), base_url="http://bench", headers={"X-API-Key": KEY}, timeout=120
            ) as c,
        ):
            for day in range(days):
                fleet = [
                    {"id": w.id, "kind": w.kind.value, "node": w.node, "battery": w.battery}
                    for w in generate_fleet(wh, seed, day)
                ]
                for side in ("off", "on"):
                    r = await c.post(
                        "/v1/warehouses",
                        json={"id": f"{side}-{day}", "layout": sc.layout, "fleet": fleet, "policy": {"name": policy}},
                    )
                    r.raise_for_status()
                for e, batch in enumerate(OrderGenerator(sc, seed).day(day)):
                    body = {
                        "epoch": e,
                        "time": e * sc.epoch_minutes,
                        "orders": [
                            {
                                "id": o.id,
                                "node": o.node,
                                "arrival": o.arrival,
                                "deadline": o.deadline,
                                "human_only": o.human_only,
                            }
                            for o in batch
                        ],
                    }
                    sides = ("off", "on") if e % 2 == 0 else ("on", "off")
                    answers = {}
                    for side in sides:
                        t = time.perf_counter()
                        r = await c.post(
                            f"/v1/warehouses/{side}-{day}/epoch", params={"explain": side == "on"}, json=body
                        )
                        out[side].append((time.perf_counter() - t) * 1e3)
                        r.raise_for_status()
                        answers[side] = r.json()
                    if answers["on"]["decisions"] != answers["off"]["decisions"]:
                        raise SystemExit(f"{policy} day {day} epoch {e}: explain changed the decisions")
    return out


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument(
        "--policy", action="append", help="neuradp, myopic-ilp, ... (repeat; default neuradp and myopic-ilp)"
    )
    ap.add_argument("--days", type=int, default=1)
    ap.add_argument("--seed", type=int, default=0)
    args = ap.parse_args()
    for policy in args.policy or ["neuradp", "myopic-ilp"]:
        res = asyncio.run(run(policy, args.days, args.seed))
        off, on = res["off"], res["on"]
        print(
            f"{policy:<11} epochs {len(off):4d}  explain off: median {statistics.median(off):7.2f} ms, p99 "
            f"{p99(off):7.2f} ms"
            f"  |  on: median {statistics.median(on):7.2f} ms, p99 {p99(on):7.2f} ms"
            f"  |  p99 on/off {p99(on) / p99(off):.2f}x, median on/off "
            f"{statistics.median(on) / statistics.median(off):.2f}x"
        )


if __name__ == "__main__":
    main()
