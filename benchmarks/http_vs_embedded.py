"""Benchmark: a replay over HTTP (uvicorn subprocess) vs the embedded service, same seeds.

Prints the wall-time ratio HTTP/embedded, each transport's ``/epoch`` latency median and
p99 (as the simulator measures it, request to answer), and checks the day figures agree.

    .venv/bin/python benchmarks/http_vs_embedded.py --days 2 --policy myopic-ilp
    .venv/bin/python benchmarks/http_vs_embedded.py --days 2 --policy neuradp   # with a model in models/
"""

from __future__ import annotations

import argparse
import os
import statistics
import tempfile
import time
from pathlib import Path

from _common import p99

from app.domain.params import scenario
from app.domain.warehouse import Warehouse
from app.launch import ServerProcess
from sim_client.arrivals import OrderGenerator
from sim_client.fleet import generate_fleet
from sim_client.simulator import simulate_day
from sim_client.transports import make_dispatcher

ROOT = Path(__file__).resolve().parents[1]

KEY = "bench-key"
TIMING = ("wall_s", "decide_ms_median", "decide_ms_p99")


def run(disp, sc, days: int, seed: int) -> tuple[float, list[dict]]:
    wh = Warehouse.from_scenario(sc)
    gen = OrderGenerator(sc, seed)
    figures = []
    t0 = time.perf_counter()
    for d in range(days):
        r = simulate_day(wh, disp, gen.day(d), generate_fleet(wh, seed, d), day=d).to_dict()
        figures.append({k: v for k, v in r.items() if k not in TIMING})
    return time.perf_counter() - t0, figures


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--days", type=int, default=2)
    ap.add_argument("--policy", default="myopic-ilp")
    ap.add_argument("--scenario", default="baseline")
    ap.add_argument("--seed", type=int, default=0)
    args = ap.parse_args()
    sc = scenario(args.scenario)

    with make_dispatcher(args.policy, "embedded") as emb:
        wall_emb, fig_emb = run(emb, sc, args.days, args.seed)
        lat_emb = list(emb.latencies_ms)

    tmp = tempfile.mkdtemp(prefix="bench-http-")
    env = {
        **os.environ,
        "DISPATCH_DATABASE_URL": f"sqlite:///{tmp}/served.db",
        "DISPATCH_API_KEY": KEY,
        "DISPATCH_LOG_LEVEL": "warning",
    }
    with ServerProcess(env, cwd=ROOT) as server, make_dispatcher(args.policy, "http", server.url, api_key=KEY) as http:
        wall_http, fig_http = run(http, sc, args.days, args.seed)
        lat_http = list(http.latencies_ms)

    print(
        f"policy {args.policy}, scenario {sc.name}, {args.days} day(s), seed {args.seed}, {len(lat_emb)} epochs per "
        "transport"
    )
    print(f"{'transport':<10} {'wall s':>8} {'/epoch median ms':>17} {'/epoch p99 ms':>14}")
    for name, wall, lat in (("embedded", wall_emb, lat_emb), ("http", wall_http, lat_http)):
        print(f"{name:<10} {wall:8.2f} {statistics.median(lat):17.2f} {p99(lat):14.2f}")
    print(f"wall-time ratio http/embedded: {wall_http / wall_emb:.3f}")
    print(f"day figures identical: {fig_emb == fig_http}")
    for f in fig_emb:
        print(
            f"  day {f['day']}: seen {f['seen']} filled {f['filled']} mean delivery {f['mean_delivery_minutes']:.2f} "
            "min"
        )


if __name__ == "__main__":
    main()
