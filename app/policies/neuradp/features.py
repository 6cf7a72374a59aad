"""Features of post-decision states, for every (worker, candidate action) of an epoch.

Feature version ``FEATURE_VERSION`` (bump it whenever the layout below changes):

* ``nodes`` (int, ``1 + C`` slots, C = the largest capacity): the node the worker will
  next stand on after the epoch (its ``next_node`` while between nodes, else its node),
  then the pick-up nodes of its pending orders in visiting order; padding = ``n_nodes``.
* ``floats`` (``N_FLOAT`` values, every one scaled to roughly [0, 1] or [-1, 1]):
  is-human, battery/100, load/capacity, on-board/capacity, charging, minutes left on its
  route / max delay, minutes to the next node / epoch, minimum deadline slack of its
  orders / max delay, minutes to the drop-off / max delay, battery to reach a charger / 100,
  time of day (end of epoch) / horizon, a 12-bucket one-hot of the time of day, the
  deadline slack of each pending slot / max delay, and fleet context of the epoch (share
  of AGVs charging, mean AGV battery, mean human and AGV load / capacity, human-only share
  of the epoch's orders, orders this epoch / 20).

The post-decision state is the simulator's own movement code (:mod:`app.domain.dynamics`):
``apply_action`` + ``advance`` for hold and charge, and for batches ``walk`` (the movement
``advance`` runs, on route nodes) shared between batches whose routes start alike; the
result equals ``apply_action`` + ``advance`` on every batch (tests/neuradp/test_features_fast.py).
"""

from __future__ import annotations

from dataclasses import dataclass
from itertools import chain

import numpy as np

from app.domain.dynamics import Walk, advance, apply_action, walk
from app.domain.feasibility import BatchOptions, remaining_route_minutes
from app.domain.model import CHARGE, HOLD, Worker, WorkerKind
from app.domain.warehouse import Warehouse
from app.policies.base import EpochState
from app.policies.myopic import OPPORTUNITY_CHARGE, immediate_scores

FEATURE_VERSION = "pds-v1"
TOD_BUCKETS = 12
N_BASE = 11
N_CONTEXT = 6

#: action kinds of candidate rows
KIND_ASSIGN, KIND_HOLD, KIND_CHARGE = 0, 1, 2


def max_capacity(wh: Warehouse) -> int:
    sc = wh.scenario
    return max(sc.human_capacity if sc.humans else 1, sc.agv_capacity if sc.agvs else 1)


def n_float(wh: Warehouse) -> int:
    return N_BASE + TOD_BUCKETS + max_capacity(wh) + N_CONTEXT


@dataclass
class Candidates:
    """All candidate actions of one epoch, one row per (worker, action).

    ``order_sets[w]``: worker w's candidate batches as rows of order indices (-1 padded).
    ``worker[r]`` is the worker index of row r, ``kind[r]`` its action kind, ``batch[r]``
    the batch index in that worker's options (-1 for hold/charge), ``immediate[r]`` the
    immediate score (as Myopic-ILP); ``nodes``/``floats`` the post-decision features;
    ``post`` the post-decision workers (kept only when asked for); ``hold_ok[w]`` whether
    worker w may hold (the battery rule; None: every worker may).
    """

    worker: np.ndarray
    kind: np.ndarray
    batch: np.ndarray
    immediate: np.ndarray
    nodes: np.ndarray
    floats: np.ndarray
    order_sets: list[np.ndarray]
    post: list[Worker] | None = None
    hold_ok: tuple[bool, ...] | None = None

    def __len__(self) -> int:
        return int(self.worker.shape[0])


def fleet_context(state: EpochState) -> np.ndarray:
    """Fleet-level context of the epoch (pre-decision), ``N_CONTEXT`` values."""
    sc = state.warehouse.scenario
    agvs = [w for w in state.workers if w.kind is WorkerKind.AGV]
    humans = [w for w in state.workers if w.kind is WorkerKind.HUMAN]
    n_orders = len(state.orders)
    return np.array(
        [
            sum(w.charging for w in agvs) / len(agvs) if agvs else 0.0,
            sum(w.battery for w in agvs) / (100.0 * len(agvs)) if agvs else 0.0,
            sum(w.load for w in humans) / (sc.human_capacity * len(humans)) if humans else 0.0,
            sum(w.load for w in agvs) / (sc.agv_capacity * len(agvs)) if agvs else 0.0,
            sum(o.human_only for o in state.orders) / n_orders if n_orders else 0.0,
            n_orders / 20.0,
        ],
        dtype=np.float32,
    )


