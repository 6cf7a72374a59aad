"""Quick paper-style tables on stdout: our replays next to the published figures (no database).

The full, resumable set of tables and figures is ``sim_client paper`` (sim_client/paper/config.py, which
holds the published figures this script prints beside ours); this script stays for quick looks.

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
from sim_client.paper import PAPER_BASELINE, PAPER_ROWS
from sim_client.replay import pct_increase, run_replay, summarise
from sim_client.spec import ReplaySpec


def main() -> None:
    ap = argparse.ArgumentParser()
    ap.add_argument("--days", type=int, default=50)
    ap.add_argument("--jobs", type=int, default=2)
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--scenarios", default="baseline", help="comma list, or 'sensitivity' for every paper row")
    ap.add_argument("--policies", default=",".join(BENCHMARK_POLICIES))
    ap.add_argument(
        "--semantics",
        default="project",
        choices=tuple(SEMANTICS),
        help="how the floor is played (app/domain/semantics.py)",
    )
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
        print(
            f"\n### {sc_name}: {args.days} test days (seed {args.seed}), {args.semantics} semantics, "
            f"{time.perf_counter() - t0:.0f} s\n"
        )
        print(
            f"| policy | seen | filled (mean ± sd) | % seen | delivery min | AGV battery % | % incr. {ref} | paper "
            "filled |"
        )
        print("|---|---|---|---|---|---|---|---|")
        paper = (
            PAPER_BASELINE
            if sc_name == "baseline"
            else dict(zip(("neuradp", "myopic-ilp", "hf-20"), PAPER_ROWS.get(sc_name, (None, None, None)), strict=True))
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
