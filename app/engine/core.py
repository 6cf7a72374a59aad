"""One warehouse's live state and its policy: ``step(epoch input) -> answer``.

The engine keeps the plan it handed out (each worker's pending pick-ups in route order,
what it carries, its charge mission) and every order it received. At each epoch it

1. predicts the floor from its plan with the domain's ``advance`` (the one movement model),
2. reconciles the telemetry with that plan: reported positions, batteries and charge
   flags win; reported picks move orders on board, reported drops close them; a worker
   reported elsewhere than predicted keeps its orders and is re-routed from where it is
   (``plan_route`` re-orders its pick-ups); a worker not reported follows the prediction;
3. hands the new orders and the reconciled workers to the policy (enumeration, scoring
   and the ILP live there), checks the answer against the domain's feasibility rules,
   falls back to a greedy answer (flagged) if the policy fails, and applies it;
4. returns the answer and the new state *without mutating itself*: the service commits
   the new state to the database first and swaps it in only after the commit.

Every move the engine expects is in the answer: the route of an assigned worker, the
charger of an AGV told to charge; a holding worker stays where it stands (after the edge
it is on). The engine predicts nothing the answer does not say (the domain has no hidden
moves). An AGV reported with less battery than the battery rule guarantees is flagged
``battery_short`` (its action stays well defined: charge when idle, its route when busy).

An order left unassigned at its epoch is rejected (the paper's lost demand) and named in
the answer; an order whose planned drop-off is past its deadline is flagged at risk.
"""

from __future__ import annotations

import threading
import time as _time
from collections.abc import Callable, Mapping, Sequence
from dataclasses import dataclass, field, replace
from typing import Any, TypeVar

from app.domain.dynamics import advance, apply_action, pick_order
from app.domain.feasibility import plan_route, remaining_route_minutes
from app.domain.floor import cancel_orders, release_unavailable
from app.domain.model import EPS, Action, Order, Worker, WorkerKind, WorkerStatus
from app.domain.warehouse import Warehouse
from app.engine.config import WarehouseConfig, fleet_worker, with_fleet
from app.engine.errors import FleetConflict, InputError, NotFound
from app.engine.explain import explain_epoch
from app.policies.base import Decision, EpochState, GreedyNearestPolicy, PolicyBase, validate_decision

T = TypeVar("T")


# ---------------------------------------------------------------------- inputs
@dataclass(frozen=True)
class OrderIn:
    id: str
    node: int
    human_only: bool = False
    deadline: float | None = None
    arrival: float | None = None


@dataclass(frozen=True)
class Delivery:
    id: str
    at: float | None = None


@dataclass(frozen=True)
class Telemetry:
    id: str
    node: int
    next_node: int | None = None
    to_next: float = 0.0
    battery: float | None = None
    charging: bool | None = None
    picked: tuple[str, ...] = ()
    delivered: tuple[Delivery, ...] = ()
    status: WorkerStatus = WorkerStatus.AVAILABLE


@dataclass(frozen=True)
class EpochInput:
    epoch: int
    time: float
    orders: tuple[OrderIn, ...] = ()
    workers: tuple[Telemetry, ...] = ()
    cancelled: tuple[str, ...] = ()


# ---------------------------------------------------------------------- state
@dataclass(frozen=True)
class OrderRecord:
    """An order and where it stands: assigned, picked, delivered, rejected (not kept), cancelled, or
    released (its worker left the fleet: offered again at the next epoch).

    A cancelled order already picked stays on board its worker (``picked_at`` set) until the drop-off."""

    order: Order
    status: str
    epoch: int
    worker_id: str | None = None
    picked_at: float | None = None
    delivered_at: float | None = None
    at_risk: bool = False

    @property
    def live(self) -> bool:
        return self.status in ("assigned", "picked")

    def with_(self, **changes: Any) -> OrderRecord:
        """A copy with ``changes`` (what ``dataclasses.replace`` gives, without its per-call field lookup: the
        engine moves a few records on every epoch)."""
        values: dict[str, Any] = {
            "order": self.order,
            "status": self.status,
            "epoch": self.epoch,
            "worker_id": self.worker_id,
            "picked_at": self.picked_at,
            "delivered_at": self.delivered_at,
            "at_risk": self.at_risk,
        }
        values.update(changes)
        return OrderRecord(**values)


@dataclass(frozen=True)
class EngineState:
    """Everything the engine knows after an epoch (post-decision: the plan it handed out).

    ``reoffer``: orders a fleet change took off a route between epochs (status ``released``),
    offered again at the next epoch."""

    workers: tuple[Worker, ...]
    orders: Mapping[str, OrderRecord]
    last_epoch: int | None = None
    last_time: float | None = None
    reoffer: tuple[Order, ...] = ()


