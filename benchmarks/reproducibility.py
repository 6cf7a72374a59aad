"""Benchmark: the same requests, the same answers? One NeurADP day posted twice to fresh warehouses, per setting.

For each setting of ``DISPATCH_REPRODUCIBLE`` (``true``: the ILP's search bounded by CP-SAT's
deterministic time, the default; ``false``: by the wall clock) the simulator plays the same seeded
day twice, closed loop, through the service embedded in this process (a fresh warehouse each
time, the real app: validation, engine, policy, database), and compares every answer of the
second run with the first (decisions, unassigned and at-risk orders, objective; ``solve_ms``
aside). Prints, per setting: orders accepted in each run, the first epoch whose answer differs,
the searches the limit stopped before optimality, and the decision time (the answers'
``solve_ms``: enumeration, scoring and search) median, p99 and mean. Then what reproducibility
costs, paired: the same day once more with the policy called directly, every epoch's state
decided under both settings in turn (alternating which goes first), the floor following the
reproducible answer: how often the two agree, both decision times and their per-epoch ratio.

    .venv/bin/python benchmarks/reproducibility.py                      # neuradp, 1 s limit, day 0
    .venv/bin/python benchmarks/reproducibility.py --time-limit 0.02    # a limit the searches hit (a busy machine)

The wall-clock setting's answers change only where the clock stops a search, so on an idle
machine with the default limit both settings may agree; a short ``--time-limit`` stands for a
machine busy enough that they do not.
"""

from __future__ import annotations

import argparse
import os
import statistics
import time
from pathlib import Path
from typing import Any

from app.domain.params import BASELINE
from app.domain.warehouse import Warehouse
from app.stats import percentile
from sim_client.arrivals import OrderGenerator
from sim_client.fleet import generate_fleet
from sim_client.simulator import simulate_day
from sim_client.transports import ServiceDispatcher, make_dispatcher

ROOT = Path(__file__).resolve().parents[1]


class Recording:
    """The dispatcher's client, keeping every epoch's answer."""

    def __init__(self, inner: Any) -> None:
        self.inner = inner
        self.answers: list[dict[str, Any]] = []

    def post(self, path: str, **kw: Any) -> Any:
        r = self.inner.post(path, **kw)
        if path.endswith("/epoch") and r.status_code == 200:
            self.answers.append(r.json())
        return r

    def __getattr__(self, name: str) -> Any:
        return getattr(self.inner, name)


def without_timing(answer: dict[str, Any]) -> dict[str, Any]:
    """An answer without its timing and its warehouse's (generated) id."""
    return {**answer, "warehouse_id": None, "solve": {k: v for k, v in answer["solve"].items() if k != "solve_ms"}}


def run(
    policy: str, reproducible: bool, time_limit: float, day: int, seed: int, epochs: int
) -> tuple[int, list[dict[str, Any]], float]:
    wh = Warehouse.from_scenario(BASELINE)
    disp: ServiceDispatcher = make_dispatcher(
        policy, "embedded", policy_options={"time_limit_s": time_limit}, settings={"reproducible": reproducible}
    )
    rec = Recording(disp.client)
    disp.client = rec  # type: ignore[assignment]
    t0 = time.perf_counter()
    try:
        res = simulate_day(
            wh, disp, OrderGenerator(BASELINE, seed).day(day)[:epochs], generate_fleet(wh, seed, day), day=day
        )
    finally:
        disp.client = rec.inner
        disp.close()
    return res.accepted, rec.answers, time.perf_counter() - t0


