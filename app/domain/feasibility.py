"""Feasible batches (the paper's Algorithms 1-2, vectorised with numpy) and the battery rule.

A batch (a set of the epoch's new orders) is feasible for a worker when

* it fits the worker's free capacity (capacity - pending - on board);
* it holds no human-only order if the worker is an AGV;
* some visiting order of *all* pending pick-ups (old and new) followed by the drop-off
  meets every deadline of the orders pending and on board; the route kept is the one
  with the earliest drop-off (ties: the first permutation in lexicographic order of
  ``old pending + new orders``), and since all orders are dropped together this is the
  only permutation that needs the deadline check;
* for an AGV, the battery rule below holds for the resulting route.

Feasibility is monotone (a superset of a batch is never easier: shortest paths obey the
triangle inequality), so multi-order batches are built only from orders feasible alone.

Semantics switches read here (:mod:`app.domain.semantics`): ``battery_rule`` (the wait
term below; off: route + trip to the charger only), ``charge_at_charger`` (no hold for an
idle AGV standing on a charger), ``dropoff_before_day_end`` (every drop-off before the
horizon + 1 minute) and ``node_set_route_tie`` (the authors' tie between equal-time routes).

The battery rule (the authors' rule, decided at decision time; ``d`` = drain %/min,
``Δ`` = epoch minutes, ``c(n)`` = AGV minutes from node ``n`` to its nearest charger,
``(s, o)`` = the worker's start: the node it stands on, or the node at the end of the edge
it is on and the minutes left on that edge — it cannot turn round):

* **batch**: an AGV may take a batch whose route ends at the drop-off ``m`` minutes from
  now only if ``battery >= d * (m + w(m) + c(dropoff))``, where ``w(m)`` is the wait at
  the drop-off until the first decision epoch at or after it (``ceil(m / Δ) * Δ - m``):
  idle AGVs drain too, and the next decision can only send it to a charger then;
* **hold**: an idle AGV may hold (stay where it will stand) only if, after one more epoch,
  it can still reach a charger: ``battery - d * Δ >= d * (max(0, o - Δ) + c(s))``;
* **charge**: always allowed for an idle AGV (it heads to its nearest charger along the
  next-hop table and charges there for the rest of the epoch); when hold is not allowed it
  is the only idle action besides a feasible batch.

Why following the answers keeps every battery >= 0 (induction over decision epochs).
Invariant at a decision epoch, for every AGV: (I) idle: ``battery >= d * (o + c(s))``
(it can reach a charger); (B) busy, with ``m`` minutes left to the drop-off:
``battery >= d * (m + w(m) + c(dropoff))``. The starting fleet satisfies (I) when no AGV
starts unable to reach a charger (checked by :func:`battery_short`). Step: during one
epoch the battery falls by at most ``d * Δ`` (less while charging; charging never lowers
it), and an AGV moves only as its action says:

* busy + hold (continue the route): after ``Δ`` minutes either the drop-off is still
  ahead, ``m' = m - Δ`` and ``w(m') = w(m)``, so (B) holds with ``battery - dΔ``; or it
  dropped off within the epoch, ``m + w(m) = Δ`` exactly, and it stands idle at the
  drop-off with ``battery - dΔ >= d * c(dropoff)``: (I).  During the epoch the battery
  never dips below the part of the bound still ahead, so it stays >= 0 throughout;
* assign (idle or busy): the new route satisfies (B) by the batch rule; then as above;
* idle + hold: allowed only when the hold inequality holds, which is (I) at the next
  epoch (it then stands on ``s``, or ``o - Δ`` short of it);
* idle + charge: it travels ``o + c(s)`` minutes to the charger, draining exactly what (I)
  reserved; if it arrives it charges (the battery only rises) and stands on a charger
  (``c = 0``); if not, each minute travelled lowers both sides of (I) by ``d``: (I) holds
  at the next epoch, and the next decision may charge again (a charge mission still
  travelling). Mid-edge starts are covered by ``o``.

**The reserve** (``battery_reserve``, % of battery, ``r``): the batch and hold rules ask for
``r`` more than above (``battery >= d * (m + w(m) + c(dropoff)) + r``, ``battery - d * Δ >= d *
(...) + r``); charge is still always allowed. The invariants then hold with ``r`` to spare at
every epoch on a nominal floor, and a floor up to ``r / d`` minutes slower than the plan between
two decisions still keeps every battery >= 0. :func:`battery_short` checks the rule without it.

So at every epoch some action is allowed (charge, when hold is not) and no battery falls
below 0 while the decisions are followed. A battery *reported* below the plan (telemetry)
can break the invariant; :func:`battery_short` detects it. The answer stays well defined
and is flagged: an idle AGV that cannot reach a charger is sent to charge (the shortest way
to one), a busy one keeps its route (it can take no new order: every batch fails the rule)
and is sent to charge after the drop-off by the same rule.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass
from functools import lru_cache
from itertools import combinations, permutations

import numpy as np

from app.domain.model import EPS, Batch, Order, Worker, WorkerKind
from app.domain.warehouse import Warehouse


def _wait(minutes: np.ndarray | float, dt: float) -> np.ndarray | float:
    """Minutes from a drop-off ``minutes`` from now until the first decision epoch at or after it."""
    return np.ceil(np.asarray(minutes) / dt - 1e-9) * dt - minutes


def batch_battery_need(wh: Warehouse, minutes: float, last: int | None = None) -> float:
    """Battery (%) an AGV needs to take a route that drops off ``minutes`` from now.

    The route, the wait at the drop-off until the next decision epoch, and the trip from
    the drop-off to its nearest charger (the battery rule, module docstring). ``last``: the
    route's last pick-up node (its drop-off is the one nearest to it; default: the first
    drop-off, the only one on most layouts).
    """
    sc = wh.scenario
    wait = float(_wait(minutes, sc.epoch_minutes)) if sc.semantics.battery_rule else 0.0
    after = wh.drop_to_charger_minutes[last] if last is not None else wh.to_charger_minutes[WorkerKind.AGV][wh.dropoff]
    return sc.battery_drain * (minutes + max(0.0, wait) + float(after))


def reach_charger_need(wh: Warehouse, worker: Worker) -> float:
    """Battery (%) an AGV needs now to reach its nearest charger (finishing the edge it is on)."""
    start, offset = worker.start
    return wh.scenario.battery_drain * (offset + float(wh.to_charger_minutes[WorkerKind.AGV][start]))


def hold_allowed(wh: Warehouse, worker: Worker) -> bool:
    """Whether ``worker`` may hold this epoch.

    Always for humans and for busy workers (holding = continuing the route). An idle AGV
    may hold only if, after one more epoch standing where it will stand, it can still
    reach its nearest charger (the battery rule, module docstring), and, with the
    semantics switch ``charge_at_charger``, not while it stands on a charger (it charges).
    """
    if worker.kind is not WorkerKind.AGV or not worker.idle or not worker.available:
        return True  # a worker that is not available stands still: hold is its only action
    sc = wh.scenario
    start, offset = worker.start
    if sc.semantics.charge_at_charger and offset <= EPS and wh.layout.to_charger[start] == 0:
        return False  # semantics rule 1: an idle AGV standing at a charger charges
    dt = sc.epoch_minutes
    after = max(0.0, offset - dt) + float(wh.to_charger_minutes[WorkerKind.AGV][start])
    return worker.battery - sc.battery_drain * dt >= sc.battery_drain * after + sc.battery_reserve - EPS


def battery_short(wh: Warehouse, worker: Worker) -> bool:
    """Whether an AGV's battery is below what the battery rule guarantees (only a report can cause it).

    Idle: it cannot reach a charger any more; busy: its battery does not cover the rest of
    its route, the wait for the next decision epoch and the trip to a charger.
    """
    if worker.kind is not WorkerKind.AGV:
        return False
    if worker.idle:
        return worker.battery < reach_charger_need(wh, worker) - EPS
    last = worker.pending[-1].node if worker.pending else worker.start[0]
    return worker.battery < batch_battery_need(wh, remaining_route_minutes(wh, worker), last) - EPS


def day_end_limit(wh: Warehouse) -> float:
    """The minute before which every drop-off must happen (semantics rule 3), inf when the rule is off."""
    sc = wh.scenario
    return sc.horizon_minutes + sc.semantics.day_end if sc.semantics.dropoff_before_day_end else np.inf


def node_set_route(T: np.ndarray, start: int, nodes: Sequence[int], to_drop: np.ndarray) -> tuple[list[int], float]:
    """Semantics rule 7: the route over ``nodes`` as the authors' code picks it, and its minutes from ``start``.

    ``to_drop[n]``: minutes from node ``n`` to the drop-off nearest to it (where the route ends).

    The first permutation of the *set* of pick-up nodes (Python's set order, the set built in
    the order of ``nodes``) with the strictly earliest drop-off; the orders at one node are
    visited together, in their order in ``nodes``. Returns indices into ``nodes``.
    """
    uniq = list(set(nodes))
    best = np.inf
    best_seq: tuple[int, ...] = ()
    for seq in permutations(uniq):
        c = float(T[start, seq[0]]) + float(to_drop[seq[-1]])
        for a, b in zip(seq, seq[1:], strict=False):
            c += float(T[a, b])
        if c < best - EPS:
            best, best_seq = c, seq
    return [i for n in best_seq for i, m in enumerate(nodes) if m == n], best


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
    return BatchOptions(worker, eo, *_no_batches(max(width, 1), len(worker.pending)))


@lru_cache(maxsize=64)
def _no_batches(width: int, pending: int) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    """The arrays of no batch (members, sizes, minutes, routes): empty, read-only, shared."""
    arrays = (
        np.zeros((0, width), dtype=np.int64),
        np.zeros(0, dtype=np.int64),
        np.zeros(0, dtype=np.float64),
        np.zeros((0, width + pending), dtype=np.int64),
    )
    for a in arrays:
        a.flags.writeable = False
    return arrays


def enumerate_batches(
    wh: Warehouse,
    worker: Worker,
    eo: EpochOrders,
    now: float,
    *,
    only: np.ndarray | None = None,
    max_size: int | None = None,
) -> BatchOptions:
    """Every feasible batch of the epoch's orders for ``worker`` at minute ``now``: :func:`enumerate_fleet` of
    that one worker.

    Scale pruning (None: exact): ``only`` limits the batches to those order indices (see
    :func:`allot_orders`), ``max_size`` the batch size.
    """
    return enumerate_fleet(wh, [worker], eo, now, only=None if only is None else [only], max_size=max_size)[0]


#: a size's candidate batches of workers of both kinds are routed per kind above this many (each kind's
#: own tables are faster to read than both kinds' for large arrays; below it, one pass costs less)
SPLIT_ROWS = 1000


@dataclass
class _Seeker:
    """One worker's batches being enumerated by :func:`enumerate_fleet` (the state of
    :func:`enumerate_batches`' loop over sizes): ``cand`` the orders that may still join a batch,
    ``kind`` 0 for a human, 1 for an AGV, ``budget0`` an AGV's battery minutes (reserve kept; inf: no
    battery limit), ``found[s - 1]``
    its feasible batches of size s (order indices, minutes to the drop-off, routes)."""

    worker: Worker
    kind: int
    free: int
    old_nodes: np.ndarray
    start: int
    offset: float
    limit_base: float
    budget0: float
    cand: np.ndarray
    found: list[tuple[np.ndarray, np.ndarray, np.ndarray]]


def enumerate_fleet(
    wh: Warehouse,
    workers: Sequence[Worker],
    eo: EpochOrders,
    now: float,
    *,
    only: Sequence[np.ndarray] | None = None,
    max_size: int | None = None,
) -> tuple[BatchOptions, ...]:
    """Every feasible batch of the epoch's orders for each of ``workers`` at minute ``now`` (one
    :class:`BatchOptions` per worker, in order; a worker's arrays do not depend on the other workers).

    A worker takes the orders of its kind (AGVs: no human-only ones); batches grow one order at a time
    from those feasible alone, and stop at the first size with none feasible (monotone). The candidate
    batches of one size are routed together, in one :func:`_fleet_routes` per number of pending orders,
    not worker by worker. ``only[w]`` / ``max_size``: scale pruning (None: exact): worker w's batches use
    only those order indices (see :func:`allot_orders`), batches have at most that size.
    """
    out: list[BatchOptions | _Seeker] = []  # a worker's options, or its seeker until they are found
    sc = wh.scenario
    cand_of = {WorkerKind.AGV: np.flatnonzero(~eo.human_only), WorkerKind.HUMAN: np.arange(len(eo))}
    for i, w in enumerate(workers):
        free = w.free if max_size is None else min(w.free, max_size)
        if free <= 0 or len(eo) == 0 or not w.available:
            out.append(_empty(w, eo, free))
            continue
        cand = cand_of[w.kind] if only is None else np.intersect1d(cand_of[w.kind], only[i])
        agv = w.kind is WorkerKind.AGV
        budget0 = (w.battery - sc.battery_reserve) / sc.battery_drain if agv and sc.battery_drain > 0 else np.inf
        start, offset = w.start
        dl0 = min((o.deadline for o in w.pending + w.onboard), default=np.inf)
        old_nodes = np.array([o.node for o in w.pending], dtype=np.int64)
        out.append(_Seeker(w, int(agv), free, old_nodes, start, offset, dl0 - now, budget0, cand, []))
    active = [sk for sk in out if isinstance(sk, _Seeker)]
    day_end = day_end_limit(wh) - now
    s = 1
    while active:
        groups: dict[int, list[_Seeker]] = {}
        for sk in active:
            if sk.free >= s and sk.cand.size >= s:
                groups.setdefault(sk.old_nodes.size, []).append(sk)
        active = []
        for group in groups.values():
            for sk, f in zip(group, _fleet_routes(wh, group, eo, now, s, day_end), strict=True):
                if f is not None:  # none feasible: monotone, no larger batch can be feasible
                    sk.found.append(f)
                    if s == 1:
                        sk.cand = f[0][:, 0]  # only orders feasible alone can join larger batches
                    active.append(sk)
        s += 1
    return tuple(_collected(o, eo) if isinstance(o, _Seeker) else o for o in out)


def _collected(sk: _Seeker, eo: EpochOrders) -> BatchOptions:
    """The :class:`BatchOptions` of a worker's batches found by :func:`enumerate_fleet`."""
    if not sk.found:
        return _empty(sk.worker, eo, sk.free)
    width, k = sk.free, sk.old_nodes.size
    n = sum(f[0].shape[0] for f in sk.found)
    members = np.full((n, width), -1, dtype=np.int64)
    routes = np.full((n, width + k), -1, dtype=np.int64)
    sizes = np.empty(n, dtype=np.int64)
    r = 0
    for s, (combos, _, route_rows) in enumerate(sk.found, start=1):
        m = combos.shape[0]
        members[r : r + m, :s] = combos
        routes[r : r + m, : k + s] = route_rows
        sizes[r : r + m] = s
        r += m
    minutes = np.concatenate([f[1] for f in sk.found])
    return BatchOptions(sk.worker, eo, members, sizes, minutes, routes)


