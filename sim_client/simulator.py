"""The day simulator: plays the warehouse floor for any policy, epoch by epoch.

Each epoch: the policy sees the workers and the epoch's new orders and answers one action
per worker; the simulator checks every decision against the domain's feasibility rules
(an infeasible or double assignment is a policy bug and raises), applies them, drops the
orders left unassigned (lost), and moves every worker one epoch with the domain's
dynamics (workers move only as the decisions say: no hidden moves). After the last epoch no order is offered, and the workers finish the routes
they hold (``on_board_at_end`` counts the orders still on board at the horizon).

The floor follows every answer literally: a worker's plan after a decision is the answer's
route in the listed order (``Decision.routes``, which the service's answers carry, for ``hold``
too), or for a policy called directly the route ``apply_action`` plans.

With ``Scenario.disruptions`` the floor departs from the plan (``sim_client/floor.py``: noisy
edges, pauses, AGV faults, breaks, cancellations, all drawn from the day). Before each decision
the floor sets each worker's ``status``, applies the epoch's cancellations and takes the
unpicked orders off unavailable workers (``app.domain.floor``: ``cancel_orders``,
``release_unavailable``, the functions the service's engine uses); the released orders are
offered again in the same epoch. The policy gets a :class:`~sim_client.floor.FloorState`, whose
report (new orders, cancelled ids, picks and drop-offs) the service transport posts. Without
disruptions the day is the nominal floor's, bit for bit.
"""

from __future__ import annotations

import statistics
import time
from collections.abc import Callable, Mapping, Sequence
from dataclasses import asdict, dataclass

from app.domain.dynamics import InvalidDecision, StepResult, advance, apply_action
from app.domain.feasibility import day_end_limit
from app.domain.floor import cancel_orders, release_unavailable
from app.domain.model import ActionKind, Order, Worker, WorkerKind, WorkerStatus
from app.domain.warehouse import Warehouse
from app.policies.base import Policy, validate_decision
from sim_client.floor import Floor, FloorState

__all__ = ["DayResult", "InvalidDecision", "simulate_day", "validate_decision"]


@dataclass
class DayResult:
    """Per-day metrics."""

    day: int
    seen: int
    #: distinct orders assigned during the day (an order offered again after its worker became unavailable counts once)
    accepted: int
    #: delivered by the deadline, not cancelled
    filled: int
    filled_humans: int
    filled_agvs: int
    #: delivered after the deadline, not cancelled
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
    #: orders cancelled while a worker had them to pick or on board (disruptions; a cancelled order is never filled)
    cancelled: int = 0
    #: of those, the ones already on board (carried to the drop-off and taken back there: neither filled nor late)
    cancelled_on_board: int = 0
    #: AGVs whose battery went below 0 % at some point of the day
    agvs_below_zero: int = 0
    #: unpicked orders taken off the route of a worker that became unavailable (offered again that epoch)
    released: int = 0
    #: pauses, AGV faults and human breaks the floor played
    pauses: int = 0
    agv_faults: int = 0
    human_breaks: int = 0

    def to_dict(self) -> dict[str, float | int]:
        return asdict(self)


def _p99(xs: Sequence[float]) -> float:
    if not xs:
        return 0.0
    s = sorted(xs)
    return s[min(len(s) - 1, int(round(0.99 * (len(s) - 1))))]


def _literal(planned: Worker, route: Sequence[Order] | None, epoch: int) -> Worker:
    """The worker's plan set to the answer's route as listed (exactly the orders the worker has to pick)."""
    if route is None:
        return planned
    route = tuple(route)
    if route == planned.pending:
        return planned
    if sorted(o.id for o in route) != sorted(o.id for o in planned.pending):
        raise InvalidDecision(
            f"epoch {epoch}: worker {planned.id}: the answer's route {[o.id for o in route]} is not the orders "
            f"it has to pick {[o.id for o in planned.pending]}"
        )
    return planned.with_(pending=route)


