"""How much of the room between Myopic-ILP and the upper bound NeurADP takes, per paper scenario.

Share = (NeurADP − Myopic-ILP) / (bound − Myopic-ILP) on the test days that have a bound
(``--days K``: days 0 … K−1, the paper command's ``--bound-days``). It reads the days from a
``sim_client paper`` results database (``--db``, the same URL) and simulates only what is not
in it (same scenario, policy, seed, time limit and model). Prints a Markdown table. Usage::

    python benchmarks/gap_share.py --db sqlite:///paper.db --days 10
"""

from __future__ import annotations

import argparse
import statistics
import sys

from sim_client.paper import BOUND, PAPER_SCENARIOS, PaperConfig, run_paper


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--db", required=True, help="results database of `sim_client paper` (SQLAlchemy URL)")
    ap.add_argument("--days", type=int, default=10, help="test days 0..K-1 (those with a bound)")
    ap.add_argument("--scenarios", default=",".join(PAPER_SCENARIOS), help="comma list")
    args = ap.parse_args()
    scenarios = [s for s in args.scenarios.split(",") if s]
    unknown = [s for s in scenarios if s not in PAPER_SCENARIOS]
    if unknown or args.days < 1:
        sys.exit(f"error: unknown scenario(s) {', '.join(unknown)}" if unknown else "error: --days must be >= 1")
    cfg = PaperConfig(
        days=args.days,
        bound_days=args.days,
        scenarios=scenarios,
        policies=["neuradp", "myopic-ilp", "hf-20"],
        db=args.db,
        figures=None,
    )
    res = run_paper(cfg, progress=True)
    if res.simulated:
        print(f"({len(res.simulated)} day(s) were not in {args.db} and were simulated)", file=sys.stderr)

    def mean(s: str, p: str) -> float | None:
        d = res.days.get((s, p), {})
        return (
            statistics.fmean(d[i]["filled"] for i in range(args.days))
            if all(i in d for i in range(args.days))
            else None
        )

    def f(x: float | None) -> str:
        return "-" if x is None else f"{x:,.1f}"

    print(
        f"| scenario (test days 0–{args.days - 1}) | bound | NeurADP | Myopic-ILP | HF-20 | room: bound − Myopic-ILP "
        "| share NeurADP takes |"
    )
    print("|---|---|---|---|---|---|---|")
    for s in scenarios:
        b, n, y, h = mean(s, BOUND), mean(s, "neuradp"), mean(s, "myopic-ilp"), mean(s, "hf-20")
        room = None if b is None or y is None else b - y
        share = "-" if room is None or n is None or y is None or room <= 0 else f"{(n - y) / room * 100:.0f} %"
        print(f"| {s} | {f(b)} | {f(n)} | {f(y)} | {f(h)} | {f(room)} | {share} |")


if __name__ == "__main__":
    main()
