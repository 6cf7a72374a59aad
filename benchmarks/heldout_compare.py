"""Compare NeurADP model files on held-out days that chose none of them, against Myopic-ILP.

A training run keeps its best evaluation on held-out days 500,000 … 500,000+E−1 (``--eval-days
E``), so its figure there is an optimistic pick. To decide between two such models (say, a
shipped model and a retrained one) without touching the test days, play both on held-out days
past the ones either run selected on: ``--from E --to E+K``. Every model and Myopic-ILP play the
same days (the trainer's own held-out days: order generator seed 0, generated fleets). Prints one
line per model: orders filled, points of orders seen over Myopic-ILP (mean and sd over the
days), and on how many days it is ahead. Usage::

    .venv/bin/python benchmarks/heldout_compare.py --scenario workers-10h-0a --from 10 --to 30 \\
        models/neuradp-workers-10h-0a.pt runs/workers-10h-0a.pt
"""

from __future__ import annotations

import argparse
import statistics
import sys
from pathlib import Path
from typing import Any

from app.domain.params import PRESETS
from app.domain.warehouse import Warehouse
from app.policies.myopic import MyopicILP
from app.policies.neuradp.policy import NeurADPPolicy
from sim_client.training.days import TrainingDays


def add_day_args(ap: argparse.ArgumentParser, first: int, last: int) -> None:
    """The options that pick the held-out days: scenario, day range, order seed, semantics."""
    ap.add_argument("--scenario", default="baseline", help="preset name")
    ap.add_argument("--from", dest="first", type=int, default=first, help="first held-out day (0 = day 500,000)")
    ap.add_argument("--to", dest="last", type=int, default=last, help="held-out days up to this one, exclusive")
    ap.add_argument("--seed", type=int, default=0, help="order generator seed")
    ap.add_argument(
        "--semantics",
        choices=["project", "authors"],
        default=None,
        help="floor rules (default: the preset's own, project)",
    )


def heldout_days(args: argparse.Namespace, models: list[Path]) -> tuple[Warehouse, TrainingDays, list[int]]:
    """The warehouse, the trainer's days and the held-out day ids that :func:`add_day_args`' options name;
    exits with a one-line error on an unknown scenario, an empty range or a missing model file."""
    if args.scenario not in PRESETS:
        sys.exit(f"error: unknown scenario {args.scenario!r}")
    if not 0 <= args.first < args.last:
        sys.exit("error: need 0 <= --from < --to")
    for m in models:
        if not m.is_file():
            sys.exit(f"error: model file {m} not found")
    sc = PRESETS[args.scenario]
    if args.semantics is not None:
        sc = sc.replace(semantics=args.semantics)
    wh = Warehouse.from_scenario(sc)
    days = TrainingDays(wh, seed=args.seed, eval_days=args.last)
    return wh, days, days.eval_ids()[args.first : args.last]


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("models", nargs="+", type=Path, help="NeurADP model files (.pt)")
    add_day_args(ap, first=10, last=30)
    args = ap.parse_args()
    wh, days, ids = heldout_days(args, args.models)
    policies = [(str(m), NeurADPPolicy.from_model(m, warehouse=wh)) for m in args.models]
    play_and_report(args.scenario, days, ids, policies)


def play_and_report(scenario: str, days: TrainingDays, ids: list[int], policies: list[tuple[str, Any]]) -> None:
    """Play Myopic-ILP and each named policy on the day ids ``ids``; print each one's margin over Myopic-ILP."""
    policies = [("myopic-ilp", MyopicILP(time_limit_s=1.0)), *policies]
    filled: dict[str, list[int]] = {}
    for name, pol in policies:
        filled[name], seen = days.play(pol, ids)  # the same days: the same orders seen by every policy
        print(f"{name}: {len(ids)} days played", file=sys.stderr, flush=True)
    mean_seen = statistics.fmean(seen)
    my = filled["myopic-ilp"]
    print(
        f"{scenario}, held-out days {ids[0]}–{ids[-1]} ({len(ids)}): {mean_seen:,.1f} seen, "
        f"Myopic-ILP {statistics.fmean(my):,.2f}"
    )
    for name, _ in policies[1:]:
        pts = [100.0 * (a - b) / mean_seen for a, b in zip(filled[name], my, strict=True)]
        sd = statistics.stdev(pts) if len(pts) > 1 else 0.0
        ahead = sum(p > 0 for p in pts)
        print(
            f"{name}: {statistics.fmean(filled[name]):,.2f} filled, {statistics.fmean(pts):+.2f} ± {sd:.2f} "
            f"points over Myopic-ILP, ahead on {ahead} of {len(pts)} days"
        )


if __name__ == "__main__":
    main()
