"""Feasible batches: the paper's Algorithms 1-2, vectorised with numpy.

A batch (a set of the epoch's new orders) is feasible for a worker when

* it fits the worker's free capacity (capacity - pending - on board);
* it holds no human-only order if the worker is an AGV;
* some visiting order of *all* pending pick-ups (old and new) followed by the drop-off
  meets every deadline of the orders pending and on board; the route kept is the one
  with the earliest drop-off (ties: the first permutation in lexicographic order of
  ``old pending + new orders``), and since all orders are dropped together this is the
  only permutation that needs the deadline check;
* for an AGV, its battery covers that route plus the trip from the drop-off to the
  nearest charger (``drain * minutes``).

Feasibility is monotone (a superset of a batch is never easier: shortest paths obey the
triangle inequality), so multi-order batches are built only from orders feasible alone.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass
from functools import lru_cache
from itertools import combinations, permutations

import numpy as np

from app.domain.model import Batch, Order, Worker, WorkerKind
from app.domain.warehouse import Warehouse

EPS = 1e-9


@lru_cache(maxsize=4096)
def _combos(n: int, s: int) -> np.ndarray:
    if s > n:
        return np.zeros((0, s), dtype=np.int64)
    return np.array(list(combinations(range(n), s)), dtype=np.int64).reshape(-1, s)


@lru_cache(maxsize=64)
def _perms(length: int) -> np.ndarray:
    return np.array(list(permutations(range(length))), dtype=np.int64).reshape(-1, length)


@dataclass(frozen=True)
class EpochOrders:
    """The orders offered at one epoch, as arrays shared by every worker's enumeration."""

    orders: tuple[Order, ...]
    nodes: np.ndarray
    deadlines: np.ndarray
    human_only: np.ndarray

    @classmethod
    def of(cls, orders: Sequence[Order]) -> EpochOrders:
        return cls(
            tuple(orders),
            np.array([o.node for o in orders], dtype=np.int64),
            np.array([o.deadline for o in orders], dtype=np.float64),
            np.array([o.human_only for o in orders], dtype=bool),
        )

    def __len__(self) -> int:
        return len(self.orders)


@dataclass(frozen=True)
class BatchOptions:
    """All feasible batches of one worker, as arrays (batches are built on demand).

    ``members[j]`` holds indices into the epoch's orders (``-1`` padded), ``sizes[j]`` the
    batch size, ``minutes[j]`` the minutes from now until the drop-off of the resulting
    route, ``routes[j]`` the visiting order as indices into ``old pending + new orders``.
    """

    worker: Worker
    epoch_orders: EpochOrders
    members: np.ndarray
    sizes: np.ndarray
    minutes: np.ndarray
    routes: np.ndarray

    def __len__(self) -> int:
        return int(self.sizes.shape[0])

    def batch(self, j: int) -> Batch:
        s = int(self.sizes[j])
        new = tuple(self.epoch_orders.orders[i] for i in self.members[j, :s])
        pool = self.worker.pending + new
        length = len(self.worker.pending) + s
        route = tuple(pool[i] for i in self.routes[j, :length])
        return Batch(orders=new, route=route, route_minutes=float(self.minutes[j]))

    def order_sets(self) -> list[tuple[int, ...]]:
        return [tuple(int(i) for i in self.members[j, : self.sizes[j]]) for j in range(len(self))]


def _empty(worker: Worker, eo: EpochOrders, width: int) -> BatchOptions:
    w = max(width, 1)
    return BatchOptions(
        worker,
        eo,
        np.zeros((0, w), dtype=np.int64),
        np.zeros(0, dtype=np.int64),
        np.zeros(0, dtype=np.float64),
        np.zeros((0, w + len(worker.pending)), dtype=np.int64),
    )


