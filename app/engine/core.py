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

from app.domain.dynamics import advance, apply_action
from app.domain.feasibility import plan_route
from app.domain.model import Order, Worker, WorkerKind
from app.domain.warehouse import Warehouse
from app.engine.config import WarehouseConfig
from app.engine.errors import InputError
from app.policies.base import Decision, EpochState, GreedyNearestPolicy, Policy, validate_decision

EPS = 1e-9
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


@dataclass(frozen=True)
class EpochInput:
    epoch: int
    time: float
    orders: tuple[OrderIn, ...] = ()
    workers: tuple[Telemetry, ...] = ()


# ---------------------------------------------------------------------- state
@dataclass(frozen=True)
class OrderRecord:
    """An order and where it stands: assigned, picked, delivered or rejected."""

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


@dataclass(frozen=True)
class EngineState:
    """Everything the engine knows after an epoch (post-decision: the plan it handed out)."""

    workers: tuple[Worker, ...]
    orders: Mapping[str, OrderRecord]
    last_epoch: int | None = None
    last_time: float | None = None


@dataclass
class StepResult:
    state: EngineState
    response: dict[str, Any]
    new_orders: list[OrderRecord] = field(default_factory=list)
    changed_orders: list[OrderRecord] = field(default_factory=list)
    summary: dict[str, Any] = field(default_factory=dict)

    @property
    def open_orders(self) -> int:
        """How many orders are live (assigned or picked) after the epoch: every live order is on
        exactly one worker's plan (pending or on board), so this counts the plans, not every order
        the warehouse ever received (tests check it against that scan)."""
        return sum(len(w.pending) + len(w.onboard) for w in self.state.workers)


# ---------------------------------------------------------------------- helpers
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


