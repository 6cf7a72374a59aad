"""Applying decisions and moving workers: the one implementation of the floor's dynamics.

* ``apply_action``: assign sets the worker's pending route to the batch's route; charge
  (idle AGVs only) starts a charge mission for this epoch; hold leaves the plan as it is
  (an idle worker stays where it is; a charge mission ends).
* ``advance``: moves a worker ``dt`` minutes node by node along the next-hop table,
  picking up the head of its route on arrival, dropping everything on board at the
  drop-off nearest to it once nothing is left to pick (any drop-off it reaches then), and
  for AGVs draining ``battery_drain`` %/min except while charging at ``charge_rate`` %/min
  (capped at 100) after reaching the nearest charger on a charge mission.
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
from app.domain.params import Scenario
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
    start = worker.next_node if worker.to_next > EPS else worker.node
    for _ in range(len(route)):
        picked = tuple(route[i] for i in _pick_positions(wh, start, [o.node for o in route]))
        if picked == route:
            break
        route = picked
    return route


def _pick_positions(wh: Warehouse, start: int, nodes: list[int]) -> list[int]:
    """The route positions in the order a worker picks them under ``pick_all_at_node``, walking from
    ``start`` (the node it stands on or reaches first) with no time limit: what :func:`walk` picks then.

    Only the nodes visited matter: at each node reached (``start``, then every node of the next-hop path
    to the first position still to pick) every position waiting there is picked, in route order.
    """
    nh = wh.next_hop_list
    left = list(range(len(nodes)))
    order: list[int] = []
    node = start
    while True:
        if any(nodes[i] == node for i in left):
            order.extend(i for i in left if nodes[i] == node)
            left = [i for i in left if nodes[i] != node]
        if not left:
            return order
        node = nh[node][nodes[left[0]]]


def apply_action(wh: Warehouse, worker: Worker, action: Action) -> Worker:
    """The worker's plan after ``action`` (no time passes); the route is kept in pick order (:func:`pick_order`)."""
    if action.kind is ActionKind.ASSIGN:
        if action.batch is None or not action.batch.orders:
            raise InvalidDecision(f"worker {worker.id}: assign without orders")
        planned = worker.with_(pending=action.batch.route, charging=False)
        route = pick_order(wh, planned)
        return planned if route is planned.pending else planned.with_(pending=route)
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
    trip = _Trip(wh, kind, node, next_node, to_next, route_nodes, carrying)
    trip.start(dt)
    trip.move(dt, charging, edge_factor)
    if sc.semantics.next_edge_at_boundary:
        trip.boundary_edge(dt, charging)
    if trip.is_agv:
        battery = _battery_after(sc, battery, dt, trip.charge_minutes)
    rem = trip.rem
    return Walk(
        node=trip.node,
        next_node=trip.nxt if rem > EPS else -1,
        to_next=rem if rem > EPS else 0.0,
        battery=battery,
        charging=charging and not trip.pnodes and not trip.onboard,
        picked=trip.picked,
        left=trip.pos,
        delivered_at=trip.delivered_at,
        charge_minutes=trip.charge_minutes,
        travel_minutes=trip.travel,
        visited=trip.visited,
    )