class _Rows:
    """Post-decision states of candidate rows, column by column (what the features read).

    Per row: the node the worker will next stand on, minutes to it, battery, charging,
    orders on board and their earliest deadline (inf: none), the pending orders' nodes and
    deadlines; :meth:`columns` turns them into arrays (the pending slots flat: row, slot).
    """

    def __init__(self) -> None:
        #: per row: (pos, to_next, battery, charging, n_onboard, onboard_dl, pending nodes, pending deadlines)
        self.items: list[tuple[int, float, float, bool, int, float, list[int], list[float]]] = []

    def add(self, pos: int, to_next: float, battery: float, charging: bool, n_onboard: int, onboard_dl: float,
            nodes: list[int], dls: list[float]) -> None:
        self.items.append((pos, to_next, battery, charging, n_onboard, onboard_dl, nodes, dls))

    def columns(self) -> dict[str, np.ndarray]:
        """The rows as arrays: per row, and flat over the pending slots (``row``, ``slot``, ``node``, ``dl``)."""
        n = len(self.items)
        pos, to_next, battery, charging, n_onboard, onboard_dl, nodes, dls = zip(*self.items, strict=True) if n else ([],) * 8
        counts = np.fromiter(map(len, nodes), dtype=np.int64, count=n)
        total = int(counts.sum())
        row = np.repeat(np.arange(n, dtype=np.int64), counts)
        starts = np.cumsum(counts) - counts
        flat_dl = np.fromiter(chain.from_iterable(dls), dtype=np.float64, count=total)
        pend_dl = np.full(n, np.inf)
        np.minimum.at(pend_dl, row, flat_dl)
        return {
            "pos": np.array(pos, dtype=np.int64),
            "to_next": np.array(to_next, dtype=np.float64),
            "battery": np.array(battery, dtype=np.float64),
            "charging": np.array(charging, dtype=np.float64),
            "n_onboard": np.array(n_onboard, dtype=np.float64),
            "n_pending": counts.astype(np.float64),
            "min_dl": np.minimum(pend_dl, np.array(onboard_dl, dtype=np.float64)),
            "row": row,
            "slot": np.arange(total, dtype=np.int64) - np.repeat(starts, counts),
            "node": np.fromiter(chain.from_iterable(nodes), dtype=np.int64, count=total),
            "dl": flat_dl,
        }

    def add_worker(self, p: Worker) -> None:
        self.add(
            p.next_node if p.to_next > 0 else p.node, p.to_next, p.battery, p.charging, len(p.onboard),
            min((o.deadline for o in p.onboard), default=np.inf), [o.node for o in p.pending], [o.deadline for o in p.pending],
        )


def features_of_workers(
    wh: Warehouse, kinds: np.ndarray, capacity: np.ndarray, posts: list[Worker], rest: np.ndarray, t_end: float, context: np.ndarray
) -> tuple[np.ndarray, np.ndarray]:
    """Features of post-decision workers given as ``Worker`` objects (the reference form of the rows)."""
    rows = _Rows()
    for p in posts:
        rows.add_worker(p)
    nodes = np.empty((len(posts), 1 + max_capacity(wh)), dtype=np.int64)
    floats = np.empty((len(posts), n_float(wh)), dtype=np.float32)
    _fill_rows(wh, kinds, capacity, rows, rest, t_end, context, nodes, floats)
    return nodes, floats


def _fill_rows(
    wh: Warehouse,
    is_agv: np.ndarray,
    capacity: np.ndarray,
    rows: _Rows,
    rest: np.ndarray,
    t_end: float,
    context: np.ndarray,
    nodes: np.ndarray,
    floats: np.ndarray,
) -> None:
    """Write the features of the post-decision states ``rows`` (at minute ``t_end``) into the buffers.

    ``is_agv[r]``/``capacity[r]``: row r's worker; ``rest[r]`` = minutes left on its route after the epoch.
    """
    sc = wh.scenario
    cap = max_capacity(wh)
    md = sc.max_delay
    pad = wh.layout.n
    c = rows.columns()
    pos = c["pos"]
    nodes[:, 0] = pos
    nodes[:, 1:] = pad
    s0 = N_BASE + TOD_BUCKETS
    slack = floats[:, s0 : s0 + cap]
    slack[:] = 0.0
    nodes[c["row"], 1 + c["slot"]] = c["node"]
    slack[c["row"], c["slot"]] = (c["dl"] - t_end) / md
    min_dl = c["min_dl"]
    n_onboard = c["n_onboard"]
    load = c["n_pending"] + n_onboard
    battery = c["battery"]
    f = floats
    f[:, 0] = ~is_agv
    f[:, 1] = np.where(is_agv, battery / 100.0, 1.0)
    f[:, 2] = load / capacity
    f[:, 3] = n_onboard / capacity
    f[:, 4] = c["charging"]
    f[:, 5] = rest / md
    f[:, 6] = c["to_next"] / sc.epoch_minutes
    f[:, 7] = np.where(np.isfinite(min_dl), (min_dl - t_end) / md, 1.0)
    human_drop = wh.to_dropoff_minutes[WorkerKind.HUMAN][pos]  # to the nearest drop-off (the only one on most layouts)
    agv_drop = wh.to_dropoff_minutes[WorkerKind.AGV][pos]
    f[:, 8] = np.where(is_agv, agv_drop, human_drop) / md
    f[:, 9] = np.where(is_agv, sc.battery_drain * wh.to_charger_minutes[WorkerKind.AGV][pos] / 100.0, 0.0)
    tod = t_end / sc.horizon_minutes
    f[:, 10] = tod
    f[:, N_BASE : N_BASE + TOD_BUCKETS] = 0.0
    f[:, N_BASE + min(TOD_BUCKETS - 1, int(tod * TOD_BUCKETS))] = 1.0
    f[:, s0 + cap :] = context


