"""Replaying simulated days per policy: parallel execution and summaries (the replay's inputs are
:mod:`sim_client.spec`: its day-index convention is there)."""

from __future__ import annotations

import gc
import math
import multiprocessing
import statistics
from collections.abc import Callable, Iterator, Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any

from app.policies.base import Policy
from sim_client.policies import PolicyContext, process_context
from sim_client.progress import default_sigterm
from sim_client.simulator import DayResult, simulate_day
from sim_client.spec import DaySource, DispatcherFactory, ReplaySpec


def day_source(spec: ReplaySpec) -> DaySource:
    """The inputs of ``spec``, parsed once per process (forked workers inherit the parent's)."""
    return process_context().source(spec)


def dispatcher(spec: ReplaySpec, policy: str) -> Policy:
    """This process's decision maker of ``policy`` in ``spec``'s replay (built on first use)."""
    return process_context().dispatcher(spec, policy)


def close_dispatchers() -> None:
    """Stop the embedded service and HTTP clients of this process."""
    process_context().close()


def run_one(
    spec: ReplaySpec,
    policy: str,
    i: int,
    factory: DispatcherFactory | None = None,
    context: PolicyContext | None = None,
) -> DayResult:
    """Simulate replayed day ``i`` under ``policy`` (with ``context``'s inputs and decision makers, default this
    process's)."""
    ctx = context if context is not None else process_context()
    src = ctx.source(spec)
    day, epochs, fleet = src.day(i)
    pol = factory(policy, src.wh, day) if factory is not None else ctx.dispatcher(spec, policy)
    return simulate_day(src.wh, pol, epochs, fleet, day=day)


#: the cyclic garbage collector's thresholds in a replay process (Python's default: 700, 10, 10)
REPLAY_GC_THRESHOLDS = (10_000, 10, 10)


def batch_gc() -> None:
    """Run the cyclic garbage collector less often in this (replay) process.

    A replay allocates a few hundred thousand objects per simulated day (orders, answers,
    request bodies), nearly all freed by reference counting; with Python's default thresholds
    the collector still scans the young objects every 700 allocations and the whole heap of
    services, policies and models every 70,000 (measured on 2 days of all eight policies
    through the embedded service: 1.5 s of 26 s of CPU in collections, 12 full ones). With
    ``REPLAY_GC_THRESHOLDS`` it does the same work 14 times less often (0.7 s, one full
    collection); what it would collect waits at most 14 times longer. The figures do not
    depend on it (``sim_client replay`` calls it; the pool's processes inherit it)."""
    gc.set_threshold(*REPLAY_GC_THRESHOLDS)


def _worker_init() -> None:
    import atexit

    batch_gc()

    default_sigterm()  # Ctrl-C and SIGTERM are handled by the parent, which stops the pool
    atexit.register(close_dispatchers)


def _run_task(args: tuple[ReplaySpec, str, int]) -> tuple[str, int, DayResult]:
    spec, policy, i = args
    return policy, i, run_one(spec, policy, i)


def run_replay(
    spec: ReplaySpec,
    *,
    jobs: int = 1,
    factory: DispatcherFactory | None = None,
    skip: Callable[[str, int], bool] | None = None,
) -> Iterator[tuple[str, int, DayResult]]:
    """Yield ``(policy, day index, result)`` as days finish (any order when ``jobs > 1``).

    Results do not depend on ``jobs``: every day is simulated on its own from its inputs.
    """
    tasks = [(spec, p, i) for p in spec.policies for i in range(spec.days) if not (skip and skip(p, i))]
    if jobs <= 1 or factory is not None or len(tasks) <= 1:
        for _, p, i in tasks:
            yield p, i, run_one(spec, p, i, factory)
        return
    pool = multiprocessing.Pool(processes=jobs, initializer=_worker_init)
    try:
        yield from pool.imap_unordered(_run_task, tasks, chunksize=1)
    except BaseException:
        pool.terminate()  # an interrupt stops the workers at once; finished days were already yielded
        raise
    else:
        pool.close()
    finally:
        pool.join()


# ---------------------------------------------------------------------- summaries
@dataclass
class PolicySummary:
    policy: str
    days: int
    seen_mean: float
    filled_mean: float
    filled_std: float
    filled_pct: float
    delivery_mean: float
    agv_battery_mean: float
    agvs_charging_mean: float
    charge_decisions_mean: float
    decide_ms_median: float
    decide_ms_p99: float
    fallbacks: int
    late: int
    #: the real floor (zeros on a nominal one): orders cancelled while planned or on board, of them on board,
    #: AGVs that went below 0 % (summed over days) and the lowest AGV battery of any day
    cancelled: int = 0
    cancelled_on_board: int = 0
    agvs_below_zero: int = 0
    min_agv_battery: float = 0.0

    def as_dict(self) -> dict[str, Any]:
        return self.__dict__.copy()


def summarise(policy: str, results: Sequence[DayResult]) -> PolicySummary:
    filled = [r.filled for r in results]
    seen = statistics.fmean(r.seen for r in results)
    return PolicySummary(
        policy=policy,
        days=len(results),
        seen_mean=seen,
        filled_mean=statistics.fmean(filled),
        filled_std=statistics.stdev(filled) if len(filled) > 1 else 0.0,
        filled_pct=100.0 * statistics.fmean(filled) / seen if seen else 0.0,
        delivery_mean=statistics.fmean(r.mean_delivery_minutes for r in results),
        agv_battery_mean=statistics.fmean(r.mean_agv_battery for r in results),
        agvs_charging_mean=statistics.fmean(r.mean_agvs_charging for r in results),
        charge_decisions_mean=statistics.fmean(r.charge_decisions for r in results),
        decide_ms_median=statistics.median(r.decide_ms_median for r in results),
        decide_ms_p99=max(r.decide_ms_p99 for r in results),
        fallbacks=sum(r.fallbacks for r in results),
        late=sum(r.late for r in results),
        cancelled=sum(r.cancelled for r in results),
        cancelled_on_board=sum(r.cancelled_on_board for r in results),
        agvs_below_zero=sum(r.agvs_below_zero for r in results),
        min_agv_battery=min(r.min_agv_battery for r in results),
    )


def pct_increase(a: PolicySummary, b: PolicySummary) -> float:
    """The paper's "% increase" of a over b: (filled a - filled b) / orders seen x 100."""
    seen = (a.seen_mean + b.seen_mean) / 2
    return (a.filled_mean - b.filled_mean) / seen * 100.0 if seen else math.nan


def orders_source(spec: ReplaySpec) -> str | None:
    return str(Path(spec.orders_file).resolve()) if spec.orders_file else None
