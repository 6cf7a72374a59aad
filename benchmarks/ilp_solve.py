"""Assignment ILP (CP-SAT) solve times: a baseline day, and 50 workers x 100 orders per epoch.

Run: .venv/bin/python benchmarks/ilp_solve.py [--limit 1.0]
Prints per-epoch median/p99 (model build + solve) and, for the large case, status and gap.
"""

from __future__ import annotations

import argparse
import statistics
import time

from _common import describe, p99, peak_epoch

from app.domain.params import BASELINE
from app.domain.warehouse import Warehouse
from app.policies.base import EpochState
from app.policies.ilp import solve_assignment
from app.policies.myopic import MyopicILP
from sim_client.arrivals import OrderGenerator
from sim_client.fleet import generate_fleet
from sim_client.simulator import simulate_day


def main() -> None:
    ap = argparse.ArgumentParser()
    ap.add_argument("--limit", type=float, default=1.0, help="ILP time limit, seconds")
    ap.add_argument("--days", type=int, default=2)
    args = ap.parse_args()

    wh = Warehouse.from_scenario(BASELINE)
    gen = OrderGenerator(BASELINE, 0)
    solve_ms: list[float] = []
    decide_ms: list[float] = []
    walls = []

    class Recording(MyopicILP):
        def decide(self, state):  # type: ignore[no-untyped-def]
            t = time.perf_counter()
            d = super().decide(state)
            decide_ms.append((time.perf_counter() - t) * 1e3)
            solve_ms.append(d.solve_ms)
            return d

    for day in range(args.days):
        t = time.perf_counter()
        simulate_day(wh, Recording(time_limit_s=args.limit), gen.day(day), generate_fleet(wh, 0, day), day=day)
        walls.append(time.perf_counter() - t)
    print(f"baseline Myopic-ILP, {args.days} day(s), limit {args.limit} s:")
    print(f"  ILP build+solve per epoch: {describe(solve_ms)}")
    print(f"  whole decision per epoch (enumeration + scores + ILP): {describe(decide_ms)}")
    print(
        f"  one simulated day: median {statistics.median(walls):.2f} s -> 50 days ~ "
        f"{50 * statistics.median(walls) / 60:.1f} min serial"
    )

    big = BASELINE.replace(name="big", humans=25, agvs=25)
    epochs = []
    for seed in range(3):
        wh_b, workers, orders = peak_epoch(big, 100, seed=seed)
        state = EpochState(wh_b, 180, 900.0, tuple(workers), tuple(orders))
        t = time.perf_counter()
        choices = MyopicILP().choices(state)
        epochs.append((choices, (time.perf_counter() - t) * 1e3))
    reference = [solve_assignment(c, time_limit_s=30.0) for c, _ in epochs]  # long run: best bound
    for limit, cap in ((args.limit, None), (5.0, None), (args.limit, 200)):
        rows = []
        for (choices, prep), ref in zip(epochs, reference, strict=True):
            n_vars = sum(len(c.batch_scores) for c in choices)
            res = solve_assignment(choices, time_limit_s=limit, max_batches_per_worker=cap)
            bound = ref.bound if ref.bound is not None else float("nan")
            gap = (bound - res.objective) / abs(res.objective) if res.objective else float("nan")
            rows.append((prep, res.solve_ms, res.status + (" (greedy fallback)" if res.fallback else ""), gap, n_vars))
        label = f"limit {limit} s" + (f", best {cap} batches per worker" if cap else ", all batches")
        print(f"50 workers x 100 orders, {label} (3 epochs; gap vs the bound of a 30 s solve):")
        for prep, ms, status, gap, n in rows:
            print(
                f"  {n} batch variables: enumeration+scores {prep:.0f} ms, ILP build+solve {ms:.0f} ms, {status}, gap "
                f"{gap:.3%}"
            )
        print(f"  ILP median {statistics.median(r[1] for r in rows):.0f} ms, max {p99([r[1] for r in rows]):.0f} ms")


if __name__ == "__main__":
    main()
