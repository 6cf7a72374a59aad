"""Why orders are lost, per policy: the mean orders per day in each class of :mod:`sim_client.lost_orders`.

Plays Myopic-ILP and each model on held-out days (the trainer's days past the ones a model run
selects on, as ``heldout_compare.py``) and classifies every order at its own epoch: taken, passed
(a worker that could take it got no new order), contended (every worker that could take it got
other orders), no free worker, out of reach (free workers of its kind, none able to deliver it by
its deadline from where it stood: reachable from its own node, or beyond any position). Usage::

    .venv/bin/python benchmarks/lost_orders.py --scenario delay-10 --from 10 --to 15 --model models/neuradp-delay-10.pt
"""

from __future__ import annotations

import argparse
import statistics
from pathlib import Path

from heldout_compare import add_day_args, heldout_days

from app.policies.base import Policy
from app.policies.myopic import MyopicILP
from app.policies.neuradp.policy import NeurADPPolicy
from sim_client.lost_orders import CLASSES, Classified


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    add_day_args(ap, first=10, last=15)
    ap.add_argument("--model", type=Path, action="append", default=[], help="NeurADP model file (repeatable)")
    args = ap.parse_args()
    wh, days, ids = heldout_days(args, args.model)
    policies: list[tuple[str, Policy]] = [("myopic-ilp", MyopicILP(time_limit_s=1.0))]
    policies += [(str(m), NeurADPPolicy.from_model(m, warehouse=wh)) for m in args.model]
    print(f"{args.scenario}, held-out days {ids[0]}–{ids[-1]} ({len(ids)}), orders per day:")
    print("| policy | seen | " + " | ".join(CLASSES) + " |")
    print("|---|---|" + "---|" * len(CLASSES))
    for name, pol in policies:
        c = Classified(pol)
        filled, seen = days.play(c, ids)
        n = len(ids)
        cells = " | ".join(f"{c.counts[k] / n:,.1f}" for k in CLASSES)
        print(
            f"| {name} (filled {statistics.fmean(filled):,.1f}) | {statistics.fmean(seen):,.1f} | {cells} |", flush=True
        )


if __name__ == "__main__":
    main()
