"""Play one NeurADP model with its discount scaled at decision time, on held-out days, against Myopic-ILP.

A model is played with the γ it was trained with (``model_gamma``): the ILP's coefficients are
``immediate + γ·V``. This asks whether another weight on the learnt value would fill more: the
same model, coefficients ``immediate + m·γ·V`` for each multiplier ``m``, on the same held-out
days (pick them past the ones the model was selected on). Prints one line per multiplier, as
``heldout_compare.py`` does. Usage::

    .venv/bin/python benchmarks/decision_gamma.py --scenario baseline --from 20 --to 40 \\
        --mults 0.6,0.8,1,1.2,1.5 models/neuradp-baseline.pt
"""

from __future__ import annotations

import argparse
import copy
import sys
from pathlib import Path

from heldout_compare import add_day_args, heldout_days, play_and_report

from app.policies.neuradp.policy import NeurADPPolicy


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("model", type=Path, help="NeurADP model file (.pt)")
    add_day_args(ap, first=20, last=40)
    ap.add_argument("--mults", default="0.6,0.8,1,1.2,1.5", help="multipliers of the model's own γ, comma-separated")
    args = ap.parse_args()
    try:
        mults = [float(m) for m in args.mults.split(",")]
    except ValueError:
        sys.exit(f"error: --mults must be numbers separated by commas, got {args.mults!r}")
    if any(m < 0 for m in mults):
        sys.exit("error: --mults must not be negative")
    wh, days, ids = heldout_days(args, [args.model])
    base = NeurADPPolicy.from_model(args.model, warehouse=wh)  # read and checked once; the copies share its network
    policies = []
    for m in mults:
        pol = copy.copy(base)
        pol.gamma = base.gamma * m
        policies.append((f"γ × {m:g} = {pol.gamma:.3f}", pol))
    play_and_report(args.scenario, days, ids, policies)


if __name__ == "__main__":
    main()
