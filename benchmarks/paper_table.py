"""Produce the paper-style tables of docs/results.md: our replays next to the published figures.

Runs ``sim_client replay`` logic for each scenario (generated test days 0..N-1, seed 0) and
prints Markdown. Examples:
    .venv/bin/python benchmarks/paper_table.py --days 50 --jobs 2                       # baseline, all policies
    .venv/bin/python benchmarks/paper_table.py --days 10 --scenarios sensitivity --policies myopic-ilp,hf-20
"""

from __future__ import annotations

import argparse
import time

from app.domain.params import PRESETS
from app.domain.semantics import SEMANTICS
from app.policies.registry import BENCHMARK_POLICIES
from sim_client.replay import ReplaySpec, pct_increase, run_replay, summarise

PAPER_BASELINE = {
    "neuradp": 2051.46, "myopic-ilp": 1966.66, "hf-20": 1946.02, "hf-40": 1944.92, "hf-60": 1942.28,
    "rf-20": 1918.80, "rf-40": 1919.08, "rf-60": 1918.06,
}
PAPER_ROWS = {  # scenario -> (NeurADP, Myopic-ILP, HF-20)
    "baseline": (2051.46, 1966.66, 1946.02),
    "workers-10h-0a": (2066.24, 2019.24, 2027.26),
    "workers-0h-10a": (2007.36, 1880.76, 1826.42),
    "speed-h0.5-a1": (1711.06, 1651.30, 1510.86),
    "speed-h1-a0.5": (1617.18, 1552.20, 1566.28),
    "delay-10": (1846.62, 1722.38, 1695.52),
    "delay-20": (2053.70, 1935.16, 1934.34),
    "capacity-a2-h3": (2284.18, 2140.88, 2125.10),
    "capacity-a3-h2": (2262.90, 2115.02, 2121.90),
    "human-only-20": (2038.86, 1960.06, 1899.70),
    "human-only-40": (2019.36, 1899.98, 1872.00),
}


def main() -> None:
    ap = argparse.ArgumentParser()
    ap.add_argument("--days", type=int, default=50)
    ap.add_argument("--jobs", type=int, default=2)
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--scenarios", default="baseline", help="comma list, or 'sensitivity' for every paper row")
    ap.add_argument("--policies", default=",".join(BENCHMARK_POLICIES))
    ap.add_argument("--semantics", default="project", choices=tuple(SEMANTICS), help="how the floor is played (app/domain/semantics.py)")
    args = ap.parse_args()
    names = list(PAPER_ROWS) if args.scenarios == "sensitivity" else args.scenarios.split(",")
    policies = args.policies.split(",")
    for sc_name in names:
        sc = PRESETS[sc_name].replace(semantics=args.semantics)
        t0 = time.perf_counter()
        kw = {"neuradp": {"allow_mismatch": True}} if args.semantics != "project" else {}
        spec = ReplaySpec(scenario=sc, policies=policies, days=args.days, seed=args.seed, policy_kwargs=kw)
        res: dict[str, list] = {p: [] for p in policies}
        for pol, _, r in run_replay(spec, jobs=args.jobs):
            res[pol].append(r)
        sums = {p: summarise(p, sorted(res[p], key=lambda r: r.day)) for p in policies}
        ref = "neuradp" if "neuradp" in sums else policies[0]
        print(f"\n### {sc_name}: {args.days} test days (seed {args.seed}), {args.semantics} semantics, {time.perf_counter() - t0:.0f} s\n")
        print(f"| policy | seen | filled (mean ± sd) | % seen | delivery min | AGV battery % | % incr. {ref} | paper filled |")
        print("|---|---|---|---|---|---|---|---|")
        paper = PAPER_BASELINE if sc_name == "baseline" else dict(
            zip(("neuradp", "myopic-ilp", "hf-20"), PAPER_ROWS.get(sc_name, (None, None, None)), strict=True)
        )
        for p, s in sums.items():
            inc = "-" if p == ref else f"{pct_increase(sums[ref], s):+.2f}"
            pf = paper.get(p)
            print(
                f"| {p} | {s.seen_mean:,.2f} | {s.filled_mean:,.2f} ± {s.filled_std:.2f} | {s.filled_pct:.2f} | "
                f"{s.delivery_mean:.2f} | {s.agv_battery_mean:.2f} | {inc} | {f'{pf:,.2f}' if pf else '-'} |"
            )


if __name__ == "__main__":
    main()
