"""The day simulator: plays the warehouse floor for any policy, epoch by epoch.

Each epoch: the policy sees the workers and the epoch's new orders and answers one action
per worker; the simulator checks every decision against the domain's feasibility rules
(an infeasible or double assignment is a policy bug and raises), applies them, drops the
orders left unassigned (lost), and moves every worker one epoch with the domain's
dynamics (workers move only as the decisions say: no hidden moves). After the last epoch no order is offered, and the workers finish the routes
they hold (``on_board_at_end`` counts the orders still on board at the horizon).
"""

from __future__ import annotations

import statistics
import time
from collections.abc import Callable, Sequence
from dataclasses import asdict, dataclass

from app.domain.dynamics import InvalidDecision, advance, apply_action
from app.domain.feasibility import day_end_limit
from app.domain.model import ActionKind, Order, Worker, WorkerKind
from app.domain.warehouse import Warehouse
from app.policies.base import EpochState, Policy, validate_decision

__all__ = ["DayResult", "InvalidDecision", "simulate_day", "validate_decision"]


@dataclass
class DayResult:
    """Per-day metrics."""

    day: int
    seen: int
    accepted: int
    filled: int
    filled_humans: int
    filled_agvs: int
    late: int
    on_board_at_end: int
    mean_delivery_minutes: float
    mean_agv_battery: float
    min_agv_battery: float
    mean_agvs_charging: float
    #: charge actions in the answers of the day (every charge is a decision: no hidden moves)
    charge_decisions: int
    decide_ms_median: float
    decide_ms_p99: float
    fallbacks: int
    wall_s: float

    def to_dict(self) -> dict[str, float | int]:
        return asdict(self)


def _p99(xs: Sequence[float]) -> float:
    if not xs:
        return 0.0
    s = sorted(xs)
    return s[min(len(s) - 1, int(round(0.99 * (len(s) - 1))))]


def simulate_day(
    wh: Warehouse,
    policy: Policy,
    epochs: Sequence[Sequence[Order]],
    fleet: Sequence[Worker],
    *,
    day: int = 0,
    on_epoch: Callable[[int], None] | None = None,
    recorder: Callable[[int, int, int, Sequence[Worker]], None] | None = None,
) -> DayResult:
    """Run one day of ``len(epochs)`` epochs and return its metrics.

    ``recorder(epoch, orders seen, orders filled, workers)``, if given, is called after each
    epoch with that epoch's new orders, the orders delivered in time during it and the
    workers as the policy saw them (a per-epoch series for figures; the result is the same).
    """
    sc = wh.scenario
    dt = sc.epoch_minutes
    workers = list(fleet)
    seen = accepted = filled = filled_h = filled_a = late = 0
    delivery: list[float] = []
    battery_sum = 0.0
    battery_n = 0
    min_battery = 100.0
    charging_sum = 0
    charges = 0
    fallbacks = 0
    decide_ms: list[float] = []
    t0 = time.perf_counter()
    n_epochs = min(len(epochs), sc.epochs)
    for e in range(n_epochs):
        now = e * dt
        orders = tuple(epochs[e])
        seen += len(orders)
        state = EpochState(wh, e, now, tuple(workers), orders)
        agvs = [w for w in workers if w.kind is WorkerKind.AGV]
        if agvs:
            battery_sum += sum(w.battery for w in agvs)
            battery_n += len(agvs)
        t = time.perf_counter()
        decision = policy.decide(state)
        decide_ms.append((time.perf_counter() - t) * 1000.0)
        fallbacks += int(decision.fallback)
        actions = validate_decision(wh, state, decision)
        filled_before = filled
        nxt: list[Worker] = []
        for w in workers:
            a = actions[w.id]
            accepted += len(a.orders)
            charges += a.kind is ActionKind.CHARGE
            planned = apply_action(wh, w, a)
            if planned.charging:
                charging_sum += 1
            step = advance(wh, planned, now, dt)
            for o, at in step.delivered:
                if at <= o.deadline + 1e-9:
                    filled += 1
                    if w.kind is WorkerKind.HUMAN:
                        filled_h += 1
                    else:
                        filled_a += 1
                    delivery.append(at - o.arrival)
                else:
                    late += 1
            if w.kind is WorkerKind.AGV:
                min_battery = min(min_battery, step.worker.battery)
            nxt.append(step.worker)
        if recorder is not None:
            recorder(e, len(orders), filled - filled_before, state.workers)
        workers = nxt
        if on_epoch is not None:
            on_epoch(e)
    on_board = sum(w.load for w in workers)
    # After the horizon no order is offered, but workers finish the routes they were given
    # (semantics rule 3: only what is dropped off before the day's end counts).
    day_end = day_end_limit(wh)
    t_end = n_epochs * dt
    while any(not w.idle for w in workers):
        nxt = []
        for w in workers:
            if w.idle:
                nxt.append(w)
                continue
            step = advance(wh, w.with_(charging=False), t_end, dt)
            for o, at in step.delivered:
                if at <= o.deadline + 1e-9 and at < day_end - 1e-9:
                    filled += 1
                    filled_h += w.kind is WorkerKind.HUMAN
                    filled_a += w.kind is WorkerKind.AGV
                    delivery.append(at - o.arrival)
                else:
                    late += 1
            nxt.append(step.worker)
        workers = nxt
        t_end += dt
    return DayResult(
        day=day,
        seen=seen,
        accepted=accepted,
        filled=filled,
        filled_humans=filled_h,
        filled_agvs=filled_a,
        late=late,
        on_board_at_end=on_board,
        mean_delivery_minutes=statistics.fmean(delivery) if delivery else 0.0,
        mean_agv_battery=battery_sum / battery_n if battery_n else 0.0,
        min_agv_battery=min_battery if battery_n else 0.0,
        mean_agvs_charging=charging_sum / n_epochs if n_epochs else 0.0,
        charge_decisions=charges,
        decide_ms_median=statistics.median(decide_ms) if decide_ms else 0.0,
        decide_ms_p99=_p99(decide_ms),
        fallbacks=fallbacks,
        wall_s=time.perf_counter() - t0,
    )
