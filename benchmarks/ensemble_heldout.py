"""An ensemble of NeurADP models (the mean of their values) against each of them, on held-out days.

Several training seeds of one config give several value networks; averaging their values is the
cheapest way to lower the variance of V. This plays every member, their ensemble (the members'
mean value in the same assignment ILP, at the first member's γ) and Myopic-ILP on the same
held-out days (the trainer's own: order generator seed 0, generated fleets; ``--from/--to`` as in
``heldout_compare.py``, past the days the runs selected on). The members must read the same
features. Prints one line per policy: orders filled, points of orders seen over Myopic-ILP (mean
± sd over the days), days ahead. Usage::

    .venv/bin/python benchmarks/ensemble_heldout.py --scenario baseline --from 20 --to 40 \
        runs/A-s0.pt runs/A-s1.pt runs/A-s2.pt
"""

from __future__ import annotations

import argparse
import sys
from pathlib import Path
from typing import Any

import torch
from heldout_compare import play_and_report
from torch import nn

from app.domain.params import PRESETS
from app.domain.warehouse import Warehouse
from app.policies.neuradp.model import ValueNet, load_model
from app.policies.neuradp.policy import NeurADPPolicy, model_gamma
from sim_client.training.days import TrainingDays


class MeanValue(nn.Module):
    """The mean of several value networks that read the same features."""

    def __init__(self, nets: list[ValueNet]) -> None:
        super().__init__()
        self.members = nn.ModuleList(nets)
        self.cfg = nets[0].cfg

    def forward(self, nodes: torch.Tensor, floats: torch.Tensor) -> torch.Tensor:
        return torch.stack([m(nodes, floats) for m in self.members]).mean(0)

    def demand_map(self) -> Any:
        return self.members[0].demand_map()


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("models", nargs="+", type=Path, help="NeurADP model files (.pt), two or more")
    ap.add_argument("--scenario", default="baseline", help="preset name")
    ap.add_argument("--from", dest="first", type=int, default=20, help="first held-out day (0 = day 500,000)")
    ap.add_argument("--to", dest="last", type=int, default=40, help="held-out days up to this one, exclusive")
    args = ap.parse_args()
    if args.scenario not in PRESETS:
        sys.exit(f"error: unknown scenario {args.scenario!r}")
    if not 0 <= args.first < args.last:
        sys.exit("error: need 0 <= --from < --to")
    if len(args.models) < 2:
        sys.exit("error: an ensemble needs two or more model files")
    for m in args.models:
        if not m.is_file():
            sys.exit(f"error: model file {m} not found")
    wh = Warehouse.from_scenario(PRESETS[args.scenario])
    loaded = [load_model(m, wh) for m in args.models]
    if len({n.cfg.features for n, _ in loaded}) > 1:
        sys.exit("error: the members read different feature versions")
    days = TrainingDays(wh, seed=0, eval_days=args.last)
    ids = days.eval_ids()[args.first : args.last]
    policies: list[tuple[str, Any]] = [
        (str(m), NeurADPPolicy(n, gamma=model_gamma(meta))) for m, (n, meta) in zip(args.models, loaded, strict=True)
    ]
    policies.append(
        ("ensemble", NeurADPPolicy(MeanValue([n for n, _ in loaded]).eval(), gamma=model_gamma(loaded[0][1])))
    )  # type: ignore[arg-type]
    play_and_report(args.scenario, days, ids, policies)


if __name__ == "__main__":
    main()
