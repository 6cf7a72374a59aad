"""The day bound's cost and tightness: the trip bound (sim_client/bound.py) beside the old share LP.

For each scenario and test day (order seed 0, generated fleets: the days ``sim_client paper``
and ``replay`` use) it prints the orders seen, the trip bound, its columns and seconds, and
with ``--old`` the share LP's bound (``lp-v2``, sim_client/bound_shares.py) and seconds; then
the median CPU seconds of a day (the process's own time: a fair figure on a loaded machine,
where wall seconds are not) and the mean bounds per scenario. One process, one core.

Run: .venv/bin/python benchmarks/bound.py --scenarios baseline,capacity-a2-h3 --days 10 [--old]
"""

from __future__ import annotations

import argparse
import statistics
import time

from app.domain.params import PRESETS
from app.domain.warehouse import Warehouse
from sim_client.arrivals import OrderGenerator
from sim_client.bound import day_bound
from sim_client.bound_shares import share_bound
from sim_client.fleet import generate_fleet


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--scenarios", default="baseline", help="comma list of scenario presets")
    ap.add_argument("--days", type=int, default=5, help="test days 0..N-1")
    ap.add_argument("--first", type=int, default=0, help="first test day")
    ap.add_argument("--old", action="store_true", help="also solve the old share LP")
    ap.add_argument("--only-old", action="store_true", help="solve the old share LP only")
    args = ap.parse_args()
    for name in args.scenarios.split(","):
        sc = PRESETS[name]
        wh = Warehouse.from_scenario(sc)
        gen = OrderGenerator(sc, 0)
        walls, cpus, olds, news, seens = [], [], [], [], []
        for day in range(args.first, args.first + args.days):
            epochs, fleet = gen.day(day), generate_fleet(wh, 0, day)
            seens.append(sum(len(e) for e in epochs[: sc.epochs]))
            line = f"{name} day {day}: seen {seens[-1]}"
            if not args.only_old:
                t, c = time.perf_counter(), time.process_time()
                b = day_bound(wh, epochs, fleet, day=day)
                walls.append(time.perf_counter() - t)
                cpus.append(time.process_time() - c)
                news.append(b.bound)
                line += (
                    f", trip bound {b.bound} (LP {b.lp:.2f}, {b.columns} columns, "
                    f"{walls[-1]:.1f} s, {cpus[-1]:.1f} s CPU)"
                )
            if args.old or args.only_old:
                c = time.process_time()
                o = share_bound(wh, epochs, fleet, day=day)
                olds.append(o.bound)
                line += f", share bound {o.bound} ({time.process_time() - c:.1f} s CPU)"
            print(line, flush=True)
        summary = f"{name}: {len(seens)} days, mean seen {statistics.fmean(seens):.1f}"
        if cpus:
            summary += (
                f", trip bound median {statistics.median(cpus):.1f} s CPU a day (max {max(cpus):.1f}; "
                f"wall median {statistics.median(walls):.1f} s), mean trip bound {statistics.fmean(news):.1f}"
            )
        if olds:
            summary += f", mean share bound {statistics.fmean(olds):.1f}"
        print(summary, flush=True)


if __name__ == "__main__":
    main()
