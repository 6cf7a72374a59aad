"""Applying decisions and moving workers: the one implementation of the floor's dynamics.

* ``apply_action``: assign sets the worker's pending route to the batch's route; charge
  (idle AGVs only) starts a charge mission for this epoch; hold leaves the plan as it is
  (an idle worker stays where it is; a charge mission ends).
* ``advance``: moves a worker ``dt`` minutes node by node along the next-hop table,
  picking up the head of its route on arrival, dropping everything on board at the
  drop-off nearest to it once nothing is left to pick (any drop-off it reaches then), and for AGVs draining ``battery_drain`` %/min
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

from collections.abc import Callable
from dataclasses import dataclass, field

import numpy as np

from app.domain.model import EPS, Action, ActionKind, Order, Worker, WorkerKind
from app.domain.warehouse import Warehouse


class InvalidDecision(ValueError):
    """A decision that the worker cannot carry out."""


def pick_order(wh: Warehouse, worker: Worker) -> tuple[Order, ...]:
    """The worker's pending orders in the order it picks them when it follows its plan.

    Under ``pick_all_at_node`` a worker picks every order of its route waiting at a node it
    passes, so a stop listed later can be picked on the way to an earlier one; the answer
    lists the stops in the order they are picked (a WMS that visits them in the listed order
    does what the plan says). The pick order's walk can pass other stops again, so this is
    repeated until the listed order is the pick order (at most once per stop); without the
    switch the listed order is the pick order. The times of the picks and of the drop-off are
    the same for both orders (every pick is on a shortest path).
    """
    route = worker.pending
    if len(route) < 2 or not wh.scenario.semantics.pick_all_at_node:
        return route
    for _ in range(len(route)):
        w = walk(wh, worker.kind, worker.node, worker.next_node, worker.to_next, [o.node for o in route],
                 bool(worker.onboard), False, worker.battery, float("inf"))
        picked = tuple(route[i] for i, _ in w.picked) + tuple(route[i] for i in w.left)
        if picked == route:
            break
        route = picked
    return route


def apply_action(wh: Warehouse, worker: Worker, action: Action) -> Worker:
    """The worker's plan after ``action`` (no time passes); the route is kept in pick order (:func:`pick_order`)."""
    if action.kind is ActionKind.ASSIGN:
        if action.batch is None or not action.batch.orders:
            raise InvalidDecision(f"worker {worker.id}: assign without orders")
        planned = worker.with_(pending=action.batch.route, charging=False)
        return planned.with_(pending=pick_order(wh, planned))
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


@dataclass(slots=True)
class Walk:
    """Where a worker's plan takes it in one step, in terms of route positions (see :func:`walk`).

    ``picked`` lists ``(position in the route, minute within the step)`` in picking order;
    ``delivered_at`` is the minute within the step at which everything on board (the
    orders carried at the start, then the picked ones in picking order) was dropped off,
    or None; ``left`` the positions still to pick, in route order.
    """

    node: int
    next_node: int
    to_next: float
    battery: float
    charging: bool
    picked: list[tuple[int, float]]
    left: list[int]
    delivered_at: float | None
    charge_minutes: float
    travel_minutes: float
    visited: list[int]


