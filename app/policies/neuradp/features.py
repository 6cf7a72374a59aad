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
* ``pds-v2`` only (``N_LOCAL`` more floats after those): the local supply and demand around
  the post-decision position, from the epoch's pre-decision snapshot: the orders this worker's
  kind may take, each weighted by ``max(0, 1 - d / epoch)`` (``d`` = this worker's minutes from
  its post-decision position to the order's pick-up node), summed / 5; the same count over the
  whole floor / 20; the other workers' spare capacity shares weighted by the same kernel of the
  minutes to where they stand (their next node), summed / 5.

* ``pds-v3`` only (``N_DEMAND`` more floats after the ``pds-v2`` ones): the expected demand ahead,
  from the model's demand map (per epoch of the day and node, the mean number of orders arriving
  there, estimated from the training days' orders; ``demand`` below; the worker kind's eligible
  share, ``1 - human_only_share`` for AGVs): the orders expected in the next epoch around the
  post-decision position, weighted by the same kernel as the local supply, / 5; the orders
  expected around where and when the worker is free again (its drop-off node, in the epoch its
  route ends; its position in the next epoch when it has no route), / 5; and the orders expected
  on the whole floor in the next epoch / 20. Epochs past the end of the day expect nothing.

A model records its feature version (``ModelConfig.features``); a model that records none is
``pds-v1``. ``DEFAULT_FEATURES`` is what a new training run uses.

