"""Applying decisions and moving workers: the one implementation of the floor's dynamics.

* ``apply_action``: assign sets the worker's pending route to the batch's route; charge
  (idle AGVs only) starts a charge mission for this epoch; hold leaves the plan as it is
  (an idle worker stays where it is; a charge mission ends).
* ``advance``: moves a worker ``dt`` minutes node by node along the next-hop table,
  picking up the head of its route on arrival, dropping everything on board at the
  drop-off once nothing is left to pick, and for AGVs draining ``battery_drain`` %/min
  except while charging at ``charge_rate`` %/min (capped at 100) after reaching the
  nearest charger on a charge mission.
* Semantics switches (:mod:`app.domain.semantics`) read here: ``pick_all_at_node`` (a
  worker reaching a node picks every order of its route waiting there, not only the head
  of its route) and ``next_edge_at_boundary`` (a worker reaching a node of its path exactly
  at the end of the epoch is already on the next edge: its next start is the node after).
* No hidden moves: a worker moves only as its plan says (an idle worker that holds stays
  where it stands once it reaches the end of the edge it is on). Batteries stay at or
  above zero because the decisions follow the battery rule of
  :mod:`app.domain.feasibility` (hold is not allowed for an idle AGV that could not reach
  a charger after one more epoch; then it is told to charge).
"""

from __future__ import annotations

from dataclasses import dataclass, field

from app.domain.model import EPS, Action, ActionKind, Order, Worker, WorkerKind
from app.domain.warehouse import Warehouse


class InvalidDecision(ValueError):
    """A decision that the worker cannot carry out."""


def apply_action(wh: Warehouse, worker: Worker, action: Action) -> Worker:
    """The worker's plan after ``action`` (no time passes)."""
    if action.kind is ActionKind.ASSIGN:
        if action.batch is None or not action.batch.orders:
            raise InvalidDecision(f"worker {worker.id}: assign without orders")
        return worker.with_(pending=action.batch.route, charging=False)
    if action.kind is ActionKind.CHARGE:
        if worker.kind is not WorkerKind.AGV:
            raise InvalidDecision(f"worker {worker.id}: only AGVs charge")
        if not worker.idle:
            raise InvalidDecision(f"worker {worker.id}: cannot charge while it has orders")
        return worker.with_(charging=True)
    return worker.with_(charging=False) if worker.charging else worker


@dataclass(slots=True)
class StepResult:
    worker: Worker
    picked: list[tuple[Order, float]] = field(default_factory=list)
    delivered: list[tuple[Order, float]] = field(default_factory=list)
    charge_minutes: float = 0.0
    travel_minutes: float = 0.0
    #: the nodes the worker stood on or reached during the step, in order
    visited: list[int] = field(default_factory=list)


def advance(wh: Warehouse, worker: Worker, now: float, dt: float) -> StepResult:
    """Move ``worker`` for ``dt`` minutes from minute ``now`` following its plan."""
    sc = wh.scenario
    em = wh.edge_minutes[worker.kind]
    nh = wh.next_hop_list
    lengths = wh.edge_length
    drop = wh.dropoff
    is_agv = worker.kind is WorkerKind.AGV
    pending = list(worker.pending)
    onboard = list(worker.onboard)
    charging = worker.charging
    node, nxt, rem = worker.node, worker.next_node, worker.to_next
    res = StepResult(worker)
    t = 0.0
    sem = sc.semantics
    pick_all = sem.pick_all_at_node
    arrived_at = -1.0  # when the worker last reached a node by travelling (rule 2)

    def arrive(at: int, time: float) -> None:
        res.visited.append(at)
        if pick_all and any(o.node == at for o in pending):
            here = [o for o in pending if o.node == at]
            pending[:] = [o for o in pending if o.node != at]
            onboard.extend(here)
            res.picked.extend((o, now + time) for o in here)
        while pending and pending[0].node == at:
            o = pending.pop(0)
            onboard.append(o)
            res.picked.append((o, now + time))
        if at == drop and not pending and onboard:
            res.delivered.extend((o, now + time) for o in onboard)
            onboard.clear()

    if rem > EPS:
        if rem > dt + EPS:
            rem -= dt
            t = dt
            res.travel_minutes = dt
        else:
            t = rem
            res.travel_minutes = rem
            node, rem, nxt = nxt, 0.0, -1
            arrived_at = t
            arrive(node, t)
    else:
        rem, nxt = 0.0, -1
        arrive(node, 0.0)

    charge_minutes = 0.0
    while t < dt - EPS:
        if pending:
            target = pending[0].node
        elif onboard:
            target = drop
        elif is_agv:
            if not charging:
                break
            target = wh.charger_for(node)
            if node == target:
                charge_minutes = dt - t
                t = dt
                break
        else:
            break
        if node == target:  # an order picked at the node the worker stands on
            arrive(node, t)
            continue
        step = nh[node][target]
        e = lengths[(node, step)] * em
        if t + e > dt + EPS:
            res.travel_minutes += dt - t
            nxt, rem = step, t + e - dt
            t = dt
            break
        t += e
        res.travel_minutes += e
        node = step
        arrived_at = t
        arrive(node, t)

    if sem.next_edge_at_boundary and rem <= EPS and arrived_at >= dt - EPS:
        # rule 2: reaching a node exactly at the epoch's end, the worker is already on the next
        # edge of its path (it cannot turn round at the next decision)
        goal = pending[0].node if pending else drop if onboard else wh.charger_for(node) if (is_agv and charging) else node
        if goal != node:
            nxt = nh[node][goal]
            rem = lengths[(node, nxt)] * em

    battery = worker.battery
    if is_agv:
        battery = battery - sc.battery_drain * (dt - charge_minutes)
        if charge_minutes > 0:
            battery = min(100.0, battery + sc.charge_rate * charge_minutes)
        battery = max(0.0, battery) if battery > -1e-6 else battery
    res.charge_minutes = charge_minutes
    res.worker = worker.with_(
        node=node,
        next_node=nxt if rem > EPS else -1,
        to_next=rem if rem > EPS else 0.0,
        pending=tuple(pending),
        onboard=tuple(onboard),
        battery=battery,
        charging=charging and not pending and not onboard,
    )
    return res