def walk(
    wh: Warehouse,
    kind: WorkerKind,
    node: int,
    next_node: int,
    to_next: float,
    route_nodes: list[int],
    carrying: bool,
    charging: bool,
    battery: float,
    dt: float,
    edge_factor: Callable[[int, int], float] | None = None,
) -> Walk:
    """Move a worker for ``dt`` minutes along a route given by its pick-up nodes (the movement rules).

    ``edge_factor(a, b)``, when given, scales the minutes of each edge ``a -> b`` the worker
    enters during the step (a floor slower or faster than nominal; called once per edge entered);
    the plan and the service's predictions use the nominal minutes (None).

    Only the nodes of the route matter to the movement, never which orders wait there, so
    this works on route positions: :func:`advance` maps them back to orders, and the
    NeurADP features share one walk between candidate routes over the same nodes.
    ``carrying``: whether the worker has orders on board at the start.
    """
    sc = wh.scenario
    em = wh.edge_minutes[kind]
    nh = wh.next_hop_list
    lengths = wh.edge_length
    is_drop = wh.is_dropoff
    drop_of = wh.dropoff_of
    is_agv = kind is WorkerKind.AGV
    pos = list(range(len(route_nodes)))  # positions still to pick, in route order
    pnodes = list(route_nodes)  # their nodes
    onboard = carrying
    nxt, rem = next_node, to_next
    picked: list[tuple[int, float]] = []
    visited: list[int] = []
    delivered_at: float | None = None
    travel = 0.0
    t = 0.0
    sem = sc.semantics
    pick_all = sem.pick_all_at_node
    arrived_at = -1.0  # when the worker last reached a node by travelling (rule 2)

    def arrive(at: int, time: float) -> None:
        nonlocal onboard, delivered_at
        visited.append(at)
        if pick_all and at in pnodes:
            keep = [i for i, n in enumerate(pnodes) if n != at]
            picked.extend((pos[i], time) for i, n in enumerate(pnodes) if n == at)
            pos[:] = [pos[i] for i in keep]
            pnodes[:] = [pnodes[i] for i in keep]
            onboard = True
        while pnodes and pnodes[0] == at:
            pnodes.pop(0)
            picked.append((pos.pop(0), time))
            onboard = True
        if is_drop[at] and not pnodes and onboard:
            delivered_at = time
            onboard = False

    if rem > EPS:
        if rem > dt + EPS:
            rem -= dt
            t = dt
            travel = dt
        else:
            t = rem
            travel = rem
            node, rem, nxt = nxt, 0.0, -1
            arrived_at = t
            arrive(node, t)
    else:
        rem, nxt = 0.0, -1
        arrive(node, 0.0)

    charge_minutes = 0.0
    while t < dt - EPS:
        if pnodes:
            target = pnodes[0]
        elif onboard:
            target = drop_of[node]  # the nearest drop-off (the one the route was planned to)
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
        if edge_factor is not None:
            e *= edge_factor(node, step)
        if t + e > dt + EPS:
            travel += dt - t
            nxt, rem = step, t + e - dt
            t = dt
            break
        t += e
        travel += e
        node = step
        arrived_at = t
        if node == target or is_drop[node] or (pick_all and node in pnodes):
            arrive(node, t)
        else:  # a node on the way where nothing happens (what arrive would do there)
            visited.append(node)

    if sem.next_edge_at_boundary and rem <= EPS and arrived_at >= dt - EPS:
        # rule 2: reaching a node exactly at the epoch's end, the worker is already on the next
        # edge of its path (it cannot turn round at the next decision)
        goal = pnodes[0] if pnodes else drop_of[node] if onboard else wh.charger_for(node) if (is_agv and charging) else node
        if goal != node:
            nxt = nh[node][goal]
            rem = lengths[(node, nxt)] * em

    if is_agv:
        battery = battery - sc.battery_drain * (dt - charge_minutes)
        if charge_minutes > 0:
            battery = min(100.0, battery + sc.charge_rate * charge_minutes)
        battery = max(0.0, battery) if battery > -1e-6 else battery
    return Walk(
        node=node,
        next_node=nxt if rem > EPS else -1,
        to_next=rem if rem > EPS else 0.0,
        battery=battery,
        charging=charging and not pnodes and not onboard,
        picked=picked,
        left=pos,
        delivered_at=delivered_at,
        charge_minutes=charge_minutes,
        travel_minutes=travel,
        visited=visited,
    )


@dataclass(slots=True)
class Walks:
    """Where many workers' plans take them in one step, one row per worker (see :func:`walk_routes`).

    Per row, as :class:`Walk`: ``node``, ``next_node`` (-1 when standing), ``to_next``,
    ``battery``, ``charging``, ``charge_minutes``, ``travel_minutes``; ``delivered_at`` (NaN:
    no drop-off in the step); per route slot (row, slot): ``picked`` and ``pick_minute`` (NaN
    where not picked). The slots still to pick are the route's slots not picked; the picking
    order is by (minute, slot).
    """

    node: np.ndarray
    next_node: np.ndarray
    to_next: np.ndarray
    battery: np.ndarray
    charging: np.ndarray
    picked: np.ndarray
    pick_minute: np.ndarray
    delivered_at: np.ndarray
    charge_minutes: np.ndarray
    travel_minutes: np.ndarray


