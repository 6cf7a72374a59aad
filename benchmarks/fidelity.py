"""Fidelity: replay the authors' recorded baseline days with their fleets and compare.

Reads ../shared/data/authors-baseline (not part of the project; tests never need it) and
compares each policy's orders filled per day with the figures the authors' own simulator
gives on those days (SCENARIO.md): HF-20 1,944.7, RF-20 1,918.4, Myopic-ILP 1,966.5.

Run: .venv/bin/python benchmarks/fidelity.py --days 100 --jobs 2
"""

from __future__ import annotations

import argparse
import statistics
import sys
import time
from pathlib import Path

from app.domain.params import BASELINE
from sim_client.replay import ReplaySpec, run_replay, summarise

REFERENCE = {"hf-20": 1944.7, "rf-20": 1918.4, "myopic-ilp": 1966.5}
PAPER = {"hf-20": 1946.02, "rf-20": 1918.80, "myopic-ilp": 1966.66}


def main() -> None:
    ap = argparse.ArgumentParser()
    ap.add_argument("--data", default=str(Path(__file__).resolve().parents[2] / "shared/data/authors-baseline"))
    ap.add_argument("--days", type=int, default=100)
    ap.add_argument("--jobs", type=int, default=2)
    ap.add_argument("--policies", default="hf-20,rf-20,myopic-ilp")
    ap.add_argument("--hold-reward", default="zero")
    args = ap.parse_args()
    data = Path(args.data)
    if not (data / "orders.csv").exists():
        sys.exit(f"error: no recorded days at {data} (expected orders.csv and initial_fleet.json)")
    policies = args.policies.split(",")
    spec = ReplaySpec(
        scenario=BASELINE,
        policies=policies,
        days=args.days,
        orders_file=str(data / "orders.csv"),
        fleet_file=str(data / "initial_fleet.json"),
        policy_kwargs={"myopic-ilp": {"hold_reward": args.hold_reward}},
    )
    t0 = time.perf_counter()
    results: dict[str, list] = {p: [] for p in policies}
    for pol, _, res in run_replay(spec, jobs=args.jobs):
        results[pol].append(res)
    wall = time.perf_counter() - t0
    print(f"recorded days 0-{args.days - 1} with their fleets ({wall:.0f} s, {args.jobs} job(s)):")
    print(f"{'policy':<12}{'seen':>10}{'filled':>20}{'accepted':>10}{'authors sim':>13}{'diff':>9}{'paper':>10}{'delivery':>10}{'AGV batt':>10}")
    for pol in policies:
        s = summarise(pol, results[pol])
        acc = statistics.fmean(r.accepted for r in results[pol])
        ref = REFERENCE.get(pol)
        diff = f"{(s.filled_mean - ref) / ref:+.2%}" if ref else "-"
        print(
            f"{pol:<12}{s.seen_mean:>10.2f}{s.filled_mean:>12.2f} ± {s.filled_std:<5.2f}{acc:>10.2f}"
            f"{ref if ref else '-':>13}{diff:>9}{PAPER.get(pol, '-'):>10}{s.delivery_mean:>10.2f}{s.agv_battery_mean:>10.2f}"
        )


if __name__ == "__main__":
    main()
