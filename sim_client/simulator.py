"""The day simulator: plays the warehouse floor for any policy, epoch by epoch.

Each epoch: the policy sees the workers and the epoch's new orders and answers one action
per worker; the simulator checks every decision against the domain's feasibility rules
(an infeasible or double assignment is a policy bug and raises), applies them, drops the
orders left unassigned (lost), and moves every worker one epoch with the domain's
dynamics (workers move only as the decisions say: no hidden moves). After the last epoch no
order is offered, and the workers finish the routes they hold (``on_board_at_end`` counts the
orders still on board at the horizon).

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
from app.domain.model import Action, ActionKind, Order, Worker, WorkerKind, WorkerStatus
from app.domain.warehouse import Warehouse
from app.policies.base import Decision, Policy, validate_decision
from app.stats import percentile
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


class _Day:
    """One day being played: the floor, the workers and the tallies :class:`DayResult` reports."""

    def __init__(self, wh: Warehouse, epochs: Sequence[Sequence[Order]], fleet: Sequence[Worker], floor: Floor | None):
        self.wh = wh
        self.dt = wh.scenario.epoch_minutes
        self.epochs = epochs
        self.floor = floor
        self.workers = list(fleet)
        self.n_epochs = min(len(epochs), wh.scenario.epochs)
        self.seen = self.filled = self.filled_h = self.filled_a = self.late = 0
        self.accepted: set[str] = set()
        self.delivery: list[float] = []
        self.battery_sum = 0.0
        self.battery_n = 0
        self.min_battery = 100.0
        self.charging_sum = 0
        self.charges = 0
        self.fallbacks = 0
        self.decide_ms: list[float] = []
        self.cancelled: set[str] = set()  # every cancellation applied
        self.cancelled_on_board: set[str] = set()
        self.below_zero: set[str] = set()
        self.released_n = self.pauses = 0
        self.on_board = 0
        self.picked_rep: dict[str, tuple[str, ...]] = {}
        self.delivered_rep: dict[str, tuple[tuple[str, float], ...]] = {}

    # ------------------------------------------------------------------ one worker
    def count_delivery(self, w: Worker, o: Order, at: float, limit: float) -> None:
        """Count one drop-off: filled (by the deadline and before ``limit``), late, or taken back if cancelled."""
        if o.id in self.cancelled_on_board:
            return  # taken back at the drop-off: neither filled nor late
        if at <= o.deadline + 1e-9 and at < limit:
            self.filled += 1
            if w.kind is WorkerKind.HUMAN:
                self.filled_h += 1
            else:
                self.filled_a += 1
            self.delivery.append(at - o.arrival)
        else:
            self.late += 1

    def cancel_now(self, ws: list[Worker], k: int) -> tuple[list[Worker], tuple[str, ...]]:
        """Apply the cancellations the WMS reports at epoch ``k`` to the orders a worker has to pick or has on
        board (an order lost or delivered before is not cancelled); returns the workers and the ids applied."""
        assert self.floor is not None
        ids = self.floor.cancellations(k)
        if not ids:
            return ws, ()
        have = {o.id for w in ws for o in w.pending + w.onboard}
        hit = tuple(i for i in ids if i in have)
        if not hit:
            return ws, ()
        c = cancel_orders(ws, hit)
        self.cancelled.update(hit)
        self.cancelled_on_board.update(c.on_board)
        return list(c.workers), hit

    def move(self, w: Worker, k: int, now: float) -> StepResult:
        """One epoch of ``w``'s plan on the floor (nominal, or with the day's disruptions)."""
        if self.floor is None:
            step = advance(self.wh, w, now, self.dt)
        else:
            step, paused = self.floor.step(w, k, now, self.dt)
            self.pauses += paused
        if step.worker.kind is WorkerKind.AGV and step.worker.battery < 0:
            self.below_zero.add(w.id)
        return step

    # ------------------------------------------------------------------ one epoch
    def offer(self, e: int) -> FloorState:
        """What the policy sees at epoch ``e``: the floor's cancellations and releases applied, the orders offered."""
        now = e * self.dt
        new = tuple(self.epochs[e])
        self.seen += len(new)
        offered = new
        cancelled_now: tuple[str, ...] = ()
        if self.floor is not None:
            workers, cancelled_now = self.cancel_now(self.floor.with_status(self.workers, now), e)
            released_ws, released = release_unavailable(workers)
            self.workers = list(released_ws)
            self.released_n += len(released)
            offered = new + released
        state = FloorState(
            self.wh,
            e,
            now,
            tuple(self.workers),
            offered,
            new_orders=new,
            cancelled=cancelled_now,
            picked=self.picked_rep,
            delivered=self.delivered_rep,
        )
        agvs = [w for w in self.workers if w.kind is WorkerKind.AGV]
        if agvs:
            self.battery_sum += sum(w.battery for w in agvs)
            self.battery_n += len(agvs)
        return state

    def decide(self, policy: Policy, state: FloorState) -> tuple[Mapping[str, Action], Decision]:
        """The policy's answer (timed) and its validated actions per worker id."""
        t = time.perf_counter()
        decision = policy.decide(state)
        self.decide_ms.append((time.perf_counter() - t) * 1000.0)
        self.fallbacks += int(decision.fallback)
        return validate_decision(self.wh, state, decision), decision

    def play(self, e: int, actions: Mapping[str, Action], routes: Mapping[str, Sequence[Order]] | None) -> None:
        """Apply the actions of epoch ``e`` (each plan set to the answer's route) and move every worker one epoch."""
        now = e * self.dt
        self.picked_rep, self.delivered_rep = {}, {}
        nxt: list[Worker] = []
        for w in self.workers:
            a = actions[w.id]
            self.accepted.update(o.id for o in a.orders)
            self.charges += a.kind is ActionKind.CHARGE
            planned = apply_action(self.wh, w, a)
            if routes is not None:
                planned = _literal(planned, routes.get(w.id), e)
            if planned.charging:
                self.charging_sum += 1
            step = self.move(planned, e, now)
            for o, at in step.delivered:
                self.count_delivery(w, o, at, float("inf"))
            if step.picked or step.delivered:
                gone = {o.id for o, _ in step.delivered}
                self.picked_rep[w.id] = tuple(o.id for o, _ in step.picked if o.id not in gone)
                self.delivered_rep[w.id] = tuple((o.id, at) for o, at in step.delivered)
            if w.kind is WorkerKind.AGV:
                self.min_battery = min(self.min_battery, step.worker.battery)
            nxt.append(step.worker)
        self.workers = nxt

    # ------------------------------------------------------------------ after the horizon
    def finish_routes(self) -> None:
        """No order is offered after the horizon; the workers finish the routes they were given.

        Semantics rule 3: only what is dropped off before the day's end counts.
        """
        self.on_board = sum(w.load for w in self.workers)
        day_end = day_end_limit(self.wh) - 1e-9
        t_end = self.n_epochs * self.dt
        k = self.n_epochs
        while any(not w.idle for w in self.workers):
            if self.floor is not None:
                self.workers, _ = self.cancel_now(self.floor.with_status(self.workers, t_end), k)
            nxt = []
            for w in self.workers:
                if w.idle:
                    nxt.append(w)
                    continue
                step = self.move(w.with_(charging=False), k, t_end)
                for o, at in step.delivered:
                    self.count_delivery(w, o, at, day_end)
                nxt.append(step.worker)
            self.workers = nxt
            t_end += self.dt
            k += 1

    def result(self, day: int, wall_s: float) -> DayResult:
        """The day's metrics from the tallies."""
        floor, n_epochs, battery_n = self.floor, self.n_epochs, self.battery_n
        return DayResult(
            day=day,
            seen=self.seen,
            accepted=len(self.accepted),
            filled=self.filled,
            filled_humans=self.filled_h,
            filled_agvs=self.filled_a,
            late=self.late,
            on_board_at_end=self.on_board,
            mean_delivery_minutes=statistics.fmean(self.delivery) if self.delivery else 0.0,
            mean_agv_battery=self.battery_sum / battery_n if battery_n else 0.0,
            min_agv_battery=self.min_battery if battery_n else 0.0,
            mean_agvs_charging=self.charging_sum / n_epochs if n_epochs else 0.0,
            charge_decisions=self.charges,
            decide_ms_median=statistics.median(self.decide_ms) if self.decide_ms else 0.0,
            decide_ms_p99=percentile(self.decide_ms, 0.99, 0.0),
            fallbacks=self.fallbacks,
            wall_s=wall_s,
            cancelled=len(self.cancelled),
            cancelled_on_board=len(self.cancelled_on_board),
            agvs_below_zero=len(self.below_zero),
            released=self.released_n,
            pauses=self.pauses,
            agv_faults=sum(o.status is WorkerStatus.OFFLINE for o in floor.outages) if floor is not None else 0,
            human_breaks=sum(o.status is WorkerStatus.BREAK for o in floor.outages) if floor is not None else 0,
        )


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
    floor = Floor(wh, sc.disruptions, epochs, fleet, day, floor_seed) if sc.disruptions is not None else None
    run = _Day(wh, epochs, fleet, floor)
    t0 = time.perf_counter()
    for e in range(run.n_epochs):
        state = run.offer(e)
        actions, decision = run.decide(policy, state)
        filled_before = run.filled
        run.play(e, actions, decision.routes)
        if recorder is not None:
            recorder(e, len(state.new_orders), run.filled - filled_before, state.workers)
        if on_epoch is not None:
            on_epoch(e)
    run.finish_routes()
    return run.result(day, time.perf_counter() - t0)