def walk_routes(
    wh: Warehouse,
    is_agv: np.ndarray,
    node: np.ndarray,
    next_node: np.ndarray,
    to_next: np.ndarray,
    routes: np.ndarray,
    carrying: np.ndarray,
    charging: np.ndarray,
    battery: np.ndarray,
    dt: float,
) -> Walks:
    """:func:`walk` for many rows at once with numpy: row r is ``walk(wh, kind, node[r], ...)``.

    Row r: a worker (an AGV when ``is_agv[r]``) at ``node[r]``, on the edge to ``next_node[r]``
    with ``to_next[r]`` minutes left when that is > 0, following the route ``routes[r]``
    (pick-up nodes, -1 padded at the end; it may be empty), with orders on board when
    ``carrying[r]``, on a charge mission when ``charging[r]``. The rules are :func:`walk`'s,
    applied to every row in lock-step, one edge per iteration (the same sums in the same
    order, so every minute is bit-identical): pick-ups on arrival (every order of the route
    waiting at the node under ``pick_all_at_node``, else the head of the route), the drop-off
    nearest to where the worker stands once nothing is left to pick (any drop-off reached
    then), an AGV on a charge mission heads for its nearest charger and charges there,
    ``next_edge_at_boundary``, the AGVs' drain. Tested against :func:`walk` row by row
    (tests/domain/test_walk_routes.py).
    """
    sc = wh.scenario
    sem = sc.semantics
    m = routes.shape[0]
    is_agv = np.asarray(is_agv, dtype=bool)
    em = np.where(is_agv, float(wh.edge_minutes[WorkerKind.AGV]), float(wh.edge_minutes[WorkerKind.HUMAN]))
    nh = wh.layout.next_hop
    hop = wh.layout.hop_length
    is_drop = wh.dropoff_mask
    drop_of = wh.layout.nearest_dropoff
    charger_of = wh.layout.nearest_charger
    pick_all = sem.pick_all_at_node
    rows = np.arange(m)
    rnode = np.where(routes >= 0, routes, -1)
    left = routes >= 0  # slots still to pick
    pick_minute = np.full(routes.shape, np.nan)
    onboard = np.array(carrying, dtype=bool)
    charging = np.array(charging, dtype=bool)
    to_charger = charging & is_agv  # rows that head for a charger once nothing is left to do
    delivered_at = np.full(m, np.nan)
    charge_minutes = np.zeros(m)
    node = np.array(node, dtype=np.int64)
    nxt = np.array(next_node, dtype=np.int64)
    rem = np.array(to_next, dtype=np.float64)
    arrived_at = np.full(m, -1.0)  # when the row last reached a node by travelling (rule 2)

    has = left.any(axis=1)  # whether the row has orders left to pick

    def arrive(on: np.ndarray) -> None:
        """Rows where ``on`` stand on ``node`` at minute ``t``: pick-ups, then the drop-off."""
        nonlocal left, onboard, has
        at = (rnode == np.where(on, node, -2)[:, None]) & left
        # pick-all: every slot waiting at the node; else the head of the route and the slots right after it there
        pick = at if pick_all else np.logical_and.accumulate(at | ~left, axis=1) & left
        got = pick.any(axis=1)
        if got.any():
            np.copyto(pick_minute, t[:, None], where=pick)
            left = left & ~pick
            onboard = onboard | got
            has = left.any(axis=1)
        drop = on & onboard & ~has & is_drop[node]
        if drop.any():
            np.copyto(delivered_at, t, where=drop)
            onboard = onboard & ~drop

    moving = rem > EPS
    stay = moving & (rem > dt + EPS)  # on the same edge the whole step
    reach = moving & ~stay  # reaches the end of its edge within the step
    t = np.where(stay, dt, np.where(reach, rem, 0.0))
    travel = t.copy()
    rem = np.where(stay, rem - dt, 0.0)
    node = np.where(reach, nxt, node)
    arrived_at = np.where(reach, t, arrived_at)
    nxt = np.where(stay, nxt, -1)
    arrive(~stay)

    lim = dt + EPS
    n_nodes = wh.layout.n
    nh_flat, hop_flat = nh.ravel(), hop.ravel()  # indexed by node * n + target
    act = (t < dt - EPS) & (has | onboard | to_charger)
    while act.any():
        head = rnode[rows, left.argmax(axis=1)]
        target = np.where(has, head, np.where(onboard, drop_of[node], charger_of[node]))
        same = act & (node == target)
        if same.any():
            charge = same & ~has & ~onboard  # only rows on a charge mission: at the charger, it charges
            if charge.any():
                np.copyto(charge_minutes, dt - t, where=charge)
                t = np.where(charge, dt, t)
            arrive(same & ~charge)  # an order picked at the node the worker stands on
        mv = act & ~same
        at_target = node * n_nodes + target
        step = nh_flat.take(at_target)
        e = hop_flat.take(at_target) * em
        te = t + e
        over = mv & (te > lim)
        if over.any():  # the step ends on this edge
            travel = np.where(over, travel + (dt - t), travel)
            nxt = np.where(over, step, nxt)
            rem = np.where(over, te - dt, rem)
            t = np.where(over, dt, t)
            mv = mv & ~over
        t = np.where(mv, te, t)
        travel = np.where(mv, travel + e, travel)
        node = np.where(mv, step, node)
        arrived_at = np.where(mv, te, arrived_at)
        arrive(mv)
        act = act & (t < dt - EPS) & (has | onboard | to_charger)

    if sem.next_edge_at_boundary:
        # rule 2: reaching a node exactly at the step's end, the worker is already on the next edge of its path
        b = (rem <= EPS) & (arrived_at >= dt - EPS)
        if b.any():
            goal = np.where(
                has, rnode[rows, left.argmax(axis=1)],
                np.where(onboard, drop_of[node], np.where(to_charger, charger_of[node], node)),
            )
            b = b & (goal != node)
            nxt = np.where(b, nh[node, goal], nxt)
            rem = np.where(b, hop[node, goal] * em, rem)

    bat = np.array(battery, dtype=np.float64)
    if is_agv.any():
        drained = bat - sc.battery_drain * (dt - charge_minutes)
        drained = np.where(charge_minutes > 0, np.minimum(100.0, drained + sc.charge_rate * charge_minutes), drained)
        drained = np.where(drained > -1e-6, np.maximum(0.0, drained), drained)
        bat = np.where(is_agv, drained, bat)
    standing = rem <= EPS
    return Walks(
        node=node,
        next_node=np.where(standing, -1, nxt),
        to_next=np.where(standing, 0.0, rem),
        battery=bat,
        charging=charging & ~left.any(axis=1) & ~onboard,
        picked=(routes >= 0) & ~left,
        pick_minute=pick_minute,
        delivered_at=delivered_at,
        charge_minutes=charge_minutes,
        travel_minutes=travel,
    )