def simulate_day(
    wh: Warehouse,
    policy: Policy,
    epochs: Sequence[Sequence[Order]],
    fleet: Sequence[Worker],
    *,
    day: int = 0,
    on_epoch: Callable[[int], None] | None = None,
    recorder: Callable[[int, int, int, Sequence[Worker]], None] | None = None,
    floor_seed: Sequence[int] | int | None = None,
) -> DayResult:
    """Run one day of ``len(epochs)`` epochs and return its metrics.

    ``recorder(epoch, orders seen, orders filled, workers)``, if given, is called after each
    epoch with that epoch's new orders, the orders delivered in time during it and the
    workers as the policy saw them (a per-epoch series for figures; the result is the same).
    ``floor_seed`` seeds the disruptions (``Scenario.disruptions``); by default they are drawn
    from the day itself (its orders, starting fleet and index: :func:`sim_client.floor.day_seed`).
    """
    sc = wh.scenario
    dt = sc.epoch_minutes
    workers = list(fleet)
    floor = Floor(wh, sc.disruptions, epochs, fleet, day, floor_seed) if sc.disruptions is not None else None
    seen = filled = filled_h = filled_a = late = 0
    accepted: set[str] = set()
    delivery: list[float] = []
    battery_sum = 0.0
    battery_n = 0
    min_battery = 100.0
    charging_sum = 0
    charges = 0
    fallbacks = 0
    decide_ms: list[float] = []
    cancelled: set[str] = set()  # every cancellation applied
    cancelled_on_board: set[str] = set()
    below_zero: set[str] = set()
    released_n = pauses = 0
    picked_rep: dict[str, tuple[str, ...]] = {}
    delivered_rep: dict[str, tuple[tuple[str, float], ...]] = {}
    t0 = time.perf_counter()
    n_epochs = min(len(epochs), sc.epochs)

    def count_delivery(w: Worker, o: Order, at: float, limit: float) -> None:
        nonlocal filled, filled_h, filled_a, late
        if o.id in cancelled_on_board:
            return  # taken back at the drop-off: neither filled nor late
        if at <= o.deadline + 1e-9 and at < limit:
            filled += 1
            if w.kind is WorkerKind.HUMAN:
                filled_h += 1
            else:
                filled_a += 1
            delivery.append(at - o.arrival)
        else:
            late += 1

    def cancel_now(ws: list[Worker], k: int) -> tuple[list[Worker], tuple[str, ...]]:
        """Apply the cancellations the WMS reports at epoch ``k`` to the orders a worker has to pick or has on
        board (an order lost or delivered before is not cancelled); returns the workers and the ids applied."""
        assert floor is not None
        ids = floor.cancellations(k)
        if not ids:
            return ws, ()
        have = {o.id for w in ws for o in w.pending + w.onboard}
        hit = tuple(i for i in ids if i in have)
        if not hit:
            return ws, ()
        c = cancel_orders(ws, hit)
        cancelled.update(hit)
        cancelled_on_board.update(c.on_board)
        return list(c.workers), hit

    def move(w: Worker, k: int, now: float) -> StepResult:
        nonlocal pauses
        if floor is None:
            step = advance(wh, w, now, dt)
        else:
            step, paused = floor.step(w, k, now, dt)
            pauses += paused
        if step.worker.kind is WorkerKind.AGV and step.worker.battery < 0:
            below_zero.add(w.id)
        return step

    for e in range(n_epochs):
        now = e * dt
        new = tuple(epochs[e])
        seen += len(new)
        offered = new
        cancelled_now: tuple[str, ...] = ()
        if floor is not None:
            workers, cancelled_now = cancel_now(floor.with_status(workers, now), e)
            released_ws, released = release_unavailable(workers)
            workers = list(released_ws)
            released_n += len(released)
            offered = new + released
        state = FloorState(
            wh, e, now, tuple(workers), offered,
            new_orders=new, cancelled=cancelled_now, picked=picked_rep, delivered=delivered_rep,
        )
        agvs = [w for w in workers if w.kind is WorkerKind.AGV]
        if agvs:
            battery_sum += sum(w.battery for w in agvs)
            battery_n += len(agvs)
        t = time.perf_counter()
        decision = policy.decide(state)
        decide_ms.append((time.perf_counter() - t) * 1000.0)
        fallbacks += int(decision.fallback)
        actions = validate_decision(wh, state, decision)
        routes: Mapping[str, Sequence[Order]] | None = decision.routes
        filled_before = filled
        picked_rep, delivered_rep = {}, {}
        nxt: list[Worker] = []
        for w in workers:
            a = actions[w.id]
            accepted.update(o.id for o in a.orders)
            charges += a.kind is ActionKind.CHARGE
            planned = apply_action(wh, w, a)
            if routes is not None:
                planned = _literal(planned, routes.get(w.id), e)
            if planned.charging:
                charging_sum += 1
            step = move(planned, e, now)
            for o, at in step.delivered:
                count_delivery(w, o, at, float("inf"))
            if step.picked or step.delivered:
                gone = {o.id for o, _ in step.delivered}
                picked_rep[w.id] = tuple(o.id for o, _ in step.picked if o.id not in gone)
                delivered_rep[w.id] = tuple((o.id, at) for o, at in step.delivered)
            if w.kind is WorkerKind.AGV:
                min_battery = min(min_battery, step.worker.battery)
            nxt.append(step.worker)
        if recorder is not None:
            recorder(e, len(new), filled - filled_before, state.workers)
        workers = nxt
        if on_epoch is not None:
            on_epoch(e)
    on_board = sum(w.load for w in workers)
    # After the horizon no order is offered, but workers finish the routes they were given
    # (semantics rule 3: only what is dropped off before the day's end counts).
    day_end = day_end_limit(wh) - 1e-9
    t_end = n_epochs * dt
    k = n_epochs
    while any(not w.idle for w in workers):
        if floor is not None:
            workers, _ = cancel_now(floor.with_status(workers, t_end), k)
        nxt = []
        for w in workers:
            if w.idle:
                nxt.append(w)
                continue
            step = move(w.with_(charging=False), k, t_end)
            for o, at in step.delivered:
                count_delivery(w, o, at, day_end)
            nxt.append(step.worker)
        workers = nxt
        t_end += dt
        k += 1
    return DayResult(
        day=day,
        seen=seen,
        accepted=len(accepted),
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
        cancelled=len(cancelled),
        cancelled_on_board=len(cancelled_on_board),
        agvs_below_zero=len(below_zero),
        released=released_n,
        pauses=pauses,
        agv_faults=sum(o.status is WorkerStatus.OFFLINE for o in floor.outages) if floor is not None else 0,
        human_breaks=sum(o.status is WorkerStatus.BREAK for o in floor.outages) if floor is not None else 0,
    )
