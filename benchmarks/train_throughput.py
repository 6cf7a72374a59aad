"""Training throughput: days per minute of the serial trainer vs `train --ray` on a local runtime.

Run: .venv/bin/python benchmarks/train_throughput.py [--days 4] [--jobs 2] [--scenario baseline]

Trains ``--days`` days of the scenario from scratch with the default recipe, once with the
serial :class:`~sim_client.training.Trainer` and once with
:class:`~sim_client.training.distributed.RayTrainer` (a local Ray runtime with ``--jobs``
CPUs and collectors), and prints for each the wall time of the training days (from the
trainer's own clock, evaluation excluded: ``eval_every`` is set past the last day and the
final evaluation is not timed; Ray's start-up is timed separately) and the days per minute.
The Ray figure also splits the driver's time into waiting for collectors and learning. With
the default ``learn_start`` (576 experiences: two days) the first two days only collect, so
use at least 4 days for a figure with learning in it.
The models are written to a temporary folder and removed.
"""

from __future__ import annotations

import argparse
import contextlib
import tempfile
import time
from pathlib import Path

from app.domain.params import scenario
from app.domain.warehouse import Warehouse
from sim_client.training import TrainConfig, Trainer
from sim_client.training.distributed import RayTrainer

ROOT = Path(__file__).resolve().parents[1]


class _Stop(Exception):
    pass


def _days_wall(trainer: Trainer, days: int) -> float:
    """Wall seconds of ``days`` training days (the trainer's clock when the last day is done)."""
    seen: list[float] = []

    def on_day(info: dict) -> None:
        seen.append(float(info["wall_s"]))
        if len(seen) == days:
            raise _Stop  # before the final evaluation

    with contextlib.suppress(_Stop):
        trainer.train(on_day=on_day)
    return seen[-1]


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--days", type=int, default=4)
    ap.add_argument("--jobs", type=int, default=2)
    ap.add_argument("--scenario", default="baseline")
    ap.add_argument("--skip-serial", action="store_true")
    args = ap.parse_args()
    wh = Warehouse.from_scenario(scenario(args.scenario))
    cfg = TrainConfig(days=args.days + 1, eval_every=10**6)
    with tempfile.TemporaryDirectory() as tmp:
        rows = []
        if not args.skip_serial:
            s = _days_wall(Trainer(wh, cfg, Path(tmp) / "serial"), args.days)
            rows.append(("serial", s, None))
        import ray

        t0 = time.perf_counter()
        ray.init(
            address="local", num_cpus=args.jobs, include_dashboard=False, logging_level="WARNING", log_to_driver=False
        )
        start = time.perf_counter() - t0
        try:
            rt = RayTrainer(wh, cfg, Path(tmp) / "ray", jobs=args.jobs)
            r = _days_wall(rt, args.days)
            rows.append((f"ray local, {args.jobs} collectors", r, (rt.wait_s, rt.learn_s)))
        finally:
            ray.shutdown()
    print(f"{args.scenario}: {args.days} training days, default recipe (ray.init took {start:.1f} s, not counted)")
    base = rows[0][1] if not args.skip_serial else None
    for name, wall, split in rows:
        extra = f"; driver waited {split[0]:.0f} s, learnt {split[1]:.0f} s" if split else ""
        ratio = f", {base / wall:.2f}x serial" if base else ""
        print(f"  {name:28s} {wall:7.1f} s  {args.days / wall * 60:6.2f} days/min{ratio}{extra}")


if __name__ == "__main__":
    main()