def advance(
    wh: Warehouse, worker: Worker, now: float, dt: float, edge_factor: Callable[[int, int], float] | None = None
) -> StepResult:
    """Move ``worker`` for ``dt`` minutes from minute ``now`` following its plan (see :func:`walk`).

    A worker that is not available (on a break, offline) stands still: nothing changes."""
    if not worker.available:
        return StepResult(worker.with_(charging=False) if worker.charging else worker)
    pend = worker.pending
    w = walk(
        wh, worker.kind, worker.node, worker.next_node, worker.to_next, [o.node for o in pend],
        bool(worker.onboard), worker.charging, worker.battery, dt, edge_factor,
    )
    picked = [(pend[i], now + t) for i, t in w.picked]
    carried = worker.onboard + tuple(o for o, _ in picked)
    delivered: list[tuple[Order, float]] = []
    if w.delivered_at is not None:
        at = now + w.delivered_at
        delivered = [(o, at) for o in carried]
        carried = ()
    res = StepResult(worker, picked, delivered, w.charge_minutes, w.travel_minutes, w.visited)
    res.worker = worker.with_(
        node=w.node,
        next_node=w.next_node,
        to_next=w.to_next,
        pending=tuple(pend[i] for i in w.left),
        onboard=carried,
        battery=w.battery,
        charging=w.charging,
    )
    return res