def _fleet_routes(
    wh: Warehouse,
    group: list[_Seeker],
    eo: EpochOrders,
    now: float,
    s: int,
    day_end: float,
) -> list[tuple[np.ndarray, np.ndarray, np.ndarray] | None]:
    """The size-``s`` batches of several workers (of either kind) with the same number of pending orders, each
    added to its worker's pending orders and routed with its kind's travel times: the best route's minutes to the
    drop-off (cheapest visiting order; ties by the semantics) and route (positions in ``old pending + new``),
    kept when feasible (deadlines, the day's end, the battery rule). Per worker its feasible batches (order
    indices, minutes, routes), or None when it has none."""
    sem = wh.scenario.semantics
    parts = [sk.cand[_combos(int(sk.cand.size), s)] for sk in group]
    counts = np.array([p.shape[0] for p in parts], dtype=np.int64)
    kinds = {sk.kind for sk in group}
    if len(kinds) > 1 and int(counts.sum()) > SPLIT_ROWS:  # large: each kind's own tables are faster to read
        out: list[tuple[np.ndarray, np.ndarray, np.ndarray] | None] = [None] * len(group)
        for kd in sorted(kinds):
            at = [i for i, sk in enumerate(group) if sk.kind == kd]
            for i, f in zip(at, _fleet_routes(wh, [group[i] for i in at], eo, now, s, day_end), strict=True):
                out[i] = f
        return out
    combos = np.concatenate(parts)
    of = np.repeat(np.arange(len(group)), counts)  # row -> worker of the group
    params = np.array([(sk.kind, sk.start, sk.offset, sk.limit_base, sk.budget0) for sk in group], dtype=np.float64)
    kind = params[:, 0].astype(np.int64)[of]  # 0: human, 1: AGV (the first index of ``minutes_by_kind``)
    start = params[:, 1].astype(np.int64)[of]
    offset = params[of, 2]
    k = group[0].old_nodes.size
    length = k + s
    new_nodes = eo.nodes[combos]
    nodes = np.concatenate([np.stack([sk.old_nodes for sk in group])[of], new_nodes], axis=1) if k else new_nodes
    T, D = wh.minutes_by_kind, wh.to_dropoff_by_kind
    perms = _perms(length)
    mp = nodes[:, perms]  # (m, P, L)
    cost = _route_costs(T, D, kind, start, mp)
    best = np.argmin(cost, axis=1)
    minutes = offset + cost[np.arange(cost.shape[0]), best]
    route_rows = perms[best]
    if sem.node_set_route_tie and length > 1:
        ties = np.flatnonzero((cost <= (minutes - offset)[:, None] + EPS).sum(axis=1) > 1)
        if ties.size:
            route_rows = route_rows.copy()
            for r in ties:
                kr = int(kind[r])
                order, _ = node_set_route(T[kr], int(start[r]), [int(x) for x in nodes[r]], D[kr])
                route_rows[r] = order
    ok = minutes <= np.minimum(params[of, 3], eo.deadlines[combos].min(axis=1) - now) + EPS
    if day_end < np.inf:
        ok &= minutes < day_end - EPS
    budget0 = params[of, 4]  # inf: no battery limit (a human, or no drain)
    if np.isfinite(budget0).any():
        last_node = nodes[np.arange(nodes.shape[0]), route_rows[:, length - 1]]
        budget = budget0 - wh.drop_to_charger_minutes[last_node]
        wait = _wait(minutes, wh.scenario.epoch_minutes) if sem.battery_rule else 0.0
        ok &= minutes + wait <= budget + EPS
    keep = np.flatnonzero(ok)
    cuts = np.searchsorted(keep, np.cumsum(counts)).tolist()
    kc, km, kr_ = combos[keep], minutes[keep], route_rows[keep]
    out = []
    lo = 0
    for hi in cuts:
        out.append((kc[lo:hi], km[lo:hi], kr_[lo:hi]) if hi > lo else None)
        lo = hi
    return out


