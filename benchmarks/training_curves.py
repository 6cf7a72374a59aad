"""Learning curves from trained models' metadata: eval fill per training day, margin over Myopic-ILP.

Reads the ``.json`` beside each model (``eval_history``: every evaluation of the run on its
held-out days, with Myopic-ILP on the same days) and prints one row per evaluation, plus the
best and the last evaluation; with ``--by-variant``, then per variant (the file name without a
trailing ``-s<seed>``: ``big-s0.json``, ``big-s1.json`` … are variant ``big``) the mean ± sd
over its seeds of the margin at each evaluation day, of the best and of the last evaluation.
Usage::

    .venv/bin/python benchmarks/training_curves.py /tmp/runs/old.json /tmp/runs/new-s0.json ...
    .venv/bin/python benchmarks/training_curves.py --by-variant /tmp/runs/*-s?.json --plot curves.png

``--plot PATH`` draws the per-variant mean (line) and min–max over seeds (band) per evaluation day.
"""

from __future__ import annotations

import argparse
import json
import re
import statistics
import sys
from collections import defaultdict
from pathlib import Path


def seen_mean(meta: dict) -> float:
    """Mean orders seen on the run's evaluation days (stored by the new trainer; regenerated for old metadata)."""
    if meta.get("eval_seen"):
        return statistics.fmean(meta["eval_seen"])
    from app.domain.params import Scenario
    from sim_client.arrivals import OrderGenerator

    gen = OrderGenerator(Scenario.from_dict(dict(meta["scenario"])), meta["order_seed"])
    return statistics.fmean(sum(len(e) for e in gen.day(d)) for d in meta["eval_day_indices"])


def _msd(xs: list[float]) -> str:
    return f"{statistics.fmean(xs):+.2f} ± {statistics.stdev(xs):.2f}" if len(xs) > 1 else f"{xs[0]:+.2f}"


def plot(groups: dict[str, list[tuple[dict[int, float], float, float]]], path: str) -> None:
    """Per variant: the mean margin over its seeds per evaluation day, the band from the lowest to the highest seed."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, ax = plt.subplots(figsize=(7, 4))
    for name, runs in groups.items():
        days = sorted(set().union(*(c for c, _, _ in runs)))
        xs = [[c[d] for c, _, _ in runs if d in c] for d in days]
        ax.plot(days, [statistics.fmean(x) for x in xs], marker="o", label=f"{name} ({len(runs)} seeds)")
        ax.fill_between(days, [min(x) for x in xs], [max(x) for x in xs], alpha=0.15)
    ax.axhline(0.0, color="grey", lw=0.8)
    ax.set_xlabel("training days")
    ax.set_ylabel("points of orders seen over Myopic-ILP\n(held-out days)")
    ax.legend(fontsize=8)
    ax.grid(alpha=0.3)
    fig.tight_layout()
    fig.savefig(path, dpi=120)
    print(f"wrote {path}")


def main(paths: list[str], by_variant: bool = False, plot_path: str | None = None) -> None:
    #: variant -> per file: {eval day: points}, best points, last points
    groups: dict[str, list[tuple[dict[int, float], float, float]]] = defaultdict(list)
    for p in paths:
        try:
            meta = json.loads(Path(p).read_text())
            meta["eval_history"]
        except (OSError, ValueError, KeyError, TypeError) as exc:
            print(f"error: {p}: not a trained model's metadata ({type(exc).__name__}: {exc})", file=sys.stderr)
            raise SystemExit(2) from None
        hist = meta["eval_history"]
        my = meta.get("myopic_eval_filled_mean") or hist[0]["myopic_mean"]
        seen = seen_mean(meta)
        days = meta.get("eval_day_indices") or []
        print(
            f"{p}: {meta.get('trainer', 'old trainer (app/policies/neuradp/training.py)')}, "
            f"{meta['training_days']} training days, eval days {days[0] if days else '?'}..{days[-1] if days else '?'} "
            f"({len(days)}), Myopic-ILP {my:.1f}, train wall {meta['train_wall_s']:.0f} s"
        )
        for h in hist:
            pts = 100.0 * (h["eval_filled_mean"] - my) / seen
            print(
                f"  day {h['training_day']:3d}: {h['eval_filled_mean']:8.1f}  {pts:+6.2f} "
                f"points{'  best' if h['best'] else ''}"
            )
        fills = [h["eval_filled_mean"] for h in hist]
        print(
            f"  best {max(fills):.1f} (day {hist[fills.index(max(fills))]['training_day']}), last {fills[-1]:.1f}, "
            f"last - best {100.0 * (fills[-1] - max(fills)) / seen:+.2f} points; orders seen {seen:.1f}"
        )
        curve = {h["training_day"]: 100.0 * (h["eval_filled_mean"] - my) / seen for h in hist}
        groups[re.sub(r"-s\d+$", "", Path(p).stem)].append(
            (curve, max(curve.values()), curve[hist[-1]["training_day"]])
        )
    if plot_path:
        plot(groups, plot_path)
    if not by_variant:
        return
    print("\nper variant, points over Myopic-ILP on the held-out days, mean ± sd over seeds:")
    for name, runs in groups.items():
        days = sorted(set().union(*(c for c, _, _ in runs)))
        cells = []
        for d in days:
            xs = [c[d] for c, _, _ in runs if d in c]
            cells.append(f"day {d}: {_msd(xs)} (n={len(xs)})")
        print(f"  {name} ({len(runs)} runs): " + "; ".join(cells))
        print(f"    best {_msd([b for _, b, _ in runs])}, last {_msd([last for _, _, last in runs])}")


if __name__ == "__main__":
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("metadata", nargs="+", help="the .json written beside a model by `sim_client train`")
    ap.add_argument("--by-variant", action="store_true", help="also mean ± sd per variant (file name less -s<seed>)")
    ap.add_argument("--plot", help="draw the per-variant curves into this PNG file")
    a = ap.parse_args()
    main(a.metadata, a.by_variant, a.plot)