@dataclass
class EpochOutcome:
    """What one epoch's ``step`` gives: the new state, the answer, the orders it added and changed, the figures."""

    state: EngineState
    response: dict[str, Any]
    new_orders: list[OrderRecord] = field(default_factory=list)
    changed_orders: list[OrderRecord] = field(default_factory=list)
    summary: dict[str, Any] = field(default_factory=dict)

    @property
    def open_orders(self) -> int:
        """How many orders are live (assigned or picked) after the epoch: every live order is on
        exactly one worker's plan (pending or on board), so this counts the plans (less the cancelled
        orders still on board), not every order the warehouse ever received (tests check it against that scan)."""
        cancelled = self.summary.get("cancelled_on_board_now", 0)
        return sum(len(w.pending) + len(w.onboard) for w in self.state.workers) - int(cancelled)


# ---------------------------------------------------------------------- helpers
def worker_position(w: Worker) -> dict[str, Any]:
    """The fields every view of a worker opens with: who it is and where it stands."""
    return {
        "id": w.id,
        "kind": w.kind.value,
        "capacity": w.capacity,
        "node": w.node,
        "next_node": None if w.next_node < 0 else w.next_node,
        "to_next": w.to_next,
    }


def route_etas(wh: Warehouse, w: Worker, now: float) -> tuple[list[dict[str, Any]], float | None]:
    """Each pending pick-up with its ETA (absolute minutes) and the drop-off ETA (None when idle)."""
    if w.idle:
        return [], None
    T = wh.minutes[w.kind]
    node, t = w.start
    stops = []
    for o in w.pending:
        t += float(T[node, o.node])
        node = o.node
        stops.append({"order_id": o.id, "node": o.node, "eta": now + t})
    return stops, now + t + float(wh.to_dropoff_minutes[w.kind][node])


@dataclass(frozen=True)
class FleetChange:
    """A fleet change's outcome: the new configuration and state, the worker as put (None when removed), the orders
    released."""

    action: str
    config: WarehouseConfig
    state: EngineState
    worker: Worker | None
    entry: dict[str, Any] | None
    released: list[OrderRecord]


@dataclass
class Reconciled:
    """The workers after the telemetry (and cancellations), and what the floor did differently from the plan."""

    workers: list[Worker] = field(default_factory=list)
    rerouted: set[str] = field(default_factory=set)
    delayed: set[str] = field(default_factory=set)
    picked_by_other: int = 0
    cancelled: list[str] = field(default_factory=list)
    cancelled_on_board: list[str] = field(default_factory=list)


@dataclass(frozen=True)
class _Offer:
    """An epoch before its decision: the floor reconciled, the workers as reported (``reported``) and as
    offered (``workers``: those that left the floor hold nothing), the new orders kept and the orders offered again."""

    rec: Reconciled
    arrived: list[Order]
    reported: list[Worker]
    workers: tuple[Worker, ...]
    new: list[Order]
    again: list[Order]

    @property
    def offered(self) -> tuple[Order, ...]:
        return (*self.new, *self.again)


def _explain_released(explanation: dict[str, Any], lost: Sequence[Order], workers: Sequence[Worker]) -> None:
    """Name ``worker_unavailable`` as the reason of every released order no other worker took."""
    holder = {o.id: w for w in workers for o in w.pending}
    ids = {o.id for o in lost}
    for item in explanation.get("unassigned", []):
        if item.get("order_id") in ids:
            w = holder.get(item["order_id"])
            why = f"its worker {w.id} is {w.status.value}" if w is not None else "its worker left the fleet"
            item.update(
                reason="worker_unavailable",
                detail=f"{why} and no other worker could take it",
                best_worker=None,
                best_score=None,
                worker_chosen_score=None,
            )


FleetFit = Callable[[int, int], dict[str, Any] | None]


class PolicyBox:
    """A policy shared by the warehouses that use it, one decision at a time.

    ``fleet_fit(humans, agvs)``: for a learned policy, how the fleet it decides for compares
    with the one it was trained on (the answer's ``solve.model_fleet``); None otherwise."""

    def __init__(self, policy: PolicyBase, model_version: str | None = None, fleet_fit: FleetFit | None = None) -> None:
        self.policy = policy
        self.model_version = model_version
        self.fleet_fit = fleet_fit
        self.lock = threading.Lock()

    def model_fleet(self, workers: Sequence[Worker]) -> dict[str, Any] | None:
        """The answer's ``solve.model_fleet`` for a fleet (None for policies that learned nothing)."""
        if self.fleet_fit is None:
            return None
        humans = sum(1 for w in workers if w.kind is WorkerKind.HUMAN)
        return self.fleet_fit(humans, len(workers) - humans)

    def decide(self, state: EpochState) -> Decision:
        with self.lock:
            return self.policy.decide(state)

    def with_policy(self, fn: Callable[[PolicyBase], T]) -> T:
        """``fn(policy)`` with exclusive use of a policy instance (the explanation re-scores an epoch)."""
        with self.lock:
            return fn(self.policy)