class _Trip:
    """One worker's step in progress (:func:`walk`): where it is, the minute ``t``, what is left to pick.

    ``pos``/``pnodes``: the route positions still to pick and their nodes, in route order;
    ``arrived_at``: when the worker last reached a node by travelling (rule 2, -1: not in this step).
    """

    __slots__ = (
        "wh",
        "em",
        "is_agv",
        "pick_all",
        "is_drop",
        "node",
        "nxt",
        "rem",
        "t",
        "travel",
        "arrived_at",
        "charge_minutes",
        "pos",
        "pnodes",
        "onboard",
        "picked",
        "visited",
        "delivered_at",
    )

    def __init__(
        self,
        wh: Warehouse,
        kind: WorkerKind,
        node: int,
        next_node: int,
        to_next: float,
        route_nodes: list[int],
        carrying: bool,
    ) -> None:
        self.wh = wh
        self.em = wh.edge_minutes[kind]
        self.is_agv = kind is WorkerKind.AGV
        self.pick_all = wh.scenario.semantics.pick_all_at_node
        self.is_drop = wh.is_dropoff
        self.node, self.nxt, self.rem = node, next_node, to_next
        self.t = 0.0
        self.travel = 0.0
        self.arrived_at = -1.0
        self.charge_minutes = 0.0
        self.pos = list(range(len(route_nodes)))
        self.pnodes = list(route_nodes)
        self.onboard = carrying
        self.picked: list[tuple[int, float]] = []
        self.visited: list[int] = []
        self.delivered_at: float | None = None

    def arrive(self, at: int, time: float) -> None:
        """The worker reaches ``at`` at minute ``time``: its pick-ups there, then the drop-off."""
        pos, pnodes = self.pos, self.pnodes
        self.visited.append(at)
        if self.pick_all and at in pnodes:
            keep = [i for i, n in enumerate(pnodes) if n != at]
            self.picked.extend((pos[i], time) for i, n in enumerate(pnodes) if n == at)
            pos[:] = [pos[i] for i in keep]
            pnodes[:] = [pnodes[i] for i in keep]
            self.onboard = True
        while pnodes and pnodes[0] == at:
            pnodes.pop(0)
            self.picked.append((pos.pop(0), time))
            self.onboard = True
        if self.is_drop[at] and not pnodes and self.onboard:
            self.delivered_at = time
            self.onboard = False

    def start(self, dt: float) -> None:
        """The edge the worker is on at the start: it stays on it the whole step, or reaches its end."""
        rem = self.rem
        if rem > EPS:
            if rem > dt + EPS:
                self.rem = rem - dt
                self.t = dt
                self.travel = dt
            else:
                self.t = rem
                self.travel = rem
                self.node, self.rem, self.nxt = self.nxt, 0.0, -1
                self.arrived_at = rem
                self.arrive(self.node, rem)
        else:
            self.rem, self.nxt = 0.0, -1
            self.arrive(self.node, 0.0)

    def move(self, dt: float, charging: bool, edge_factor: Callable[[int, int], float] | None) -> None:
        """Follow the plan node by node until the step ends or nothing is left to do."""
        wh = self.wh
        em, nh, lengths, is_drop, drop_of = self.em, wh.next_hop_list, wh.edge_length, self.is_drop, wh.dropoff_of
        is_agv, pick_all, pnodes, visited, arrive = self.is_agv, self.pick_all, self.pnodes, self.visited, self.arrive
        node, t, travel, arrived_at = self.node, self.t, self.travel, self.arrived_at
        while t < dt - EPS:
            if pnodes:
                target = pnodes[0]
            elif self.onboard:
                target = drop_of[node]  # the nearest drop-off (the one the route was planned to)
            elif is_agv:
                if not charging:
                    break
                target = wh.charger_for(node)
                if node == target:
                    self.charge_minutes = dt - t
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
                self.nxt, self.rem = step, t + e - dt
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
        self.node, self.t, self.travel, self.arrived_at = node, t, travel, arrived_at

    def boundary_edge(self, dt: float, charging: bool) -> None:
        """Rule 2 (``next_edge_at_boundary``): reaching a node exactly at the epoch's end, the worker is
        already on the next edge of its path (it cannot turn round at the next decision)."""
        if self.rem > EPS or self.arrived_at < dt - EPS:
            return
        wh, node, pnodes = self.wh, self.node, self.pnodes
        if pnodes:
            goal = pnodes[0]
        elif self.onboard:
            goal = wh.dropoff_of[node]
        else:
            goal = wh.charger_for(node) if (self.is_agv and charging) else node
        if goal != node:
            self.nxt = wh.next_hop_list[node][goal]
            self.rem = wh.edge_length[(node, self.nxt)] * self.em