class Paired:
    """A policy stand-in for ``simulate_day``: each epoch's state is decided by both settings' policies, in
    alternating order, each on a fresh copy of the state; the floor follows the reproducible one."""

    def __init__(self, policy: str, time_limit: float) -> None:
        from app.policies.registry import make_policy

        kw: dict[str, Any] = {"time_limit_s": time_limit} if policy == "myopic-ilp" else {}
        self.pols = {True: make_policy(policy, **kw), False: make_policy(policy, **kw)}
        for reproducible, pol in self.pols.items():
            pol.time_limit_s = time_limit  # type: ignore[attr-defined]
            pol.reproducible = reproducible  # type: ignore[attr-defined]
        self.name = policy
        self.ms: dict[bool, list[float]] = {True: [], False: []}
        self.same = 0

    def decide(self, state: Any) -> Any:
        from app.policies.base import EpochState

        order = (True, False) if len(self.ms[True]) % 2 == 0 else (False, True)
        out = {}
        for reproducible in order:
            fresh = EpochState(state.warehouse, state.epoch, state.now, state.workers, state.orders)
            t0 = time.perf_counter()
            out[reproducible] = self.pols[reproducible].decide(fresh)
            self.ms[reproducible].append((time.perf_counter() - t0) * 1000.0)
        self.same += out[True].actions == out[False].actions
        return out[True]


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--policy", default="neuradp")
    ap.add_argument(
        "--time-limit",
        type=float,
        default=1.0,
        help="the warehouse's time_limit_s (default 1.0, the service's default)",
    )
    ap.add_argument("--day", type=int, default=0)
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--epochs", type=int, default=288)
    ap.add_argument("--runs", type=int, default=2, help="runs per setting (each compared with the first)")
    args = ap.parse_args()
    rows = []
    for reproducible in (True, False):
        results = [
            run(args.policy, reproducible, args.time_limit, args.day, args.seed, args.epochs) for _ in range(args.runs)
        ]
        first = [without_timing(a) for a in results[0][1]]
        diffs = []
        for _, answers, _ in results[1:]:
            other = [without_timing(a) for a in answers]
            at = next((i for i, (x, y) in enumerate(zip(first, other, strict=False)) if x != y), None)
            if at is None and len(first) != len(other):
                at = min(len(first), len(other))
            diffs.append("identical" if at is None else f"differs from epoch {at}")
        ms = [float(a["solve"]["solve_ms"]) for _, answers, _ in results for a in answers]
        cut = sum(1 for _, answers, _ in results for a in answers if not a["solve"]["optimal"])
        rows.append(
            (
                "true (default)" if reproducible else "false",
                " / ".join(str(r[0]) for r in results),
                "; ".join(diffs),
                f"{cut} of {sum(len(r[1]) for r in results)}",
                f"{statistics.median(ms):.1f}",
                f"{percentile(ms, 0.99):.1f}",
                f"{statistics.fmean(ms):.1f}",
                f"{sum(r[2] for r in results):.1f}",
            )
        )
        print(rows[-1], flush=True)
    paired = Paired(args.policy, args.time_limit)
    wh = Warehouse.from_scenario(BASELINE)
    simulate_day(
        wh,
        paired,
        OrderGenerator(BASELINE, args.seed).day(args.day)[: args.epochs],
        generate_fleet(wh, args.seed, args.day),
        day=args.day,
    )
    ratio = statistics.median(r / w for r, w in zip(paired.ms[True], paired.ms[False], strict=True) if w > 0)
    print()
    print(
        f"{args.policy}, day {args.day} seed {args.seed}, {args.epochs} epochs, time limit {args.time_limit} s, "
        f"{os.cpu_count()} cores, load average {os.getloadavg()[0]:.1f}"
    )
    print(
        "| DISPATCH_REPRODUCIBLE | accepted (each run) | answers vs the first run | searches stopped early | decision "
        "p50 ms | p99 ms | mean ms | wall s |"
    )
    print("|---|---|---|---|---|---|---|---|")
    for r in rows:
        print("| " + " | ".join(r) + " |")
    print()
    print(
        "Paired (the policy called directly; each epoch's state decided under both settings, in turn): the same "
        "actions at "
        f"{paired.same} of {len(paired.ms[True])} epochs; decision ms p50 / p99 / mean, true "
        f"{statistics.median(paired.ms[True]):.1f} / {percentile(paired.ms[True], 0.99):.1f} / "
        f"{statistics.fmean(paired.ms[True]):.1f}, false "
        f"{statistics.median(paired.ms[False]):.1f} / {percentile(paired.ms[False], 0.99):.1f} / "
        f"{statistics.fmean(paired.ms[False]):.1f}; "
        f"median per-epoch ratio true/false {ratio:.3f}"
    )


if __name__ == "__main__":
    main()