The post-decision state is the simulator's own movement code (:mod:`app.domain.dynamics`):
``walk_routes`` (the rules of ``walk``, which ``advance`` runs, for every candidate row of
the epoch at once with numpy, after the row's ``apply_action``); the result equals
``apply_action`` + ``advance`` on every candidate (tests/neuradp/test_features_fast.py).
"""

from __future__ import annotations

from dataclasses import dataclass
from itertools import chain
from typing import Any

import numpy as np

from app.domain.dynamics import Walks, walk_routes
from app.domain.feasibility import BatchOptions
from app.domain.model import EPS, Worker, WorkerKind
from app.domain.warehouse import Warehouse
from app.policies.base import EpochState
from app.policies.myopic import OPPORTUNITY_CHARGE, immediate_scores

FEATURE_VERSIONS = ("pds-v1", "pds-v2", "pds-v3")
#: the feature version of a model that records none
FEATURE_VERSION = "pds-v1"
#: the feature version a new training run uses
DEFAULT_FEATURES = "pds-v2"
TOD_BUCKETS = 12
N_BASE = 11
N_CONTEXT = 6
N_LOCAL = 3
N_DEMAND = 3

#: action kinds of candidate rows
KIND_ASSIGN, KIND_HOLD, KIND_CHARGE = 0, 1, 2


def max_capacity(wh: Warehouse) -> int:
    sc = wh.scenario
    return max(sc.human_capacity if sc.humans else 1, sc.agv_capacity if sc.agvs else 1)


def check_features(features: str) -> str:
    """``features`` if it names a feature version, else ValueError naming the known ones."""
    if features not in FEATURE_VERSIONS:
        raise ValueError(f"unknown feature version {features!r} (known: {', '.join(FEATURE_VERSIONS)})")
    return features


def n_float(wh: Warehouse, features: str = FEATURE_VERSION) -> int:
    """The number of float features per row for ``wh`` under feature version ``features``."""
    f = check_features(features)
    return (
        N_BASE
        + TOD_BUCKETS
        + max_capacity(wh)
        + N_CONTEXT
        + (N_LOCAL if f != "pds-v1" else 0)
        + (N_DEMAND if f == "pds-v3" else 0)
    )


def uses_demand(features: str) -> bool:
    """Whether feature version ``features`` reads a demand map (:func:`demand_context`)."""
    return check_features(features) == "pds-v3"


def demand_map(days: list[list[list[Any]]], wh: Warehouse) -> np.ndarray:
    """The mean number of orders arriving per epoch of the day and node over ``days`` (each a list of
    epochs, each a list of orders with a ``node``): shape ``(epochs, n_nodes)``, float32."""
    epochs = wh.scenario.epochs
    out = np.zeros((epochs, wh.layout.n), dtype=np.float64)
    for day in days:
        for e, orders in enumerate(day[:epochs]):
            for o in orders:
                out[e, o.node] += 1.0
    return (out / max(1, len(days))).astype(np.float32)


def demand_context(
    state: EpochState, demand: np.ndarray, pos: np.ndarray, free_node: np.ndarray, rest: np.ndarray, is_agv: np.ndarray
) -> np.ndarray:
    """The expected demand ahead of each row (``N_DEMAND`` values per row; see the module docstring).

    ``pos[r]``: row r's post-decision node; ``free_node[r]``/``rest[r]``: where it is free again and
    the minutes of route left after the epoch (0: free at ``pos`` in the next epoch).
    """
    wh = state.warehouse
    sc = wh.scenario
    dt = sc.epoch_minutes
    n = len(pos)
    out = np.zeros((n, N_DEMAND), dtype=np.float32)
    if n == 0:
        return out
    share = np.where(is_agv, 1.0 - sc.human_only_share, 1.0)
    nxt = state.epoch + 1
    free_epoch = nxt + np.ceil(np.maximum(rest / dt - EPS, 0.0)).astype(
        np.int64
    )  # the first epoch at or after it is free
    for kind, rows in ((WorkerKind.HUMAN, ~is_agv), (WorkerKind.AGV, is_agv)):
        if not rows.any():
            continue
        kern = np.maximum(0.0, 1.0 - wh.minutes[kind] / dt)  # (from, to)
        if nxt < demand.shape[0]:
            out[rows, 0] = (kern @ demand[nxt].astype(np.float64))[pos[rows]] / 5.0
        fe, fn = free_epoch[rows], free_node[rows]
        ok = fe < demand.shape[0]
        vals = np.zeros(len(fe))
        vals[ok] = np.einsum("ij,ij->i", kern[fn[ok]], demand[fe[ok]].astype(np.float64))
        out[rows, 1] = vals / 5.0
    if nxt < demand.shape[0]:
        out[:, 2] = share * float(demand[nxt].sum()) / 20.0
    out[:, 0] *= share
    out[:, 1] *= share
    return out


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


def local_context(state: EpochState, pos: np.ndarray, is_agv: np.ndarray, worker: np.ndarray | None) -> np.ndarray:
    """Local supply and demand around each row's post-decision node ``pos`` (``N_LOCAL`` values per row).

    ``is_agv[r]``: row r's worker kind; ``worker[r]``: its index in ``state.workers`` (its own
    spare capacity is left out of the supply; None: rows that are no worker of the epoch).
    From the pre-decision snapshot: orders and workers as the epoch began.
    """
    wh = state.warehouse
    dt = wh.scenario.epoch_minutes
    n = len(pos)
    out = np.zeros((n, N_LOCAL), dtype=np.float32)
    if n == 0:
        return out
    t_h, t_a = wh.minutes[WorkerKind.HUMAN], wh.minutes[WorkerKind.AGV]
    orders = state.orders
    if orders:
        o_node = np.fromiter((o.node for o in orders), dtype=np.int64, count=len(orders))
        o_agv_ok = np.fromiter((not o.human_only for o in orders), dtype=bool, count=len(orders))
        d = np.where(is_agv[:, None], t_a[np.ix_(pos, o_node)], t_h[np.ix_(pos, o_node)])
        ok = np.where(is_agv[:, None], o_agv_ok[None, :], True)
        k = np.maximum(0.0, 1.0 - d / dt) * ok
        out[:, 0] = k.sum(axis=1) / 5.0
        out[:, 1] = np.where(is_agv, o_agv_ok.sum(), len(orders)) / 20.0
    ws = state.workers
    if ws:
        w_node = np.fromiter((w.start[0] for w in ws), dtype=np.int64, count=len(ws))
        spare = np.fromiter((max(0, w.free) / w.capacity for w in ws), dtype=np.float64, count=len(ws))
        d = np.where(is_agv[:, None], t_a[np.ix_(pos, w_node)], t_h[np.ix_(pos, w_node)])
        k = np.maximum(0.0, 1.0 - d / dt) * spare[None, :]
        if worker is not None:
            k[np.arange(n), worker] = 0.0
        out[:, 2] = k.sum(axis=1) / 5.0
    return out


class _Rows:
    """Post-decision states of workers given one by one (the reference form of the rows' columns).

    Per row: the node the worker will next stand on, minutes to it, battery, charging,
    orders on board and their earliest deadline (inf: none), the pending orders' nodes and
    deadlines; :meth:`columns` turns them into arrays (the pending slots flat: row, slot).
    """

    def __init__(self) -> None:
        #: per row: (pos, to_next, battery, charging, n_onboard, onboard_dl, pending nodes, pending deadlines)
        self.items: list[tuple[int, float, float, bool, int, float, list[int], list[float]]] = []

    def add(
        self,
        pos: int,
        to_next: float,
        battery: float,
        charging: bool,
        n_onboard: int,
        onboard_dl: float,
        nodes: list[int],
        dls: list[float],
    ) -> None:
        self.items.append((pos, to_next, battery, charging, n_onboard, onboard_dl, nodes, dls))

    def columns(self) -> dict[str, np.ndarray]:
        """The rows as arrays: per row, and flat over the pending slots (``row``, ``slot``, ``node``, ``dl``)."""
        n = len(self.items)
        pos, to_next, battery, charging, n_onboard, onboard_dl, nodes, dls = (
            zip(*self.items, strict=True) if n else ([],) * 8
        )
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
            p.next_node if p.to_next > 0 else p.node,
            p.to_next,
            p.battery,
            p.charging,
            len(p.onboard),
            min((o.deadline for o in p.onboard), default=np.inf),
            [o.node for o in p.pending],
            [o.deadline for o in p.pending],
        )


def features_of_workers(
    wh: Warehouse,
    kinds: np.ndarray,
    capacity: np.ndarray,
    posts: list[Worker],
    rest: np.ndarray,
    t_end: float,
    context: np.ndarray,
    local: np.ndarray | None = None,
) -> tuple[np.ndarray, np.ndarray]:
    """Features of post-decision workers given as ``Worker`` objects (the reference form of the rows).

    ``local``: the rows' :func:`local_context` (pds-v2 features), or that and their
    :func:`demand_context` side by side (pds-v3); None: pds-v1.
    """
    rows = _Rows()
    for p in posts:
        rows.add_worker(p)
    nodes = np.empty((len(posts), 1 + max_capacity(wh)), dtype=np.int64)
    features = "pds-v1" if local is None else ("pds-v2" if local.shape[1] == N_LOCAL else "pds-v3")
    floats = np.empty((len(posts), n_float(wh, features)), dtype=np.float32)
    _fill_rows(wh, kinds, capacity, rows.columns(), rest, t_end, context, nodes, floats, local)
    return nodes, floats


def _fill_rows(
    wh: Warehouse,
    is_agv: np.ndarray,
    capacity: np.ndarray,
    c: dict[str, np.ndarray],
    rest: np.ndarray,
    t_end: float,
    context: np.ndarray,
    nodes: np.ndarray,
    floats: np.ndarray,
    local: np.ndarray | None = None,
) -> None:
    """Write the features of the post-decision states ``c`` (columns, at minute ``t_end``) into the buffers.

    ``is_agv[r]``/``capacity[r]``: row r's worker; ``rest[r]`` = minutes left on its route after the epoch;
    ``local``: the pds-v2 columns (None: pds-v1).
    """
    sc = wh.scenario
    cap = max_capacity(wh)
    md = sc.max_delay
    pad = wh.layout.n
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
    c0 = s0 + cap
    f[:, c0 : c0 + N_CONTEXT] = context
    if local is not None:
        f[:, c0 + N_CONTEXT :] = local


def build_candidates(
    state: EpochState,
    beta: float,
    *,
    keep_post: bool = False,
    max_batches: int | None = None,
    options: tuple[BatchOptions, ...] | None = None,
    features: str = FEATURE_VERSION,
    demand: np.ndarray | None = None,
) -> Candidates:
    """Every (worker, action) of the epoch with its immediate score and post-decision features.

    ``features``: the feature version (``pds-v1``; ``pds-v2`` with :func:`local_context`; ``pds-v3``
    with :func:`demand_context` too, which reads ``demand``, the model's demand map).

    Actions per worker: each feasible batch, hold, and charge for idle AGVs (as Myopic-ILP).
    ``options``: the workers' batches (default ``state.options``; e.g. ``state.options_for(k)``).
    With ``max_batches`` a worker keeps only its ``max_batches`` batches of highest immediate
    score (ties: enumeration order); ``batch[r]`` always names the batch in the worker's options.
    """
    all_options = state.options if options is None else options
    wh = state.warehouse
    if uses_demand(features):
        _check_demand(wh, features, demand)
    dt = wh.scenario.epoch_minutes
    t_end = state.now + dt
    context = fleet_context(state)
    rows = _action_rows(state, all_options, beta, max_batches)
    worker, kind, rest = rows.worker, rows.kind, rows.rest
    cap = max_capacity(wh)
    n = len(worker)
    nodes = np.empty((n, 1 + cap), dtype=np.int64)
    floats = np.empty((n, n_float(wh, features)), dtype=np.float32)
    c, rest_after, posts = _post_rows(wh, state.workers, all_options, rows.sels, worker, kind, dt, keep_post)
    idle_rows = kind != KIND_ASSIGN
    rest[idle_rows] = rest_after[idle_rows]  # hold and charge: what is left of the plan after the epoch
    is_agv = np.array([w.kind is WorkerKind.AGV for w in state.workers], dtype=bool)[worker]
    capacity = np.array([w.capacity for w in state.workers], dtype=np.float64)[worker]
    local = local_context(state, c["pos"], is_agv, worker) if features != "pds-v1" else None
    if local is not None and uses_demand(features):
        assert demand is not None
        local = np.concatenate([local, demand_context(state, demand, c["pos"], c["free_node"], rest, is_agv)], axis=1)
    _fill_rows(wh, is_agv, capacity, c, rest, t_end, context, nodes, floats, local)
    return Candidates(worker, kind, rows.batch, rows.immediate, nodes, floats, rows.order_sets, posts, state.hold_ok)


def _check_demand(wh: Warehouse, features: str, demand: np.ndarray | None) -> None:
    """ValueError unless ``demand`` is a demand map of ``wh``'s shape (epochs, nodes)."""
    if demand is None or demand.shape != (wh.scenario.epochs, wh.layout.n):
        got = "none" if demand is None else f"shape {demand.shape}"
        raise ValueError(
            f"features {features} need a demand map of shape ({wh.scenario.epochs}, {wh.layout.n}), got {got}"
        )


@dataclass
class _ActionRows:
    """The epoch's candidate rows before their post-decision states (see :class:`Candidates`):
    ``rest[r]`` = minutes of route left after the epoch (assign rows; 0 elsewhere so far),
    ``sels[w]`` = the indices of worker w's kept batches in its options."""

    worker: np.ndarray
    kind: np.ndarray
    batch: np.ndarray
    immediate: np.ndarray
    rest: np.ndarray
    order_sets: list[np.ndarray]
    sels: list[np.ndarray]


def _action_rows(
    state: EpochState, all_options: tuple[BatchOptions, ...], beta: float, max_batches: int | None
) -> _ActionRows:
    """One row per (worker, action): the worker's kept batches, then hold, then charge where it may charge."""
    dt = state.warehouse.scenario.epoch_minutes
    doubled = state.warehouse.scenario.semantics.doubled_delay
    keep: list[np.ndarray | None] = []
    for opts in all_options:
        if max_batches is not None and len(opts) > max_batches:
            imm = immediate_scores(opts, beta, doubled)
            keep.append(np.sort(np.argsort(-imm, kind="stable")[:max_batches]))
        else:
            keep.append(None)
    counts = [
        (len(o) if kp is None else len(kp)) + 1 + int(w.can_charge)
        for w, o, kp in zip(state.workers, all_options, keep, strict=True)
    ]
    n = sum(counts)
    worker = np.empty(n, dtype=np.int64)
    kind = np.empty(n, dtype=np.int64)
    batch = np.full(n, -1, dtype=np.int64)
    immediate = np.zeros(n, dtype=np.float64)
    order_sets: list[np.ndarray] = []
    sels: list[np.ndarray] = []
    rest = np.zeros(n, dtype=np.float64)
    r = 0
    for wi, (w, opts) in enumerate(zip(state.workers, all_options, strict=True)):
        sel = np.arange(len(opts)) if keep[wi] is None else keep[wi]
        assert sel is not None
        sels.append(sel)
        order_sets.append(opts.members if keep[wi] is None else opts.members[sel])  # order indices, -1 padded
        m = len(sel)
        sl = slice(r, r + m)
        worker[sl], kind[sl], batch[sl] = wi, KIND_ASSIGN, sel
        immediate[sl] = immediate_scores(opts, beta, doubled)[sel]
        rest[sl] = np.maximum(0.0, opts.minutes[sel] - dt)  # the worker follows the route it was given
        r += m
        worker[r], kind[r] = wi, KIND_HOLD
        r += 1
        if w.can_charge:
            worker[r], kind[r], immediate[r] = wi, KIND_CHARGE, OPPORTUNITY_CHARGE
            r += 1
    return _ActionRows(worker, kind, batch, immediate, rest, order_sets, sels)


def _post_rows(
    wh: Warehouse,
    workers: tuple[Worker, ...],
    all_options: tuple[BatchOptions, ...],
    sels: list[np.ndarray],
    worker: np.ndarray,
    kind: np.ndarray,
    dt: float,
    keep_post: bool,
) -> tuple[dict[str, np.ndarray], np.ndarray, list[Worker] | None]:
    """Post-decision states of every candidate row (``worker[r]``, ``kind[r]``; the batches ``sels[w]``).

    Each row's worker takes its action (``apply_action``: a batch's whole route, hold keeps
    the plan, charge starts a charge mission) and moves for ``dt`` minutes:
    :func:`app.domain.dynamics.walk_routes` moves all rows of the epoch at once with the
    rules of ``advance``. Returns the rows' columns (see :class:`_Rows`), the minutes left on
    each row's plan after the step (:func:`remaining_route_minutes` of the post-decision
    worker) and, with ``keep_post``, the post-decision ``Worker`` of each row.
    """
    rnodes, rdls, valid = _row_routes(wh, workers, all_options, sels, worker, kind)
    w_agv = np.array([w.kind is WorkerKind.AGV for w in workers], dtype=bool)
    n_on = np.array([len(w.onboard) for w in workers], dtype=np.int64)
    on_dl = np.array([min((o.deadline for o in w.onboard), default=np.inf) for w in workers], dtype=np.float64)
    is_agv = w_agv[worker]
    wk = walk_routes(
        wh,
        is_agv,
        np.array([w.node for w in workers], dtype=np.int64)[worker],
        np.array([w.next_node for w in workers], dtype=np.int64)[worker],
        np.array([w.to_next for w in workers], dtype=np.float64)[worker],
        rnodes,
        (n_on > 0)[worker],
        kind == KIND_CHARGE,
        np.array([w.battery for w in workers], dtype=np.float64)[worker],
        dt,
    )
    delivered = ~np.isnan(wk.delivered_at)
    picked = wk.picked
    left = valid & ~picked
    n_onboard = np.where(delivered, 0, n_on[worker] + picked.sum(axis=1))
    n_pending = left.sum(axis=1)
    onboard_dl = np.where(delivered, np.inf, np.minimum(on_dl[worker], np.where(picked, rdls, np.inf).min(axis=1)))
    lr, ls = np.nonzero(left)
    slot = (np.cumsum(left, axis=1) - 1)[lr, ls]
    pend_nodes = np.full(rnodes.shape, -1, dtype=np.int64)  # the orders still pending, in route order
    pend_nodes[lr, slot] = rnodes[lr, ls]
    cols = {
        "pos": np.where(wk.to_next > 0, wk.next_node, wk.node),
        "to_next": wk.to_next,
        "battery": wk.battery,
        "charging": wk.charging.astype(np.float64),
        "n_onboard": n_onboard.astype(np.float64),
        "n_pending": n_pending.astype(np.float64),
        "min_dl": np.minimum(np.where(left, rdls, np.inf).min(axis=1), onboard_dl),
        "row": lr,
        "slot": slot,
        "node": rnodes[lr, ls],
        "dl": rdls[lr, ls],
    }
    rest, prev = _rest_minutes(wh, wk, pend_nodes, n_pending, is_agv)
    free = (n_pending == 0) & (n_onboard == 0)
    rest = np.where(free, 0.0, rest)
    cols["free_node"] = np.where(free, cols["pos"], wh.layout.nearest_dropoff[prev])
    posts = _post_workers(workers, all_options, sels, wk, delivered, left) if keep_post else None
    return cols, rest, posts


def _row_routes(
    wh: Warehouse,
    workers: tuple[Worker, ...],
    all_options: tuple[BatchOptions, ...],
    sels: list[np.ndarray],
    worker: np.ndarray,
    kind: np.ndarray,
) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Each row's route after its action: the pick-up nodes (-1 padded), the deadlines of its slots, and
    which slots hold an order."""
    cap = max_capacity(wh)
    n = len(kind)
    nw = len(workers)
    k_of = np.array([len(w.pending) for w in workers], dtype=np.int64)
    old_nodes = np.zeros((nw, cap), dtype=np.int64)
    old_dls = np.zeros((nw, cap), dtype=np.float64)
    for wi, w in enumerate(workers):
        if w.pending:
            old_nodes[wi, : len(w.pending)] = [o.node for o in w.pending]
            old_dls[wi, : len(w.pending)] = [o.deadline for o in w.pending]
    # per row: the slots of its route as indices into the worker's old pending orders + the batch's new orders
    pool_nodes = old_nodes[worker]
    pool_dls = old_dls[worker]
    routes = np.full((n, cap), -1, dtype=np.int64)
    hold = kind == KIND_HOLD
    hr = np.flatnonzero(hold)
    routes[hr] = np.where(np.arange(cap) < k_of[worker[hr]][:, None], np.arange(cap), -1)  # hold: the plan as it is
    r = 0
    for w, opts, sel in zip(workers, all_options, sels, strict=True):
        m = len(sel)
        if m:
            k = len(w.pending)
            full = m == len(opts)  # every batch, in order: no copies
            ri = opts.routes if full else opts.routes[sel]
            members = opts.members if full else opts.members[sel]
            rows = slice(r, r + m)
            routes[rows, : ri.shape[1]] = ri
            mi = np.maximum(members, 0)
            eo = opts.epoch_orders
            pool_nodes[rows, k : k + members.shape[1]] = eo.nodes[mi]
            pool_dls[rows, k : k + members.shape[1]] = eo.deadlines[mi]
        r += m + 1 + int(w.can_charge)
    valid = routes >= 0
    at = np.where(valid, routes, 0)
    rnodes = np.where(valid, np.take_along_axis(pool_nodes, at, axis=1), -1)
    return rnodes, np.take_along_axis(pool_dls, at, axis=1), valid


def _rest_minutes(
    wh: Warehouse, wk: Walks, pend_nodes: np.ndarray, n_pending: np.ndarray, is_agv: np.ndarray
) -> tuple[np.ndarray, np.ndarray]:
    """:func:`remaining_route_minutes` of each post-decision row: from where it starts, via its pending
    orders, to the drop-off (for a row with something to do); and the node of its last pending order."""
    moving = wk.to_next > EPS
    prev = np.where(moving, wk.next_node, wk.node)
    minutes = np.where(moving, wk.to_next, 0.0)
    t_h, t_a = wh.minutes[WorkerKind.HUMAN], wh.minutes[WorkerKind.AGV]
    for j in range(pend_nodes.shape[1]):
        has = j < n_pending
        nj = np.where(has, pend_nodes[:, j], prev)
        minutes = np.where(has, minutes + np.where(is_agv, t_a[prev, nj], t_h[prev, nj]), minutes)
        prev = nj
    to_drop = np.where(
        is_agv, wh.to_dropoff_minutes[WorkerKind.AGV][prev], wh.to_dropoff_minutes[WorkerKind.HUMAN][prev]
    )
    return minutes + to_drop, prev


def _post_workers(
    workers: tuple[Worker, ...],
    all_options: tuple[BatchOptions, ...],
    sels: list[np.ndarray],
    wk: Walks,
    delivered: np.ndarray,
    left: np.ndarray,
) -> list[Worker]:
    """The post-decision ``Worker`` of each row (rows in :func:`build_candidates`' order)."""
    picked = wk.picked
    posts: list[Worker] = []
    r = 0
    for w, opts, sel in zip(workers, all_options, sels, strict=True):
        plans = [opts.batch(j).route for j in sel.tolist()] + [w.pending]
        if w.can_charge:
            plans.append(())
        for route in plans:
            got = sorted((float(wk.pick_minute[r, i]), i) for i in range(len(route)) if picked[r, i])
            carried = () if delivered[r] else w.onboard + tuple(route[i] for _, i in got)
            posts.append(
                w.with_(
                    node=int(wk.node[r]),
                    next_node=int(wk.next_node[r]),
                    to_next=float(wk.to_next[r]),
                    pending=tuple(route[i] for i in range(len(route)) if left[r, i]),
                    onboard=carried,
                    battery=float(wk.battery[r]),
                    charging=bool(wk.charging[r]),
                )
            )
            r += 1
    return posts
