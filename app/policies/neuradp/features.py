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

The post-decision state is computed with ``apply_action`` + ``advance`` from
:mod:`app.domain.dynamics` (the simulator's own movement code).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from app.domain.dynamics import advance, apply_action
from app.domain.feasibility import BatchOptions, remaining_route_minutes
from app.domain.model import CHARGE, HOLD, Action, ActionKind, Batch, Order, Worker, WorkerKind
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
    order_sets: list[list[tuple[int, ...]]]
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


def _fill_rows(
    wh: Warehouse,
    posts: list[Worker],
    tails: list[tuple[Order, ...]],
    rest: np.ndarray,
    t_end: float,
    context: np.ndarray,
    nodes: np.ndarray,
    floats: np.ndarray,
) -> None:
    """Write the features of post-decision workers (at minute ``t_end``) into the buffers.

    Row r's worker is ``posts[r]`` with ``tails[r]`` appended to its pending orders (see
    :func:`build_candidates`); ``rest[r]`` = minutes left on its route after the epoch.
    """
    sc = wh.scenario
    cap = max_capacity(wh)
    md = sc.max_delay
    n = len(posts)
    pad = wh.layout.n
    pos = np.fromiter((p.next_node if p.to_next > 0 else p.node for p in posts), dtype=np.int64, count=n)
    nodes[:, 0] = pos
    nodes[:, 1:] = pad
    s0 = N_BASE + TOD_BUCKETS
    slack = floats[:, s0 : s0 + cap]
    slack[:] = 0.0
    min_dl = np.full(n, np.inf)
    load = np.empty(n, dtype=np.float64)
    for r, (p, tail) in enumerate(zip(posts, tails, strict=True)):
        pending = p.pending + tail
        load[r] = len(pending) + len(p.onboard)
        for i, o in enumerate(pending):
            nodes[r, 1 + i] = o.node
            slack[r, i] = (o.deadline - t_end) / md
        for o in pending + p.onboard:
            if o.deadline < min_dl[r]:
                min_dl[r] = o.deadline
    is_agv = np.fromiter((p.kind is WorkerKind.AGV for p in posts), dtype=bool, count=n)
    battery = np.fromiter((p.battery for p in posts), dtype=np.float64, count=n)
    capacity = np.fromiter((p.capacity for p in posts), dtype=np.float64, count=n)
    f = floats
    f[:, 0] = ~is_agv
    f[:, 1] = np.where(is_agv, battery / 100.0, 1.0)
    f[:, 2] = load / capacity
    f[:, 3] = np.fromiter((len(p.onboard) for p in posts), dtype=np.float64, count=n) / capacity
    f[:, 4] = np.fromiter((p.charging for p in posts), dtype=np.float64, count=n)
    f[:, 5] = rest / md
    f[:, 6] = np.fromiter((p.to_next for p in posts), dtype=np.float64, count=n) / sc.epoch_minutes
    f[:, 7] = np.where(np.isfinite(min_dl), (min_dl - t_end) / md, 1.0)
    human_drop = wh.minutes[WorkerKind.HUMAN][pos, wh.dropoff]
    agv_drop = wh.minutes[WorkerKind.AGV][pos, wh.dropoff]
    f[:, 8] = np.where(is_agv, agv_drop, human_drop) / md
    f[:, 9] = np.where(is_agv, sc.battery_drain * wh.to_charger_minutes[WorkerKind.AGV][pos] / 100.0, 0.0)
    tod = t_end / sc.horizon_minutes
    f[:, 10] = tod
    f[:, N_BASE : N_BASE + TOD_BUCKETS] = 0.0
    f[:, N_BASE + min(TOD_BUCKETS - 1, int(tod * TOD_BUCKETS))] = 1.0
    f[:, s0 + cap :] = context


def build_candidates(
    state: EpochState, beta: float, *, keep_post: bool = False, max_batches: int | None = None
) -> Candidates:
    """Every (worker, action) of the epoch with its immediate score and post-decision features.

    Actions per worker: each feasible batch, hold, and charge for idle AGVs (as Myopic-ILP).
    With ``max_batches`` a worker keeps only its ``max_batches`` batches of highest immediate
    score (ties: enumeration order); ``batch[r]`` always names the batch in the worker's options.
    """
    wh = state.warehouse
    dt = wh.scenario.epoch_minutes
    t_end = state.now + dt
    context = fleet_context(state)
    keep: list[np.ndarray | None] = []
    doubled = wh.scenario.semantics.doubled_delay
    for opts in state.options:
        if max_batches is not None and len(opts) > max_batches:
            imm = immediate_scores(opts, beta, doubled)
            keep.append(np.sort(np.argsort(-imm, kind="stable")[:max_batches]))
        else:
            keep.append(None)
    counts = [
        (len(o) if kp is None else len(kp)) + 1 + int(w.kind is WorkerKind.AGV and w.idle)
        for w, o, kp in zip(state.workers, state.options, keep, strict=True)
    ]
    n = sum(counts)
    cap = max_capacity(wh)
    worker = np.empty(n, dtype=np.int64)
    kind = np.empty(n, dtype=np.int64)
    batch = np.full(n, -1, dtype=np.int64)
    immediate = np.zeros(n, dtype=np.float64)
    nodes = np.empty((n, 1 + cap), dtype=np.int64)
    floats = np.empty((n, n_float(wh)), dtype=np.float32)
    order_sets: list[list[tuple[int, ...]]] = []
    posts: list[Worker] = []
    tails: list[tuple[Order, ...]] = []
    rest = np.zeros(n, dtype=np.float64)
    r = 0
    for wi, (w, opts) in enumerate(zip(state.workers, state.options, strict=True)):
        sel = np.arange(len(opts)) if keep[wi] is None else keep[wi]
        assert sel is not None
        sets = opts.order_sets()
        order_sets.append(sets if keep[wi] is None else [sets[int(j)] for j in sel])
        m = len(sel)
        sl = slice(r, r + m)
        worker[sl], kind[sl], batch[sl] = wi, KIND_ASSIGN, sel
        immediate[sl] = immediate_scores(opts, beta, doubled)[sel]
        rest[sl] = np.maximum(0.0, opts.minutes[sel] - dt)  # the worker follows the route it was given
        _assign_posts(wh, w, opts, sel, state.now, dt, posts, tails)
        r += m
        extra = [(KIND_HOLD, HOLD, 0.0)]
        if w.kind is WorkerKind.AGV and w.idle:
            extra.append((KIND_CHARGE, CHARGE, OPPORTUNITY_CHARGE))
        for kd, a, sc in extra:
            pw = advance(wh, apply_action(wh, w, a), state.now, dt).worker
            worker[r], kind[r], immediate[r] = wi, kd, sc
            rest[r] = remaining_route_minutes(wh, pw)
            posts.append(pw)
            tails.append(())
            r += 1
    _fill_rows(wh, posts, tails, rest, t_end, context, nodes, floats)
    full = [p.with_(pending=p.pending + t) if t else p for p, t in zip(posts, tails, strict=True)] if keep_post else None
    return Candidates(worker, kind, batch, immediate, nodes, floats, order_sets, full, state.hold_ok)


def _assign_posts(
    wh: Warehouse,
    w: Worker,
    opts: BatchOptions,
    sel: np.ndarray,
    now: float,
    dt: float,
    posts: list[Worker],
    tails: list[tuple[Order, ...]],
) -> None:
    """Post-decision workers of the batches ``sel`` of ``w``, sharing ``advance`` calls between batches.

    Within one epoch a worker only reaches the stops of its route up to the first one it
    cannot reach before the epoch ends; the stops after that one cannot influence its
    movement. So each batch's route is cut after that stop (the prefix), ``advance`` runs
    once per distinct prefix (with the domain's ``apply_action``), and the rest of the
    route (the tail) is still pending afterwards: the post-decision worker is the
    prefix's result with the tail appended (``posts[r]`` + ``tails[r]``). Cutting later
    than necessary is harmless, so arrival times are compared with a small margin. Under
    the semantics' ``pick_all_at_node`` a worker also picks a tail order at a node it passes:
    such a batch is advanced with its whole route.
    """
    m = len(sel)
    if m == 0:
        return
    eo = opts.epoch_orders
    old = w.pending
    k = len(old)
    ri = opts.routes[sel]
    members = opts.members[sel]
    sizes = opts.sizes[sel]
    minutes = opts.minutes[sel]
    valid = ri >= 0
    ri0 = np.where(valid, ri, 0)
    is_old = ri0 < k
    new_idx = np.take_along_axis(members, np.clip(ri0 - k, 0, members.shape[1] - 1), axis=1)
    code = np.where(is_old, -1 - ri0, new_idx)  # order code: >= 0 an epoch order, < 0 an old pending one
    old_nodes = np.array([o.node for o in old] + [0], dtype=np.int64)
    rnodes = np.where(is_old, old_nodes[np.minimum(ri0, k)], eo.nodes[np.maximum(new_idx, 0)])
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
    orders = eo.orders

    def order_of(c: int) -> Order:
        return orders[c] if c >= 0 else old[-1 - c]

    pick_all = wh.scenario.semantics.pick_all_at_node
    cache: dict[bytes, tuple[Worker, set[int]]] = {}
    for j in range(m):
        p = int(plen[j])
        codes = code[j]
        key = codes[:p].tobytes()
        s = int(sizes[j])
        hit = cache.get(key)
        if hit is None:
            new = tuple(orders[i] for i in members[j, :s])
            prefix = tuple(order_of(int(c)) for c in codes[:p])
            a = Action(ActionKind.ASSIGN, Batch(new, prefix, float(minutes[j])))
            step = advance(wh, apply_action(wh, w, a), now, dt)
            hit = (step.worker, set(step.visited))
            cache[key] = hit
        pw, visited = hit
        tail = tuple(order_of(int(c)) for c in codes[p : int(length[j])])
        if pick_all and any(o.node in visited for o in tail):
            # the worker passes a node of its tail this epoch and picks it there: advance the whole route
            new = tuple(orders[i] for i in members[j, :s])
            full = tuple(order_of(int(c)) for c in codes[: int(length[j])])
            a = Action(ActionKind.ASSIGN, Batch(new, full, float(minutes[j])))
            pw, tail = advance(wh, apply_action(wh, w, a), now, dt).worker, ()
        posts.append(pw)
        tails.append(tail)