class PolicyBox:
    """A policy shared by the warehouses that use it, one decision at a time."""

    def __init__(self, policy: Policy, model_version: str | None = None) -> None:
        self.policy = policy
        self.model_version = model_version
        self.lock = threading.Lock()

    def decide(self, state: EpochState) -> Decision:
        with self.lock:
            return self.policy.decide(state)

    def with_policy(self, fn: Callable[[Policy], T]) -> T:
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
    def _reconcile(self, inp: EpochInput, orders: dict[str, OrderRecord], changed: dict[str, OrderRecord]) -> tuple[list[Worker], set[str]]:
        wh, st = self.wh, self.state
        now = inp.time
        errors: list[tuple[tuple[str | int, ...], str]] = []
        by_id = {w.id: i for i, w in enumerate(st.workers)}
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
        n = wh.layout.n
        out: list[Worker] = []
        rerouted: set[str] = set()
        for w in st.workers:
            predicted = None
            picked_t: dict[str, float] = {}
            delivered_t: dict[str, float] = {}
            if st.last_time is not None:
                step = advance(wh, w, st.last_time, now - st.last_time)
                predicted = step.worker
                picked_t = {o.id: at for o, at in step.picked}
                delivered_t = {o.id: at for o, at in step.delivered}
            rep = reports.get(w.id)
            if rep is None:
                nw = predicted or w
                picked = [oid for oid in picked_t if oid not in delivered_t]
                delivered = [Delivery(oid, at) for oid, at in delivered_t.items()]
            else:
                i, t = rep
                loc = ("body", "workers", i)
                if not 0 <= t.node < n:
                    errors.append(((*loc, "node"), f"unknown node {t.node} (the layout has nodes 0..{n - 1})"))
                    continue
                nxt, rem = -1, 0.0
                if t.to_next > EPS:
                    if t.next_node is None:
                        errors.append(((*loc, "next_node"), "required when to_next > 0"))
                        continue
                    if (t.node, t.next_node) not in wh.edge_length:
                        errors.append(((*loc, "next_node"), f"no edge between node {t.node} and node {t.next_node}"))
                        continue
                    if t.to_next > wh.edge_length[(t.node, t.next_node)] * wh.edge_minutes[w.kind] + 1e-6:
                        errors.append(((*loc, "to_next"), "longer than the edge takes"))
                        continue
                    nxt, rem = t.next_node, float(t.to_next)
                pending_ids = {o.id for o in w.pending}
                carried_ids = pending_ids | {o.id for o in w.onboard}
                bad = [p for p in t.picked if p not in pending_ids]
                if bad:
                    errors.append(((*loc, "picked"), f"order(s) {bad} are not on worker {w.id}'s route"))
                    continue
                badd = [d.id for d in t.delivered if d.id not in carried_ids]
                if badd:
                    errors.append(((*loc, "delivered"), f"order(s) {badd} are not carried or planned by worker {w.id}"))
                    continue
                dset = {d.id for d in t.delivered}
                pset = set(t.picked)
                onboard = tuple(o for o in w.onboard if o.id not in dset) + tuple(
                    o for p in t.picked for o in w.pending if o.id == p and p not in dset
                )
                pending = tuple(o for o in w.pending if o.id not in pset and o.id not in dset)
                if w.kind is WorkerKind.AGV:
                    battery = t.battery if t.battery is not None else (predicted or w).battery
                else:
                    battery = 100.0
                charging = t.charging if t.charging is not None else bool(predicted and predicted.charging)
                nw = w.with_(
                    node=t.node,
                    next_node=nxt,
                    to_next=rem,
                    battery=float(battery),
                    pending=pending,
                    onboard=onboard,
                    charging=bool(charging) and not pending and not onboard and w.kind is WorkerKind.AGV,
                )
                moved = predicted is None or (nw.node, nw.next_node, nw.to_next) != (
                    predicted.node,
                    predicted.next_node,
                    predicted.to_next,
                )
                if moved and len(nw.pending) > 1:
                    better = plan_route(wh, nw.with_(pending=()), nw.pending, now)
                    if better is not None and better.route != nw.pending:
                        nw = nw.with_(pending=better.route)
                        rerouted.add(w.id)
                picked = list(t.picked)
                delivered = list(t.delivered)
            for oid in picked:
                rec = orders[oid]
                rec = replace(rec, status="picked", picked_at=picked_t.get(oid, now))
                orders[oid] = changed[oid] = rec
            for d in delivered:
                rec = orders[d.id]
                at = d.at if d.at is not None else delivered_t.get(d.id, now)
                picked_at = rec.picked_at if rec.picked_at is not None else picked_t.get(d.id, at)
                rec = replace(rec, status="delivered", delivered_at=float(at), picked_at=picked_at, at_risk=False)
                orders[d.id] = changed[d.id] = rec
            out.append(nw)
        if errors:
            raise InputError(errors)
        return out, rerouted

    # ------------------------------------------------------------------ step
    def step(self, inp: EpochInput, explain: bool = False) -> StepResult:
        """Answer one epoch; returns the answer and the new state (``self`` is not changed).

        ``explain``: add ``explanation`` to the answer (``app.engine.explain``), computed after
        the decision (not counted in ``solve_ms``)."""
        wh, st = self.wh, self.state
        now = float(inp.time)
        orders = dict(st.orders)
        changed: dict[str, OrderRecord] = {}
        workers, rerouted = self._reconcile(inp, orders, changed)

        # the epoch's new orders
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
            if known is not None and known.status != "rejected":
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

        state = EpochState(wh, int(inp.epoch), now, tuple(workers), tuple(new))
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
        solve_ms = (_time.perf_counter() - t0) * 1000.0
        explanation = None
        if explain:
            from app.engine.explain import explain_epoch

            if fallback_reason:
                explanation = explain_epoch(self._fallback, state, actions, decision)
            else:
                explanation = self.policy.with_policy(lambda p: explain_epoch(p, state, actions, decision))

        planned: list[Worker] = []
        decisions = []
        assigned: set[str] = set()
        for i, w in enumerate(workers):
            a = actions[w.id]
            pw = apply_action(wh, w, a)
            planned.append(pw)
            stops, drop = route_etas(wh, pw, now)
            for order in a.orders:
                assigned.add(order.id)
                rec = OrderRecord(order, "assigned", int(inp.epoch), worker_id=w.id)
                orders[order.id] = changed[order.id] = rec
            decisions.append(
                {
                    "worker_id": w.id,
                    "action": a.kind.value,
                    "new_order_ids": [o.id for o in a.orders],
                    "route": stops,
                    "dropoff_eta": drop,
                    "charger": wh.charger_for(pw.start[0]) if pw.charging else None,
                    "rerouted": w.id in rerouted,
                    "battery_short": state.battery_short[i],
                }
            )
        unassigned = [o.id for o in new if o.id not in assigned]
        for order in new:
            if order.id not in assigned:
                orders[order.id] = changed[order.id] = OrderRecord(order, "rejected", int(inp.epoch))

        # deadline risk: every live order whose planned drop-off is past its deadline
        at_risk: list[str] = []
        for pw, dec in zip(planned, decisions, strict=True):
            eta = dec["dropoff_eta"]
            for held in pw.pending + pw.onboard:
                risky = isinstance(eta, (int, float)) and eta > held.deadline + EPS
                rec = orders[held.id]
                if risky:
                    at_risk.append(held.id)
                if rec.at_risk != risky or held.id in changed:
                    orders[held.id] = changed[held.id] = replace(rec, at_risk=risky)

        model_version = self.policy.model_version or decision.info.get("model_version")
        response = {
            "warehouse_id": self.config.id,
            "epoch": int(inp.epoch),
            "time": now,
            "decisions": decisions,
            "unassigned_order_ids": unassigned,
            "at_risk_order_ids": at_risk,
            "solve": {
                "policy": self.config.policy,
                "model_version": None if model_version is None else str(model_version),
                "objective": decision.objective,
                "solve_ms": solve_ms,
                "fallback": bool(decision.fallback),
                "optimal": bool(decision.optimal),
                "fallback_reason": fallback_reason,
            },
        }
        response["explanation"] = explanation  # None unless asked for
        agvs = [w for w in planned if w.kind is WorkerKind.AGV]
        summary = {
            "new_orders": len(new),
            "assigned_orders": len(assigned),
            "agvs_charging": sum(1 for w in agvs if w.charging),
            "agv_battery_mean": (sum(w.battery for w in agvs) / len(agvs)) if agvs else None,
            "solve_ms": solve_ms,
            "fallback": bool(decision.fallback),
        }
        new_ids = {o.id for o in new if o.id not in st.orders}
        new_recs = [changed[i] for i in changed if i in new_ids]
        changed_recs = [changed[i] for i in changed if i not in new_ids]
        next_state = EngineState(tuple(planned), orders, int(inp.epoch), now)
        return StepResult(next_state, response, new_recs, changed_recs, summary)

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
                    "id": w.id,
                    "kind": w.kind.value,
                    "capacity": w.capacity,
                    "node": w.node,
                    "next_node": None if w.next_node < 0 else w.next_node,
                    "to_next": w.to_next,
                    "battery": w.battery,
                    "charging": w.charging,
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
    """Rebuild the engine state from stored worker rows (plans as order ids) and order records."""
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
            )
        )
    return EngineState(tuple(out), recs, last_epoch, last_time)