def build_candidates(
    state: EpochState,
    beta: float,
    *,
    keep_post: bool = False,
    max_batches: int | None = None,
    options: tuple[BatchOptions, ...] | None = None,
) -> Candidates:
    """Every (worker, action) of the epoch with its immediate score and post-decision features.

    Actions per worker: each feasible batch, hold, and charge for idle AGVs (as Myopic-ILP).
    ``options``: the workers' batches (default ``state.options``; e.g. ``state.options_for(k)``).
    With ``max_batches`` a worker keeps only its ``max_batches`` batches of highest immediate
    score (ties: enumeration order); ``batch[r]`` always names the batch in the worker's options.
    """
    all_options = state.options if options is None else options
    wh = state.warehouse
    dt = wh.scenario.epoch_minutes
    t_end = state.now + dt
    context = fleet_context(state)
    keep: list[np.ndarray | None] = []
    doubled = wh.scenario.semantics.doubled_delay
    for opts in all_options:
        if max_batches is not None and len(opts) > max_batches:
            imm = immediate_scores(opts, beta, doubled)
            keep.append(np.sort(np.argsort(-imm, kind="stable")[:max_batches]))
        else:
            keep.append(None)
    counts = [
        (len(o) if kp is None else len(kp)) + 1 + int(w.kind is WorkerKind.AGV and w.idle)
        for w, o, kp in zip(state.workers, all_options, keep, strict=True)
    ]
    n = sum(counts)
    cap = max_capacity(wh)
    worker = np.empty(n, dtype=np.int64)
    kind = np.empty(n, dtype=np.int64)
    batch = np.full(n, -1, dtype=np.int64)
    immediate = np.zeros(n, dtype=np.float64)
    nodes = np.empty((n, 1 + cap), dtype=np.int64)
    floats = np.empty((n, n_float(wh)), dtype=np.float32)
    order_sets: list[np.ndarray] = []
    rows = _Rows()
    posts: list[Worker] | None = [] if keep_post else None
    rest = np.zeros(n, dtype=np.float64)
    r = 0
    for wi, (w, opts) in enumerate(zip(state.workers, all_options, strict=True)):
        sel = np.arange(len(opts)) if keep[wi] is None else keep[wi]
        assert sel is not None
        order_sets.append(opts.members if keep[wi] is None else opts.members[sel])  # order indices, -1 padded
        m = len(sel)
        sl = slice(r, r + m)
        worker[sl], kind[sl], batch[sl] = wi, KIND_ASSIGN, sel
        immediate[sl] = immediate_scores(opts, beta, doubled)[sel]
        rest[sl] = np.maximum(0.0, opts.minutes[sel] - dt)  # the worker follows the route it was given
        _assign_posts(wh, w, opts, sel, state.now, dt, rows, posts)
        r += m
        extra = [(KIND_HOLD, HOLD, 0.0)]
        if w.kind is WorkerKind.AGV and w.idle:
            extra.append((KIND_CHARGE, CHARGE, OPPORTUNITY_CHARGE))
        for kd, a, sc in extra:
            pw = advance(wh, apply_action(wh, w, a), state.now, dt).worker
            worker[r], kind[r], immediate[r] = wi, kd, sc
            rest[r] = remaining_route_minutes(wh, pw)
            rows.add_worker(pw)
            if posts is not None:
                posts.append(pw)
            r += 1
    is_agv = np.array([w.kind is WorkerKind.AGV for w in state.workers], dtype=bool)[worker]
    capacity = np.array([w.capacity for w in state.workers], dtype=np.float64)[worker]
    _fill_rows(wh, is_agv, capacity, rows, rest, t_end, context, nodes, floats)
    return Candidates(worker, kind, batch, immediate, nodes, floats, order_sets, posts, state.hold_ok)


