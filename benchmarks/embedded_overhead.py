"""What the embedded service path costs per epoch on top of the policy, layer by layer.

Run: .venv/bin/python benchmarks/embedded_overhead.py [--policy hf-20] [--days 2] [--transport embedded]

Replays ``--days`` baseline days of one policy with ``sim_client.replay.run_replay`` and
prints the wall and CPU time (``time.process_time``: every thread of the process) of the
replay, and the wall time and the calling thread's CPU time (``time.thread_time``; the
embedded service runs on the caller's thread) spent in each layer of the embedded path: the simulator's call of
the service (``ServiceDispatcher._post``: everything from request to answer), the service's
decision-and-commit (``DispatchService._epoch_transaction``), inside it the warehouse row's
lock, the engine's step (and in it the policy's checked decision, ``WarehouseEngine._decide``),
the epoch's database writes, the stream message and the commit (the driver's, whose wall time
is what a commit waits for the disk). Run it with ``--transport direct`` for the policy alone.
The layers are timed by wrapping the methods; the wrappers add well under a microsecond per call.
"""

from __future__ import annotations

import argparse
import collections
import time
from collections.abc import Callable
from typing import Any

import sqlalchemy.engine.default as sa_default

import app.db.service_repo as repo
import app.engine.core as core
import app.engine.service as svc
import sim_client.transports as tr
from app.domain.params import scenario
from sim_client.replay import close_dispatchers, dispatcher, run_replay
from sim_client.spec import ReplaySpec

spent: dict[str, float] = collections.defaultdict(float)
spent_cpu: dict[str, float] = collections.defaultdict(float)


def _timed(fn: Callable[..., Any], label: str) -> Callable[..., Any]:
    spent[label] = spent_cpu[label] = 0.0  # printed in the order the layers are wrapped

    def wrapper(*a: Any, **k: Any) -> Any:
        t, c = time.perf_counter(), time.thread_time()
        try:
            return fn(*a, **k)
        finally:
            spent[label] += time.perf_counter() - t
            spent_cpu[label] += time.thread_time() - c

    return wrapper


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--policy", default="hf-20")
    ap.add_argument("--days", type=int, default=2)
    ap.add_argument("--transport", default="embedded", choices=("embedded", "direct"))
    args = ap.parse_args()

    tr.ServiceDispatcher._post = _timed(tr.ServiceDispatcher._post, "simulator -> service -> simulator (HTTP call)")  # type: ignore[method-assign]
    svc.DispatchService._epoch_transaction = _timed(
        svc.DispatchService._epoch_transaction, "  decide + commit (the epoch transaction)"
    )  # type: ignore[method-assign]
    repo.lock_warehouse = _timed(repo.lock_warehouse, "    warehouse row lock (lock_warehouse)")
    core.WarehouseEngine.step = _timed(core.WarehouseEngine.step, "    engine step (policy included)")  # type: ignore[method-assign]
    core.WarehouseEngine._decide = _timed(core.WarehouseEngine._decide, "      policy decision, checked (_decide)")  # type: ignore[method-assign]
    repo.record_epoch = _timed(repo.record_epoch, "    epoch database writes (record_epoch)")
    svc.DispatchService.stream_summary = staticmethod(
        _timed(svc.DispatchService.stream_summary, "    stream summary (stored with the epoch)")
    )  # type: ignore[method-assign]
    sa_default.DefaultDialect.do_commit = _timed(sa_default.DefaultDialect.do_commit, "    commit (the driver's)")  # type: ignore[method-assign]

    spec = ReplaySpec(
        scenario=scenario("baseline"),
        policies=[args.policy],
        days=args.days,
        transport=args.transport,
        policy_kwargs={"myopic-ilp": {"time_limit_s": 1.0}, "neuradp": {"time_limit_s": 1.0}},
    )
    dispatcher(spec, args.policy)  # start-up outside the timing
    c, t = time.process_time(), time.perf_counter()
    epochs = 0
    try:
        for _ in run_replay(spec):
            epochs += spec.scenario.epochs
    finally:
        close_dispatchers()
    wall, cpu = time.perf_counter() - t, time.process_time() - c
    print(
        f"{args.policy}, {args.days} baseline day(s), {args.transport}: wall {wall:.2f} s, CPU {cpu:.2f} s, {epochs} "
        "epochs"
    )
    print(f"  CPU per epoch: {cpu / epochs * 1e3:.2f} ms")
    for label, s in spent.items():
        c = spent_cpu[label]
        print(
            f"  {label:48s} {s:7.2f} s wall ({s / epochs * 1e3:.2f} ms/epoch), CPU of its thread {c:6.2f} s "
            f"({c / epochs * 1e3:.2f} ms/epoch)"
        )


if __name__ == "__main__":
    main()