def _battery_after(sc: Scenario, battery: float, dt: float, charge_minutes: float) -> float:
    """An AGV's battery after a step of ``dt`` minutes with ``charge_minutes`` of them at a charger."""
    battery = battery - sc.battery_drain * (dt - charge_minutes)
    if charge_minutes > 0:
        battery = min(100.0, battery + sc.charge_rate * charge_minutes)
    return max(0.0, battery) if battery > -1e-6 else battery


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
    trips = _Trips(wh, is_agv, node, next_node, to_next, routes, carrying, charging)
    trips.start(dt)
    trips.move(dt)
    if wh.scenario.semantics.next_edge_at_boundary:
        trips.boundary_edge(dt)
    bat = np.array(battery, dtype=np.float64)
    if trips.is_agv.any():
        bat = np.where(trips.is_agv, _batteries_after(wh.scenario, bat, dt, trips.charge_minutes), bat)
    standing = trips.rem <= EPS
    return Walks(
        node=trips.node,
        next_node=np.where(standing, -1, trips.nxt),
        to_next=np.where(standing, 0.0, trips.rem),
        battery=bat,
        charging=trips.charging & ~trips.left.any(axis=1) & ~trips.onboard,
        picked=(routes >= 0) & ~trips.left,
        pick_minute=trips.pick_minute,
        delivered_at=trips.delivered_at,
        charge_minutes=trips.charge_minutes,
        travel_minutes=trips.travel,
    )


class _Trips:
    """Many rows' steps in progress (:func:`walk_routes`), one row per worker, as :class:`_Trip` row by row.

    ``left[r, s]``: route slot s of row r is still to pick; ``has[r]``: row r has a slot left;
    ``to_charger[r]``: row r heads for a charger once nothing is left to do.
    """

    def __init__(
        self,
        wh: Warehouse,
        is_agv: np.ndarray,
        node: np.ndarray,
        next_node: np.ndarray,
        to_next: np.ndarray,
        routes: np.ndarray,
        carrying: np.ndarray,
        charging: np.ndarray,
    ) -> None:
        self.wh = wh
        self.is_agv = is_agv = np.asarray(is_agv, dtype=bool)
        self.em = np.where(is_agv, float(wh.edge_minutes[WorkerKind.AGV]), float(wh.edge_minutes[WorkerKind.HUMAN]))
        self.is_drop = wh.dropoff_mask
        self.pick_all = wh.scenario.semantics.pick_all_at_node
        self.rows = np.arange(routes.shape[0])
        self.rnode = np.where(routes >= 0, routes, -1)
        self.left = routes >= 0
        self.pick_minute = np.full(routes.shape, np.nan)
        self.onboard = np.array(carrying, dtype=bool)
        self.charging = np.array(charging, dtype=bool)
        self.to_charger = self.charging & is_agv
        self.delivered_at = np.full(routes.shape[0], np.nan)
        self.charge_minutes = np.zeros(routes.shape[0])
        self.node = np.array(node, dtype=np.int64)
        self.nxt = np.array(next_node, dtype=np.int64)
        self.rem = np.array(to_next, dtype=np.float64)
        self.arrived_at = np.full(routes.shape[0], -1.0)
        self.has = self.left.any(axis=1)
        self.t = np.zeros(routes.shape[0])
        self.travel = np.zeros(routes.shape[0])

    def arrive(self, on: np.ndarray, node: np.ndarray, t: np.ndarray) -> None:
        """Rows where ``on`` stand on ``node`` at minute ``t``: pick-ups, then the drop-off."""
        left = self.left
        at = (self.rnode == np.where(on, node, -2)[:, None]) & left
        # pick-all: every slot waiting at the node; else the head of the route and the slots right after it there
        pick = at if self.pick_all else np.logical_and.accumulate(at | ~left, axis=1) & left
        got = pick.any(axis=1)
        if got.any():
            np.copyto(self.pick_minute, t[:, None], where=pick)
            self.left = left & ~pick
            self.onboard = self.onboard | got
            self.has = self.left.any(axis=1)
        drop = on & self.onboard & ~self.has & self.is_drop[node]
        if drop.any():
            np.copyto(self.delivered_at, t, where=drop)
            self.onboard = self.onboard & ~drop

    def start(self, dt: float) -> None:
        """The edge each row is on at the start: it stays on it the whole step, or reaches its end."""
        rem = self.rem
        moving = rem > EPS
        stay = moving & (rem > dt + EPS)  # on the same edge the whole step
        reach = moving & ~stay  # reaches the end of its edge within the step
        self.t = t = np.where(stay, dt, np.where(reach, rem, 0.0))
        self.travel = t.copy()
        self.rem = np.where(stay, rem - dt, 0.0)
        self.node = np.where(reach, self.nxt, self.node)
        self.arrived_at = np.where(reach, t, self.arrived_at)
        self.nxt = np.where(stay, self.nxt, -1)
        self.arrive(~stay, self.node, t)

    def move(self, dt: float) -> None:
        """Follow the plans in lock-step, one edge per iteration, until every row's step ends."""
        layout = self.wh.layout
        drop_of, charger_of, n_nodes = layout.nearest_dropoff, layout.nearest_charger, layout.n
        nh_flat, hop_flat = layout.next_hop.ravel(), layout.hop_length.ravel()  # indexed by node * n + target
        rows, em, to_charger, charge_minutes = self.rows, self.em, self.to_charger, self.charge_minutes
        node, nxt, rem, t, travel, arrived_at = self.node, self.nxt, self.rem, self.t, self.travel, self.arrived_at
        lim = dt + EPS
        act = (t < dt - EPS) & (self.has | self.onboard | to_charger)
        while act.any():
            head = self.rnode[rows, self.left.argmax(axis=1)]
            target = np.where(self.has, head, np.where(self.onboard, drop_of[node], charger_of[node]))
            same = act & (node == target)
            if same.any():
                charge = same & ~self.has & ~self.onboard  # only rows on a charge mission: at the charger, it charges
                if charge.any():
                    np.copyto(charge_minutes, dt - t, where=charge)
                    t = np.where(charge, dt, t)
                self.arrive(same & ~charge, node, t)  # an order picked at the node the worker stands on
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
            self.arrive(mv, node, t)
            act = act & (t < dt - EPS) & (self.has | self.onboard | to_charger)
        self.node, self.nxt, self.rem, self.t, self.travel, self.arrived_at = node, nxt, rem, t, travel, arrived_at

    def boundary_edge(self, dt: float) -> None:
        """Rule 2 (``next_edge_at_boundary``): reaching a node exactly at the step's end, the worker is
        already on the next edge of its path."""
        b = (self.rem <= EPS) & (self.arrived_at >= dt - EPS)
        if not b.any():
            return
        layout, node = self.wh.layout, self.node
        goal = np.where(
            self.has,
            self.rnode[self.rows, self.left.argmax(axis=1)],
            np.where(
                self.onboard,
                layout.nearest_dropoff[node],
                np.where(self.to_charger, layout.nearest_charger[node], node),
            ),
        )
        b = b & (goal != node)
        self.nxt = np.where(b, layout.next_hop[node, goal], self.nxt)
        self.rem = np.where(b, layout.hop_length[node, goal] * self.em, self.rem)