def _assign_posts(
    wh: Warehouse,
    w: Worker,
    opts: BatchOptions,
    sel: np.ndarray,
    now: float,
    dt: float,
    rows: _Rows,
    posts: list[Worker] | None,
) -> None:
    """Post-decision states of the batches ``sel`` of ``w``, sharing walks between batches.

    The movement is :func:`app.domain.dynamics.walk` (what ``advance`` runs), which reads
    only the nodes of a route. Within one epoch a worker only reaches the stops of its route
    up to the first one it cannot reach before the epoch ends (by the travel-time table;
    cutting later than necessary is harmless, so arrival times are compared with a small
    margin): each batch's route is cut after that stop (the prefix), the walk runs once per
    distinct prefix of nodes, and the rest of the route (the tail) is still pending
    afterwards. The prefix stands for the whole route only while some prefix stop is left
    unpicked at the end (then the worker heads for a prefix stop all epoch) and, under the
    semantics' ``pick_all_at_node``, no tail order waits at a node it reached; otherwise the
    whole route is walked. ``posts`` (when given) receives the post-decision ``Worker``s.
    """
    m = len(sel)
    if m == 0:
        return
    eo = opts.epoch_orders
    old = w.pending
    k = len(old)
    ri = opts.routes[sel]
    members = opts.members[sel]
    valid = ri >= 0
    ri0 = np.where(valid, ri, 0)
    is_old = ri0 < k
    new_idx = np.take_along_axis(members, np.clip(ri0 - k, 0, members.shape[1] - 1), axis=1)
    old_nodes = np.array([o.node for o in old] + [0], dtype=np.int64)
    old_dls = np.array([o.deadline for o in old] + [0.0], dtype=np.float64)
    rnodes = np.where(is_old, old_nodes[np.minimum(ri0, k)], eo.nodes[np.maximum(new_idx, 0)])
    rdls = np.where(is_old, old_dls[np.minimum(ri0, k)], eo.deadlines[np.maximum(new_idx, 0)])
    T = wh.minutes[w.kind]
    start, offset = w.start
    legs = np.empty(rnodes.shape, dtype=np.float64)
    legs[:, 0] = T[start, rnodes[:, 0]]
    if rnodes.shape[1] > 1:
        legs[:, 1:] = T[rnodes[:, :-1], rnodes[:, 1:]]
    legs[~valid] = 0.0
    arrive = offset + np.cumsum(legs, axis=1)
    length = valid.sum(axis=1)
    late = (arrive > dt + 1e-6) & valid
    plen = np.where(late.any(axis=1), late.argmax(axis=1) + 1, length)
    pick_all = wh.scenario.semantics.pick_all_at_node
    carrying = bool(w.onboard)
    onboard_dl = min((o.deadline for o in w.onboard), default=np.inf)
    n_on = len(w.onboard)
    node_rows = rnodes.tolist()
    dl_rows = rdls.tolist()
    plens = plen.tolist()
    lengths = length.tolist()
    cache: dict[tuple[int, ...], tuple[Walk, int, float, set[int]]] = {}

    def walked(route: list[int]) -> tuple[Walk, int, float, set[int]]:
        key = tuple(route)
        hit = cache.get(key)
        if hit is None:
            wk = walk(wh, w.kind, w.node, w.next_node, w.to_next, route, carrying, False, w.battery, dt)
            pos = wk.next_node if wk.to_next > 0 else wk.node
            hit = (wk, pos, wk.to_next, set(wk.visited))
            cache[key] = hit
        return hit

    push = rows.items.append
    for j in range(m):
        p, L = plens[j], lengths[j]
        rn, rd = node_rows[j], dl_rows[j]
        wk, pos, to_next, visited = walked(rn[:p])
        if p < L and (not wk.left or (pick_all and any(x in visited for x in rn[p:L]))):
            wk, pos, to_next, visited = walked(rn[:L])
            left = wk.left
        else:
            left = wk.left + list(range(p, L))
        if wk.delivered_at is not None:
            nb, ndl = 0, np.inf
        else:
            nb = n_on + len(wk.picked)
            ndl = min([onboard_dl] + [rd[i] for i, _ in wk.picked])
        push((pos, to_next, wk.battery, wk.charging, nb, ndl, [rn[i] for i in left], [rd[i] for i in left]))
        if posts is not None:
            route = opts.batch(int(sel[j])).route
            carried = () if wk.delivered_at is not None else w.onboard + tuple(route[i] for i, _ in wk.picked)
            posts.append(
                w.with_(
                    node=wk.node, next_node=wk.next_node, to_next=wk.to_next, pending=tuple(route[i] for i in left),
                    onboard=carried, battery=wk.battery, charging=wk.charging,
                )
            )