class WarehouseEngine:
    """The decision engine of one warehouse (pure: no database, no I/O)."""

    def __init__(self, config: WarehouseConfig, policy: PolicyBox, state: EngineState | None = None) -> None:
        self.config = config
        self.wh = config.warehouse
        self.policy = policy
        self.state = state or EngineState(workers=config.fleet, orders={})
        self._fallback = GreedyNearestPolicy()

    # ------------------------------------------------------------------ reconcile
    def _reports(self, inp: EpochInput) -> dict[str, tuple[int, Telemetry]]:
        """Each reported worker's telemetry (and its index in the request); unknown or repeated ids refused."""
        by_id = {w.id for w in self.state.workers}
        errors: list[tuple[tuple[str | int, ...], str]] = []
        reports: dict[str, tuple[int, Telemetry]] = {}
        for i, t in enumerate(inp.workers):
            if t.id not in by_id:
                errors.append((("body", "workers", i, "id"), f"unknown worker {t.id!r}"))
            elif t.id in reports:
                errors.append((("body", "workers", i, "id"), f"worker {t.id!r} reported twice"))
            else:
                reports[t.id] = (i, t)
        if errors:
            raise InputError(errors)
        return reports

    def _position(
        self, w: Worker, i: int, t: Telemetry, errors: list[tuple[tuple[str | int, ...], str]]
    ) -> tuple[int, float] | None:
        """The reported (next node, minutes to it) of a worker, or None (an error is recorded).

        Any finite ``to_next`` is accepted (a slow worker may need longer than the nominal edge);
        the next node must be adjacent to ``node``."""
        wh = self.wh
        loc = ("body", "workers", i)
        n = wh.layout.n
        if not 0 <= t.node < n:
            errors.append(((*loc, "node"), f"unknown node {t.node} (the layout has nodes 0..{n - 1})"))
            return None
        if t.to_next <= EPS:
            return -1, 0.0
        if t.next_node is None:
            errors.append(((*loc, "next_node"), "required when to_next > 0"))
            return None
        if (t.node, t.next_node) not in wh.edge_length:
            errors.append(((*loc, "next_node"), f"no edge between node {t.node} and node {t.next_node}"))
            return None
        return int(t.next_node), float(t.to_next)

    def _claims(
        self, reports: Mapping[str, tuple[int, Telemetry]], orders: Mapping[str, OrderRecord]
    ) -> tuple[dict[str, tuple[str, bool, float | None]], set[str]]:
        """Every order a report says was picked or delivered: order id -> (worker id, delivered, minute).

        A worker may pick (or deliver) an order of its own route, one given to another worker or one
        released or cancelled (the floor is the source of truth); what cannot happen is refused: an
        unknown order, one already delivered, one on board another worker, one claimed by two workers.
        Also returns the orders taken from another worker's plan (``picked_by_other``)."""
        onboard_of = {o.id: w.id for w in self.state.workers for o in w.onboard}
        pending_of = {o.id: w.id for w in self.state.workers for o in w.pending}
        errors: list[tuple[tuple[str | int, ...], str]] = []
        claims: dict[str, tuple[str, bool, float | None]] = {}
        others: set[str] = set()
        for wid, (i, t) in reports.items():
            loc = ("body", "workers", i)
            delivered = {d.id: d.at for d in t.delivered}
            items = [("picked", p, None) for p in t.picked] + [("delivered", d.id, d.at) for d in t.delivered]
            for key, oid, at in items:
                if key == "picked" and oid in delivered:
                    continue  # picked and dropped within the epoch: the delivery says it all
                rec = orders.get(oid)
                if rec is None:
                    errors.append(((*loc, key), f"unknown order {oid!r}"))
                    continue
                holder = onboard_of.get(oid)
                if holder is not None and holder != wid:
                    errors.append(((*loc, key), f"order {oid!r} is on board worker {holder}"))
                    continue
                if rec.status == "delivered":
                    errors.append(((*loc, key), f"order {oid!r} was already delivered"))
                    continue
                if oid in claims and claims[oid][0] != wid:
                    errors.append(((*loc, key), f"order {oid!r} is also reported by worker {claims[oid][0]}"))
                    continue
                claims[oid] = (wid, key == "delivered", at)
                if holder is None and pending_of.get(oid) != wid:
                    others.add(oid)
        if errors:
            raise InputError(errors)
        return claims, others

    def _reconcile(
        self, inp: EpochInput, orders: dict[str, OrderRecord], changed: dict[str, OrderRecord]
    ) -> Reconciled:
        """The workers as the floor reports them (the prediction for those not reported), and the order records moved
        on."""
        wh, st = self.wh, self.state
        now = inp.time
        reports = self._reports(inp)
        claims, others = self._claims(reports, orders)
        errors: list[tuple[tuple[str | int, ...], str]] = []
        out: list[Worker] = []
        rec = Reconciled()
        claimed: dict[str, dict[str, tuple[bool, float | None]]] = {}  # worker id -> its claims
        for oid, (wid, dlv, at) in claims.items():
            claimed.setdefault(wid, {})[oid] = (dlv, at)
        for w in st.workers:
            predicted, picked_t, delivered_t = w, dict[str, float](), dict[str, float]()
            if st.last_time is not None:
                step = advance(wh, w, st.last_time, now - st.last_time)
                predicted = step.worker
                picked_t = {o.id: at for o, at in step.picked}
                delivered_t = {o.id: at for o, at in step.delivered}
            rep = reports.get(w.id)
            if rep is None:
                nw, picked, delivered = self._predicted(w, predicted, picked_t, delivered_t, claims)
            else:
                i, t = rep
                pos = self._position(w, i, t, errors)
                if pos is None:
                    continue
                mine = dict(claimed.get(w.id, {}))
                nw, picked, delivered = self._reported(w, predicted, t, pos, now, mine, claims, orders, picked_t)
            taken = [o.id for o in w.pending if o.id in claims and claims[o.id][0] != w.id]
            if taken:
                rec.rerouted.add(w.id)
            if rep is not None and not nw.idle and st.last_time is not None:
                planned_end = remaining_route_minutes(wh, predicted) if not predicted.idle else 0.0
                if remaining_route_minutes(wh, nw) > planned_end + 1e-6:
                    rec.delayed.add(w.id)
            moved = (nw.node, nw.next_node, nw.to_next) != (predicted.node, predicted.next_node, predicted.to_next)
            if (moved or taken or nw.pending != predicted.pending) and len(nw.pending) > 1:
                better = plan_route(wh, nw.with_(pending=()), nw.pending, now)
                route = better.route if better is not None else nw.pending
                route = pick_order(wh, nw.with_(pending=route))
                if route != nw.pending:
                    nw = nw.with_(pending=route)
                    rec.rerouted.add(w.id)
            for oid, at in picked:
                r = orders[oid]
                status = "cancelled" if r.status == "cancelled" else "picked"
                orders[oid] = changed[oid] = r.with_(status=status, worker_id=w.id, picked_at=at)
            for oid, at in delivered:
                r = orders[oid]
                picked_at = r.picked_at if r.picked_at is not None else picked_t.get(oid, at)
                status = "cancelled" if r.status == "cancelled" else "delivered"
                orders[oid] = changed[oid] = r.with_(
                    status=status, worker_id=w.id, delivered_at=float(at), picked_at=picked_at, at_risk=False
                )
            out.append(nw)
        if errors:
            raise InputError(errors)
        rec.workers = out
        rec.picked_by_other = len(others)
        return rec

    def _predicted(
        self,
        w: Worker,
        predicted: Worker,
        picked_t: Mapping[str, float],
        delivered_t: Mapping[str, float],
        claims: Mapping[str, tuple[str, bool, float | None]],
    ) -> tuple[Worker, list[tuple[str, float]], list[tuple[str, float]]]:
        """A worker left out of the telemetry: the literal execution of its last answer, less what another worker
        took."""
        lost = {oid for oid, (wid, _, _) in claims.items() if wid != w.id}
        nw = predicted
        if lost & ({o.id for o in predicted.pending} | {o.id for o in predicted.onboard} | set(delivered_t)):
            nw = predicted.with_(
                pending=tuple(o for o in predicted.pending if o.id not in lost),
                onboard=tuple(o for o in predicted.onboard if o.id not in lost),
            )
        picked = [(oid, at) for oid, at in picked_t.items() if oid not in delivered_t and oid not in lost]
        delivered = [(oid, at) for oid, at in delivered_t.items() if oid not in lost]
        return nw, picked, delivered

    def _reported(
        self,
        w: Worker,
        predicted: Worker,
        t: Telemetry,
        pos: tuple[int, float],
        now: float,
        mine: dict[str, tuple[bool, float | None]],
        claims: Mapping[str, tuple[str, bool, float | None]],
        orders: Mapping[str, OrderRecord],
        picked_t: Mapping[str, float],
    ) -> tuple[Worker, list[tuple[str, float]], list[tuple[str, float]]]:
        """A reported worker: where it is, its status, what it carries now (its own picks and those it took:
        ``mine``, order id -> (delivered, minute), a copy this call may extend)."""
        if pos[1] <= EPS and self.wh.is_dropoff[int(t.node)]:
            # standing on a drop-off: the cancelled orders it carried are handed back there (reported or not)
            for o in w.onboard:
                if orders[o.id].status == "cancelled" and o.id not in mine:
                    mine[o.id] = (True, None)
        onboard = tuple(o for o in w.onboard if not (o.id in mine and mine[o.id][0]))
        held = {o.id for o in onboard}
        onboard += tuple(orders[oid].order for oid, (dlv, _) in mine.items() if not dlv and oid not in held)
        pending = tuple(o for o in w.pending if o.id not in claims)  # a claimed order leaves every route
        battery = (t.battery if t.battery is not None else predicted.battery) if w.kind is WorkerKind.AGV else 100.0
        charging = t.charging if t.charging is not None else predicted.charging
        nxt, rem = pos
        nw = w.with_(
            node=int(t.node),
            next_node=nxt,
            to_next=rem,
            battery=float(battery),
            pending=pending,
            onboard=onboard,
            status=t.status,
            charging=bool(charging),
        )
        if nw.charging and not nw.can_charge:  # a charge flag holds only for a worker that may charge now
            nw = nw.with_(charging=False)
        picked = [(oid, picked_t.get(oid, now)) for oid, (dlv, _) in mine.items() if not dlv]
        delivered = [(oid, at if at is not None else now) for oid, (dlv, at) in mine.items() if dlv]
        return nw, picked, delivered

    # ------------------------------------------------------------------ step
    def _new_orders(self, inp: EpochInput, orders: Mapping[str, OrderRecord]) -> list[Order]:
        """The epoch's new orders, checked (an id may come again only after it was not kept: rejected or released)."""
        wh = self.wh
        now = float(inp.time)
        errors: list[tuple[tuple[str | int, ...], str]] = []
        new: list[Order] = []
        ids: set[str] = set()
        n = wh.layout.n
        for i, o in enumerate(inp.orders):
            loc = ("body", "orders", i)
            if o.id in ids:
                errors.append(((*loc, "id"), f"duplicate order id {o.id!r} in this epoch"))
                continue
            ids.add(o.id)
            known = orders.get(o.id)
            if known is not None and known.status not in ("rejected", "released"):
                errors.append(((*loc, "id"), f"order {o.id!r} is already {known.status}"))
                continue
            if not 0 <= o.node < n:
                errors.append(((*loc, "node"), f"unknown node {o.node} (the layout has nodes 0..{n - 1})"))
                continue
            arrival = now if o.arrival is None else float(o.arrival)
            if arrival > now + EPS:
                errors.append(((*loc, "arrival"), f"after the epoch time {now}"))
                continue
            deadline = arrival + wh.scenario.max_delay if o.deadline is None else float(o.deadline)
            if deadline < arrival:
                errors.append(((*loc, "deadline"), "before the order's arrival"))
                continue
            new.append(Order(o.id, int(o.node), arrival, deadline, bool(o.human_only)))
        if errors:
            raise InputError(errors)
        return new

    def _cancel(
        self,
        inp: EpochInput,
        orders: dict[str, OrderRecord],
        changed: dict[str, OrderRecord],
        workers: list[Worker],
        new: list[Order],
        rec: Reconciled,
    ) -> tuple[list[Worker], list[Order]]:
        """Apply the epoch's cancellations: off every route, on-board ones named; returns the workers and the new
        orders kept."""
        if not inp.cancelled:
            return workers, new
        errors: list[tuple[tuple[str | int, ...], str]] = []
        new_ids = {o.id for o in new}
        want: list[str] = []
        for i, oid in enumerate(inp.cancelled):
            r = orders.get(oid)
            if r is None and oid not in new_ids:
                errors.append((("body", "cancelled", i), f"unknown order {oid!r}"))
            elif r is not None and r.status == "delivered" and oid not in new_ids:
                errors.append(
                    (("body", "cancelled", i), f"order {oid!r} was already delivered at minute {r.delivered_at}")
                )
            elif oid not in want:
                want.append(oid)
        if errors:
            raise InputError(errors)
        done = cancel_orders(workers, want)
        rec.rerouted.update(done.unpicked.values())
        for oid in want:
            r = orders.get(oid)
            if oid in new_ids and (r is None or r.status in ("rejected", "released")):
                o = next(x for x in new if x.id == oid)
                r = OrderRecord(o, "cancelled", int(inp.epoch))
            elif r is None or r.status == "cancelled":
                continue
            else:
                r = replace(r, status="cancelled", at_risk=False)
            orders[oid] = changed[oid] = r
            rec.cancelled.append(oid)
        rec.cancelled_on_board.extend(oid for oid in want if oid in done.on_board)
        return list(done.workers), [o for o in new if o.id not in set(want)]

    def step(self, inp: EpochInput, explain: bool = False) -> EpochOutcome:
        """Answer one epoch; returns the answer and the new state (``self`` is not changed).

        ``explain``: add ``explanation`` to the answer (``app.engine.explain``), computed after
        the decision (not counted in ``solve_ms``)."""
        st = self.state
        now = float(inp.time)
        orders = dict(st.orders)
        changed: dict[str, OrderRecord] = {}
        offer = self._offer(inp, orders, changed)
        state = EpochState(self.wh, int(inp.epoch), now, offer.workers, offer.offered)
        decision, actions, solve_ms, fallback_reason = self._decide(state)
        explanation = self._explain(state, actions, decision, fallback_reason) if explain else None
        planned, decisions, assigned = self._plan(state, actions, offer.rec, orders, changed)
        unassigned = self._reject(inp, offer, assigned, orders, changed)
        released_lost = [o for o in offer.again if o.id not in assigned]
        if explanation is not None and released_lost:
            _explain_released(explanation, released_lost, offer.reported)
        at_risk = self._at_risk(planned, decisions, orders, changed)
        response = self._response(
            inp, decisions, unassigned, at_risk, offer.rec, decision, planned, solve_ms, fallback_reason
        )
        response["explanation"] = explanation  # None unless asked for
        summary = self._summary(offer, planned, orders, assigned, released_lost, decision, solve_ms)
        arrived_ids = {o.id for o in offer.arrived}
        new_recs = [changed[i] for i in changed if i in arrived_ids and i not in st.orders]
        changed_recs = [changed[i] for i in changed if not (i in arrived_ids and i not in st.orders)]
        next_state = EngineState(tuple(planned), orders, int(inp.epoch), now)
        return EpochOutcome(next_state, response, new_recs, changed_recs, summary)

    def _offer(self, inp: EpochInput, orders: dict[str, OrderRecord], changed: dict[str, OrderRecord]) -> _Offer:
        """The floor before the decision (telemetry, new orders, cancellations, workers that left) and the orders
        offered."""
        rec = self._reconcile(inp, orders, changed)
        arrived = self._new_orders(inp, orders)
        reported, new = self._cancel(inp, orders, changed, rec.workers, arrived, rec)
        workers, released = release_unavailable(reported)
        rec.rerouted.update(w.id for w, before in zip(workers, reported, strict=True) if w.pending != before.pending)
        new_ids = {o.id for o in new}
        again = [
            o
            for o in (*released, *self.state.reoffer)
            if orders[o.id].status in ("assigned", "released") and o.id not in new_ids
        ]
        return _Offer(rec, arrived, reported, workers, new, again)

    def _decide(self, state: EpochState) -> tuple[Decision, dict[str, Action], float, str | None]:
        """The policy's decision, checked: (decision, actions, solve ms, fallback reason); a policy that
        fails is replaced by the greedy answer, flagged, so the epoch is never lost."""
        t0 = _time.perf_counter()
        fallback_reason = None
        try:
            decision = self.policy.decide(state)
            actions = validate_decision(self.wh, state, decision)
        except Exception as exc:  # a policy failure must not lose the epoch: answer greedily, flagged
            fallback_reason = f"{type(exc).__name__}: {exc}"
            decision = self._fallback.decide(state)
            decision.fallback = True
            actions = validate_decision(self.wh, state, decision)
        return decision, actions, (_time.perf_counter() - t0) * 1000.0, fallback_reason

    def _explain(
        self, state: EpochState, actions: dict[str, Action], decision: Decision, fallback_reason: str | None
    ) -> dict[str, Any]:
        """The explanation of the decided epoch, by the policy that answered it."""
        if fallback_reason:
            return explain_epoch(self._fallback, state, actions, decision)
        return self.policy.with_policy(lambda p: explain_epoch(p, state, actions, decision))

    def _plan(
        self,
        state: EpochState,
        actions: Mapping[str, Action],
        rec: Reconciled,
        orders: dict[str, OrderRecord],
        changed: dict[str, OrderRecord],
    ) -> tuple[list[Worker], list[dict[str, Any]], set[str]]:
        """Apply each worker's action: (the planned workers, the answer's decisions, the orders assigned)."""
        wh, now, epoch = self.wh, state.now, state.epoch
        planned: list[Worker] = []
        decisions = []
        assigned: set[str] = set()
        for i, w in enumerate(state.workers):
            a = actions[w.id]
            pw = apply_action(wh, w, a)
            planned.append(pw)
            stops, drop = route_etas(wh, pw, now)
            for order in a.orders:
                assigned.add(order.id)
                orders[order.id] = changed[order.id] = OrderRecord(order, "assigned", epoch, worker_id=w.id)
            decisions.append(
                {
                    "worker_id": w.id,
                    "action": a.kind.value,
                    "new_order_ids": [o.id for o in a.orders],
                    "route": stops,
                    "dropoff_eta": drop,
                    "charger": wh.charger_for(pw.start[0]) if pw.charging else None,
                    "status": w.status.value,
                    "rerouted": w.id in rec.rerouted,
                    "delayed": w.id in rec.delayed,
                    "battery_short": state.battery_short[i],
                }
            )
        return planned, decisions, assigned

    @staticmethod
    def _reject(
        inp: EpochInput,
        offer: _Offer,
        assigned: set[str],
        orders: dict[str, OrderRecord],
        changed: dict[str, OrderRecord],
    ) -> list[str]:
        """Reject every offered order left unassigned (a re-offered one keeps its first epoch); returns their ids."""
        unavailable_ids = {o.id for o in offer.again}
        unassigned = [o.id for o in offer.offered if o.id not in assigned]
        for order in offer.offered:
            if order.id not in assigned:
                prev = orders.get(order.id)
                epoch = prev.epoch if prev is not None and order.id in unavailable_ids else int(inp.epoch)
                orders[order.id] = changed[order.id] = OrderRecord(order, "rejected", epoch)
        return unassigned

    def _response(
        self,
        inp: EpochInput,
        decisions: list[dict[str, Any]],
        unassigned: list[str],
        at_risk: list[str],
        rec: Reconciled,
        decision: Decision,
        planned: Sequence[Worker],
        solve_ms: float,
        fallback_reason: str | None,
    ) -> dict[str, Any]:
        """The epoch's answer (without its ``explanation``)."""
        model_version = self.policy.model_version or decision.info.get("model_version")
        return {
            "warehouse_id": self.config.id,
            "epoch": int(inp.epoch),
            "time": float(inp.time),
            "decisions": decisions,
            "unassigned_order_ids": unassigned,
            "at_risk_order_ids": at_risk,
            "cancelled_on_board": list(rec.cancelled_on_board),
            "solve": {
                "policy": self.config.policy,
                "model_version": None if model_version is None else str(model_version),
                "model_fleet": self.policy.model_fleet(planned),
                "objective": decision.objective,
                "solve_ms": solve_ms,
                "fallback": bool(decision.fallback),
                "optimal": bool(decision.optimal),
                "fallback_reason": fallback_reason,
            },
        }

    @staticmethod
    def _summary(
        offer: _Offer,
        planned: Sequence[Worker],
        orders: Mapping[str, OrderRecord],
        assigned: set[str],
        released_lost: Sequence[Order],
        decision: Decision,
        solve_ms: float,
    ) -> dict[str, Any]:
        """The epoch's figures (metrics, the epoch log, the stream)."""
        rec = offer.rec
        agvs = [w for w in planned if w.kind is WorkerKind.AGV]
        cancelled_now = sum(1 for w in planned for o in w.onboard if orders[o.id].status == "cancelled")
        return {
            "new_orders": len(offer.arrived),
            "assigned_orders": len(assigned & {o.id for o in offer.new}),
            "agvs_charging": sum(1 for w in agvs if w.charging),
            "agv_battery_mean": (sum(w.battery for w in agvs) / len(agvs)) if agvs else None,
            "solve_ms": solve_ms,
            "fallback": bool(decision.fallback),
            "cancelled": list(rec.cancelled),
            "cancelled_on_board": list(rec.cancelled_on_board),
            "cancelled_on_board_now": cancelled_now,
            "floor": {
                "rerouted": len(rec.rerouted),
                "delayed": len(rec.delayed),
                "picked_by_other": rec.picked_by_other,
                "cancelled": len(rec.cancelled),
                "cancelled_on_board": len(rec.cancelled_on_board),
                "replanned_unavailable": len(offer.again) - len(released_lost),
                "released_unavailable": len(released_lost),
                "unavailable": sum(1 for w in planned if not w.available),
            },
        }

    @staticmethod
    def _at_risk(
        planned: Sequence[Worker],
        decisions: Sequence[dict[str, Any]],
        orders: dict[str, OrderRecord],
        changed: dict[str, OrderRecord],
    ) -> list[str]:
        """Every live order whose planned drop-off is past its deadline, or on board a worker that cannot move."""
        at_risk: list[str] = []
        for pw, dec in zip(planned, decisions, strict=True):
            eta = dec["dropoff_eta"]
            for held in pw.pending + pw.onboard:
                rec = orders[held.id]
                if rec.status == "cancelled":
                    continue
                risky = not pw.available or (isinstance(eta, (int, float)) and eta > held.deadline + EPS)
                if risky:
                    at_risk.append(held.id)
                if rec.at_risk != risky or held.id in changed:
                    orders[held.id] = changed[held.id] = rec.with_(at_risk=risky)
        return at_risk

    # ------------------------------------------------------------------ fleet changes
    def change_fleet(self, worker_id: str, spec: Mapping[str, Any] | None) -> FleetChange:
        """``PUT`` (``spec``: a fleet entry) or ``DELETE`` (None) of a worker between epochs: the new
        configuration and state (``self`` is not changed).

        A replaced worker keeps what it carries (a change of kind while it carries orders is a
        conflict); the unpicked orders of a replaced or removed worker are released (offered
        again at the next epoch). A worker with orders on board cannot leave, nor can the last one."""
        st, cfg = self.state, self.config
        old = next((w for w in st.workers if w.id == worker_id), None)
        defs = [dict(d) for d in cfg.definition.get("fleet") or []]
        if spec is None:
            if old is None:
                raise NotFound(f"unknown worker {worker_id!r}")
            if old.onboard:
                raise FleetConflict(
                    f"worker {worker_id} carries order(s) {[o.id for o in old.onboard]}: report them delivered first "
                    "(a cancelled one is handed back when the worker is reported on a drop-off)"
                )
            if len(st.workers) == 1:
                raise FleetConflict(f"worker {worker_id} is the warehouse's last worker")
            entry, worker, action = None, None, "removed"
            defs = [d for d in defs if d.get("id") != worker_id]
            workers = tuple(w for w in st.workers if w.id != worker_id)
        else:
            entry, worker = fleet_worker(cfg, worker_id, spec)
            if old is not None and old.onboard:
                if old.kind is not worker.kind:
                    raise FleetConflict(
                        f"worker {worker_id} carries order(s) {[o.id for o in old.onboard]}: its kind cannot change now"
                    )
                worker = worker.with_(onboard=old.onboard)
            action = "added" if old is None else "replaced"
            if old is None:
                defs.append(entry)
                workers = (*st.workers, worker)
            else:
                defs = [entry if d.get("id") == worker_id else d for d in defs]
                workers = tuple(worker if w.id == worker_id else w for w in st.workers)
        released = old.pending if old is not None else ()
        orders = dict(st.orders)
        recs = []
        for o in released:
            rec = replace(orders[o.id], status="released", worker_id=None, at_risk=False)
            orders[o.id] = rec
            recs.append(rec)
        state = EngineState(workers, orders, st.last_epoch, st.last_time, st.reoffer + tuple(released))
        return FleetChange(action, with_fleet(cfg, defs), state, worker, entry, recs)

    # ------------------------------------------------------------------ views
    def snapshot(self) -> dict[str, Any]:
        """The warehouse's state: workers with their plans and ETAs, live orders, last epoch."""
        st = self.state
        now = st.last_time if st.last_time is not None else 0.0
        workers = []
        for w in st.workers:
            stops, drop = route_etas(self.wh, w, now)
            workers.append(
                {
                    **worker_position(w),
                    "battery": w.battery,
                    "charging": w.charging,
                    "status": w.status.value,
                    "onboard": [o.id for o in w.onboard],
                    "route": stops,
                    "dropoff_eta": drop,
                }
            )
        live = [
            {
                "id": r.order.id,
                "node": r.order.node,
                "arrival": r.order.arrival,
                "deadline": r.order.deadline,
                "human_only": r.order.human_only,
                "status": r.status,
                "worker_id": r.worker_id,
                "at_risk": r.at_risk,
            }
            for r in st.orders.values()
            if r.live
        ]
        return {
            "warehouse_id": self.config.id,
            "last_epoch": st.last_epoch,
            "last_time": st.last_time,
            "workers": workers,
            "open_orders": live,
        }