def _batteries_after(sc: Scenario, battery: np.ndarray, dt: float, charge_minutes: np.ndarray) -> np.ndarray:
    """:func:`_battery_after` for many AGVs at once."""
    drained = battery - sc.battery_drain * (dt - charge_minutes)
    drained = np.where(charge_minutes > 0, np.minimum(100.0, drained + sc.charge_rate * charge_minutes), drained)
    return np.where(drained > -1e-6, np.maximum(0.0, drained), drained)


def advance(
    wh: Warehouse, worker: Worker, now: float, dt: float, edge_factor: Callable[[int, int], float] | None = None
) -> StepResult:
    """Move ``worker`` for ``dt`` minutes from minute ``now`` following its plan (see :func:`walk`).

    A worker that is not available (on a break, offline) stands still: nothing changes."""
    if not worker.available:
        return StepResult(worker.with_(charging=False) if worker.charging else worker)
    pend = worker.pending
    if not pend and not worker.onboard and not worker.charging and worker.to_next <= EPS:
        # standing idle: what walk gives (no edge entered, nothing picked or dropped), an AGV drains
        sc = wh.scenario
        battery = _battery_after(sc, worker.battery, dt, 0.0) if worker.kind is WorkerKind.AGV else worker.battery
        res = StepResult(worker, [], [], 0.0, 0.0, [worker.node])
        res.worker = worker.with_(
            node=worker.node, next_node=-1, to_next=0.0, pending=(), onboard=(), battery=battery, charging=False
        )
        return res
    w = walk(
        wh,
        worker.kind,
        worker.node,
        worker.next_node,
        worker.to_next,
        [o.node for o in pend],
        bool(worker.onboard),
        worker.charging,
        worker.battery,
        dt,
        edge_factor,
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