def enumerate_batches(wh: Warehouse, worker: Worker, eo: EpochOrders, now: float) -> BatchOptions:
    """Every feasible batch of the epoch's orders for ``worker`` at minute ``now``."""
    free = worker.free
    if free <= 0 or len(eo) == 0:
        return _empty(worker, eo, free)
    T = wh.minutes[worker.kind]
    start, offset = worker.start
    drop = wh.dropoff
    sc = wh.scenario
    old = worker.pending
    k = len(old)
    old_nodes = np.array([o.node for o in old], dtype=np.int64)
    dl0 = min((o.deadline for o in old + worker.onboard), default=np.inf)
    is_agv = worker.kind is WorkerKind.AGV
    if is_agv:
        budget = worker.battery / sc.battery_drain - float(wh.to_charger_minutes[WorkerKind.AGV][drop]) if sc.battery_drain > 0 else np.inf
        cand = np.flatnonzero(~eo.human_only)
    else:
        budget = np.inf
        cand = np.arange(len(eo))
    limit_base = dl0 - now  # minutes available, before the new orders' own deadlines

    members_out: list[np.ndarray] = []
    sizes_out: list[np.ndarray] = []
    minutes_out: list[np.ndarray] = []
    routes_out: list[np.ndarray] = []
    width = free
    for s in range(1, free + 1):
        if cand.size < s:
            break
        combos = cand[_combos(int(cand.size), s)]  # (m, s) order indices
        length = k + s
        if k:
            nodes = np.concatenate([np.broadcast_to(old_nodes, (combos.shape[0], k)), eo.nodes[combos]], axis=1)
        else:
            nodes = eo.nodes[combos]
        perms = _perms(length)
        mp = nodes[:, perms]  # (m, P, L)
        cost = T[start, mp[:, :, 0]] + T[mp[:, :, -1], drop]
        if length > 1:
            cost = cost + T[mp[:, :, :-1], mp[:, :, 1:]].sum(axis=2)
        best = np.argmin(cost, axis=1)
        minutes = offset + cost[np.arange(cost.shape[0]), best]
        limit = np.minimum(limit_base, eo.deadlines[combos].min(axis=1) - now)
        ok = minutes <= limit + EPS
        if is_agv:
            ok &= minutes <= budget + EPS
        if not ok.any():
            break  # monotone: no larger batch can be feasible
        idx = np.flatnonzero(ok)
        pad = np.full((idx.size, width), -1, dtype=np.int64)
        pad[:, :s] = combos[idx]
        rpad = np.full((idx.size, width + k), -1, dtype=np.int64)
        rpad[:, :length] = perms[best[idx]]
        members_out.append(pad)
        sizes_out.append(np.full(idx.size, s, dtype=np.int64))
        minutes_out.append(minutes[idx])
        routes_out.append(rpad)
        if s == 1:
            cand = combos[idx, 0]  # only orders feasible alone can join larger batches
    if not sizes_out:
        return _empty(worker, eo, free)
    return BatchOptions(
        worker,
        eo,
        np.concatenate(members_out),
        np.concatenate(sizes_out),
        np.concatenate(minutes_out),
        np.concatenate(routes_out),
    )


def plan_route(wh: Warehouse, worker: Worker, new: Sequence[Order], now: float) -> Batch | None:
    """The best feasible route serving ``new`` on top of the worker's orders, or None.

    The scalar twin of :func:`enumerate_batches`, used to validate a single decision.
    """
    if len(new) > worker.free:
        return None
    if worker.kind is WorkerKind.AGV and any(o.human_only for o in new):
        return None
    ids = [o.id for o in new]
    if len(set(ids)) != len(ids):
        return None
    T = wh.minutes[worker.kind]
    start, offset = worker.start
    drop = wh.dropoff
    pool = worker.pending + tuple(new)
    if not pool:
        return None
    deadline = min(o.deadline for o in pool + worker.onboard)
    best_cost = np.inf
    best_perm: tuple[int, ...] | None = None
    for perm in permutations(range(len(pool))):
        c = T[start, pool[perm[0]].node] + T[pool[perm[-1]].node, drop]
        for a, b in zip(perm, perm[1:], strict=False):
            c += T[pool[a].node, pool[b].node]
        if c < best_cost - EPS:
            best_cost, best_perm = c, perm
    assert best_perm is not None
    minutes = offset + float(best_cost)
    if now + minutes > deadline + EPS:
        return None
    if worker.kind is WorkerKind.AGV:
        need = wh.scenario.battery_drain * (minutes + float(wh.to_charger_minutes[WorkerKind.AGV][drop]))
        if need > worker.battery + EPS:
            return None
    return Batch(orders=tuple(new), route=tuple(pool[i] for i in best_perm), route_minutes=minutes)


def remaining_route_minutes(wh: Warehouse, worker: Worker) -> float:
    """Minutes until the worker's current plan ends at the drop-off (0 when idle)."""
    if worker.idle:
        return 0.0
    T = wh.minutes[worker.kind]
    node, t = worker.start
    for o in worker.pending:
        t += float(T[node, o.node])
        node = o.node
    return t + float(T[node, wh.dropoff])