def _route_costs(T: np.ndarray, D: np.ndarray, kind: np.ndarray, start: np.ndarray, mp: np.ndarray) -> np.ndarray:
    """Minutes of every candidate route ``mp[r, p]`` (pick-up nodes in visiting order) of row r: from
    ``start[r]`` via each pick-up to the drop-off, with the tables of the row's ``kind[r]`` (``T``/``D``:
    ``minutes_by_kind`` / ``to_dropoff_by_kind``), summed in visiting order."""
    if (kind == kind[0]).all():  # one kind: its own tables (faster than indexing both)
        t, d = T[int(kind[0])], D[int(kind[0])]
        cost = t[start[:, None], mp[:, :, 0]] + d[mp[:, :, -1]]
        return cost + t[mp[:, :, :-1], mp[:, :, 1:]].sum(axis=2) if mp.shape[2] > 1 else cost
    n = T.shape[1]
    t_flat, d_flat = T.reshape(-1), D.reshape(-1)  # T[kind, a, b] = t_flat[(kind * n + a) * n + b]
    kn = (kind * n)[:, None]
    cost = t_flat.take((kn + start[:, None]) * n + mp[:, :, 0]) + d_flat.take(kn + mp[:, :, -1])
    if mp.shape[2] > 1:
        cost = cost + t_flat.take((kn[:, :, None] + mp[:, :, :-1]) * n + mp[:, :, 1:]).sum(axis=2)
    return cost


