"""What a TD target costs: the ILP on every sampled experience vs the separable fast path vs the target cache.

Fills a replay buffer with ``--days`` baseline training days (no learning), or takes the buffer
and networks of a training checkpoint (``--checkpoint``: a trained network, where far more
epochs need the ILP), then times the target computation of ``--steps`` batches of ``--batch``
experiences sampled from it:

* ``ilp``: the old trainer's rule, one CP-SAT solve per sampled experience per step;
* ``batched``: the same ILPs as one CP-SAT model per step, order indices offset per epoch, as
  an earlier trainer did (docs/history.md); like it, it offsets the ``-1`` padding of one-order batches
  too, which couples each epoch to the previous one (docs/training.md);
* ``fast-each``: the separable fast path, the other epochs' ILPs solved one by one;
* ``fast``: the joint choice from the per-worker maxima when no two workers' best batches
  share an order (exact), the ILP otherwise;
* ``cached``: ``fast`` + targets cached until the next hard target-network copy (every 288 steps).

Prints the median ms per step, the share of targets that needed the ILP, and the share the cache served.
Run from the repository root: ``.venv/bin/python benchmarks/training_targets.py``.
"""

from __future__ import annotations

import argparse
import statistics
import time
from pathlib import Path

import numpy as np

from app.domain.params import BASELINE
from app.domain.warehouse import Warehouse
from app.policies.ilp import solve_assignment
from app.policies.neuradp.model import value_of
from app.policies.neuradp.policy import chosen_rows, worker_choices
from sim_client.training import TrainConfig, Trainer


def parse_args() -> argparse.Namespace:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--days", type=int, default=2)
    ap.add_argument("--steps", type=int, default=100)
    ap.add_argument("--batch", type=int, default=32)
    ap.add_argument(
        "--checkpoint",
        type=Path,
        help="a baseline training checkpoint (<out>.ckpt.pt) to take the buffer and networks from",
    )
    ap.add_argument("--modes", default="ilp,batched,fast-each,fast,cached")
    return ap.parse_args()


def trainer_with_buffer(wh: Warehouse, args: argparse.Namespace) -> Trainer:
    """A trainer whose replay buffer holds experiences: from ``--checkpoint``, or from ``--days`` days played."""
    if args.checkpoint is not None:
        import shutil
        import tempfile

        import torch

        ck = torch.load(args.checkpoint, map_location="cpu", weights_only=False)
        tmp = Path(tempfile.mkdtemp()) / "bench"
        shutil.copy(args.checkpoint, tmp.with_name("bench.ckpt.pt"))
        tr = Trainer(wh, TrainConfig(**ck["cfg"]), tmp)
        tr.load_checkpoint()
        print(
            f"buffer: {len(tr.buffer)} experiences from checkpoint {args.checkpoint} ({tr.state.days_done} days "
            "trained)"
        )
    else:
        tr = Trainer(wh, TrainConfig(days=args.days, learn_start=10**9, explore_start=0.2), "/tmp/bench-targets")
        t0 = time.perf_counter()
        for d in range(args.days):
            tr.train_day(d)
        print(f"buffer: {len(tr.buffer)} experiences from {args.days} day(s) in {time.perf_counter() - t0:.1f} s")
    return tr


def main() -> None:
    args = parse_args()
    wh = Warehouse.from_scenario(BASELINE)
    tr = trainer_with_buffer(wh, args)
    torch_net = tr.target
    rng = np.random.default_rng(0)
    batches = [rng.integers(0, len(tr.buffer), size=args.batch) for _ in range(args.steps)]

    def live(idx: np.ndarray):  # type: ignore[no-untyped-def]
        """The sampled experiences that have a next epoch, with the target network's values of its candidates."""
        for i in idx:
            e = tr.buffer.items[int(i)]
            if e.cands is not None:
                yield e, value_of(torch_net, e.cands.nodes, e.cands.floats)

    def ilp_targets(idx: np.ndarray) -> None:
        for e, v in live(idx):
            res = solve_assignment(worker_choices(e.cands, v, tr.cfg.gamma), time_limit_s=1.0)
            rows = chosen_rows(e.cands, res)
            _ = e.cands.immediate[rows] + tr.cfg.gamma * v[rows]

    def batched_targets(idx: np.ndarray) -> None:
        """All sampled experiences' ILPs as one CP-SAT model (independent blocks, order indices offset)."""
        from app.policies.ilp import WorkerChoices

        workers: list[WorkerChoices] = []
        spans = []
        off = 0
        for e, v in live(idx):
            wcs = worker_choices(e.cands, v, tr.cfg.gamma)
            n_orders = 1 + max((o for wc in wcs for b in wc.batches for o in b), default=-1)
            for wc in wcs:
                workers.append(
                    WorkerChoices(
                        [tuple(o + off for o in b) for b in wc.batches],
                        wc.batch_scores,
                        wc.hold_score,
                        wc.charge_score,
                        wc.hold_allowed,
                    )
                )
            spans.append(len(wcs))
            off += n_orders
        solve_assignment(workers, time_limit_s=1.0)

    def each_targets(idx: np.ndarray) -> None:
        """The separable fast path; every other epoch's ILP solved on its own."""
        from sim_client.training.targets import joint_best_rows

        for e, v in live(idx):
            rows, solved = joint_best_rows(e.cands, v, tr.cfg.gamma, time_limit_s=1.0)
            tr.state.targets += 1
            tr.state.targets_solved += int(solved)
            _ = e.cands.immediate[rows] + tr.cfg.gamma * v[rows]

    def run(mode: str) -> tuple[list[float], float, float]:
        ms: list[float] = []
        tr.state.targets = tr.state.targets_cached = tr.state.targets_solved = 0
        tr._tcache.clear()
        for idx in batches:
            t = time.perf_counter()
            if mode == "ilp":
                ilp_targets(idx)
            elif mode == "batched":
                batched_targets(idx)
            elif mode == "fast-each":
                each_targets(idx)
            else:
                tr.targets(idx)
                if mode == "fast":
                    tr._tcache.clear()
            ms.append((time.perf_counter() - t) * 1e3)
        s = tr.state
        computed = max(1, s.targets - s.targets_cached)
        return ms, s.targets_solved / computed, s.targets_cached / max(1, s.targets)

    print(f"{'mode':8} {'median ms/step':>15} {'p90 ms/step':>12} {'ILP share':>10} {'cache share':>12}")
    for mode in args.modes.split(","):
        ms, solved, cached = run(mode)
        ilp = "1.00" if mode in ("ilp", "batched") else f"{solved:.2f}"
        print(f"{mode:8} {statistics.median(ms):15.1f} {np.percentile(ms, 90):12.1f} {ilp:>10} {cached:12.2f}")


if __name__ == "__main__":
    main()