def restore_state(
    fleet: Sequence[Worker],
    workers: Sequence[Mapping[str, Any]],
    orders: Sequence[OrderRecord],
    last_epoch: int | None,
    last_time: float | None,
) -> EngineState:
    """Rebuild the engine state from stored worker rows (plans as order ids) and order records.

    Orders stored as ``released`` (a fleet change took them off a route) are offered again at the next epoch."""
    recs = {r.order.id: r for r in orders}
    by_id = {w["worker_id"]: w for w in workers}
    out = []
    for f in fleet:
        row = by_id.get(f.id)
        if row is None:
            out.append(f)
            continue
        out.append(
            f.with_(
                node=int(row["node"]),
                next_node=int(row["next_node"]),
                to_next=float(row["to_next"]),
                battery=float(row["battery"]),
                charging=bool(row["charging"]),
                pending=tuple(recs[i].order for i in row["pending"]),
                onboard=tuple(recs[i].order for i in row["onboard"]),
                status=WorkerStatus(row.get("status") or WorkerStatus.AVAILABLE.value),
            )
        )
    reoffer = tuple(sorted((r.order for r in orders if r.status == "released"), key=lambda o: (o.arrival, o.id)))
    return EngineState(tuple(out), recs, last_epoch, last_time, reoffer)