def allot_orders(singles: Sequence[BatchOptions], n_orders: int, per_worker: int) -> list[np.ndarray]:
    """Scale pruning: which orders each worker's batches are built from (order indices, sorted).

    Every (worker, order) pair feasible alone, by the minutes to the drop-off of that single
    route (ties: worker, then order index), is taken in turn while the worker holds fewer than
    ``per_worker`` orders and the order is offered to fewer than ``m`` workers, ``m =
    max(2, ceil(workers x per_worker / orders feasible for someone))``: each worker gets orders
    near it, and workers standing together (after a drop-off) get different ones, so the
    epoch's orders are spread over the fleet instead of every worker keeping the same few.
    ``singles[w]``: worker w's feasible single-order batches (``enumerate_batches(max_size=1)``).
    """
    if not any(len(o) for o in singles):
        return [np.zeros(0, dtype=np.int64) for _ in singles]
    ws = np.concatenate([np.full(len(o), w, dtype=np.int64) for w, o in enumerate(singles)])
    os_ = np.concatenate([o.members[: len(o), 0] for o in singles])
    mins = np.concatenate([o.minutes for o in singles])
    reachable = np.unique(os_).size
    m = max(2, -(-len(singles) * per_worker // max(1, reachable)))
    order = np.lexsort((os_, ws, mins))
    held = [0] * len(singles)
    offered = [0] * n_orders
    out: list[list[int]] = [[] for _ in singles]
    for w, o in zip(ws[order].tolist(), os_[order].tolist(), strict=True):
        if held[w] < per_worker and offered[o] < m:
            held[w] += 1
            offered[o] += 1
            out[w].append(o)
    return [np.array(sorted(x), dtype=np.int64) for x in out]


def plan_route(wh: Warehouse, worker: Worker, new: Sequence[Order], now: float) -> Batch | None:
    """The best feasible route serving ``new`` on top of the worker's orders, or None.

    The scalar twin of :func:`enumerate_batches`, used to validate a single decision.
    """
    if len(new) > worker.free or (new and not worker.available):
        return None
    if worker.kind is WorkerKind.AGV and any(o.human_only for o in new):
        return None
    ids = [o.id for o in new]
    if len(set(ids)) != len(ids):
        return None
    T = wh.minutes[worker.kind]
    D = wh.to_dropoff_minutes[worker.kind]
    start, offset = worker.start
    pool = worker.pending + tuple(new)
    if not pool:
        return None
    deadline = min(o.deadline for o in pool + worker.onboard)
    best_cost = np.inf
    best_perm: tuple[int, ...] | None = None
    if wh.scenario.semantics.node_set_route_tie:
        order, best_cost = node_set_route(T, start, [o.node for o in pool], D)
        best_perm = tuple(order)
    for perm in () if best_perm is not None else permutations(range(len(pool))):
        c = T[start, pool[perm[0]].node] + D[pool[perm[-1]].node]
        for a, b in zip(perm, perm[1:], strict=False):
            c += T[pool[a].node, pool[b].node]
        if c < best_cost - EPS:
            best_cost, best_perm = c, perm
    assert best_perm is not None
    minutes = offset + float(best_cost)
    if now + minutes > deadline + EPS or now + minutes >= day_end_limit(wh) - EPS:
        return None
    need = batch_battery_need(wh, minutes, pool[best_perm[-1]].node) + wh.scenario.battery_reserve
    if worker.kind is WorkerKind.AGV and need > worker.battery + EPS:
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
    return t + float(wh.to_dropoff_minutes[worker.kind][node])
