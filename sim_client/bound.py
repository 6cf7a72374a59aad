"""An upper bound on the orders any policy can fill on a day whose arrivals are all known.

:func:`day_bound` solves a linear relaxation of the whole day (trips of at most
:data:`BOUND_MAX_CAPACITY` orders as columns, packed by a flow of workers over the decision epochs,
with the AGVs' charging and battery) by column generation (GLOP) and rounds its optimum down.
What the bound is, why no policy fills more, what it assumes and leaves out, and how to run it:
docs/bound.md (its facts F1-F6 are the ones the comments here cite). A looser bound (per-order
trip shares, ``lp-v2``), kept for comparison, is :mod:`sim_client.bound_shares`.
"""

from __future__ import annotations

import math
import time
from collections.abc import Sequence
from dataclasses import dataclass
from itertools import permutations

import numpy as np
from ortools.linear_solver import pywraplp

from app.domain.dynamics import walk
from app.domain.model import Order, Worker, WorkerKind
from app.domain.warehouse import Warehouse

KINDS = (WorkerKind.HUMAN, WorkerKind.AGV)
#: the largest capacity whose trips the bound enumerates as columns (sets of up to this many orders);
#: a fleet file accepts more (:data:`sim_client.fleet.MAX_CAPACITY`), the bound refuses it
BOUND_MAX_CAPACITY = 3
_TOL = 1e-9
#: column generation stops when no trip left out has a reduced cost above this
_RC_TOL = 1e-7


@dataclass(frozen=True)
class DayBound:
    """The bound of one day: ``bound`` orders (the LP optimum ``lp`` rounded down)."""

    day: int
    seen: int
    bound: int
    lp: float
    #: orders no worker kind could deliver by their deadline even going straight there
    unreachable: int
    solve_s: float
    #: trip columns of the LP (every kind and start state)
    columns: int = 0

    def to_dict(self) -> dict[str, float | int]:
        return {
            "day": self.day,
            "seen": self.seen,
            "bound": self.bound,
            "lp": self.lp,
            "unreachable": self.unreachable,
            "solve_s": self.solve_s,
            "columns": self.columns,
        }


@dataclass(frozen=True)
class DayInputs:
    """What every bound reads of a day: the epoch length ``L``, the epochs played, the orders
    as (epoch, order), and per worker kind the fleet's count and largest capacity."""

    L: float
    n_epochs: int
    orders: list[tuple[int, Order]]
    count: dict[WorkerKind, int]
    cap: dict[WorkerKind, int]


def day_inputs(wh: Warehouse, epochs: Sequence[Sequence[Order]], fleet: Sequence[Worker]) -> DayInputs:
    """The day's orders and fleet as the bounds use them (this module's and ``bound_shares``)."""
    sc = wh.scenario
    n_epochs = min(len(epochs), sc.epochs)
    return DayInputs(
        L=float(sc.epoch_minutes),
        n_epochs=n_epochs,
        orders=[(e, o) for e in range(n_epochs) for o in epochs[e]],
        count={k: sum(1 for w in fleet if w.kind is k) for k in KINDS},
        cap={k: max([w.capacity for w in fleet if w.kind is k], default=0) for k in KINDS},
    )


def idle_positions(wh: Warehouse) -> dict[tuple[int, int, float], int]:
    """Where an idle AGV can be at a decision epoch after a drop-off (F4 of docs/bound.md).

    ``(node, next node, minutes to it)`` -> the fewest epochs after the drop-off it takes to get
    there: every sequence of hold and charge actions from a drop-off, moved with the floor's own
    movement rules (:func:`app.domain.dynamics.walk`), until no new position appears.
    """
    L = float(wh.scenario.epoch_minutes)
    start = {(int(d), -1, 0.0): 0 for d in wh.layout.dropoffs}
    out = dict(start)
    frontier = list(start)
    level = 0
    while frontier:
        level += 1
        nxt = []
        for node, nn, rem in frontier:
            for charging in (False, True):
                w = walk(wh, WorkerKind.AGV, node, nn, rem, [], False, charging, 100.0, L)
                key = (int(w.node), int(w.next_node), round(float(w.to_next), 9))
                if key not in out:
                    out[key] = level
                    nxt.append(key)
        frontier = nxt
    return out


@dataclass(frozen=True)
class _Start:
    """A start state of a trip: ``start[u]`` = fewest minutes from where a worker in it can be to node ``u``."""

    name: str
    start: np.ndarray
    #: whether the trip's first route can be bounded (the worker stands on a drop-off): ``longest[u]``
    #: = the most minutes from such a start to ``u``; None: no such bound
    longest: np.ndarray | None


def _starts(wh: Warehouse, kind: WorkerKind) -> tuple[list[_Start], int]:
    """The start states of ``kind``: ``D`` (on a drop-off), ``F1..Fm`` (AGVs off the drop-off, by slots idle), ``A``.

    Returns the states and ``m`` (0 for humans).
    """
    T = wh.minutes[kind]
    drops = list(wh.layout.dropoffs)
    n = T.shape[0]
    d_start = T[drops, :].min(axis=0)
    states = [_Start("D", d_start, T[drops, :].max(axis=0))]
    m = 0
    if kind is WorkerKind.AGV and wh.layout.chargers:
        pos = idle_positions(wh)
        m = max(pos.values())
        for lvl in range(1, m + 1):
            # an AGV idle off the drop-offs for lvl epochs (at least lvl at level m) stands where those epochs of
            # hold and charge can take it: minutes from there to u = what is left of its edge + T from the edge's end
            rows = [rem + T[nn if rem > 0 else node, :] for (node, nn, rem), first in pos.items() if first <= lvl]
            dist = np.array(rows)
            states.append(_Start(f"F{lvl}", dist.min(axis=0), dist.max(axis=0)))
    states.append(_Start("A", np.zeros(n), None))
    return states, m


def _tour(T: np.ndarray, h: np.ndarray, start: np.ndarray, nodes: np.ndarray) -> np.ndarray:
    """Shortest walk per row of ``nodes`` (-1 = no order): from the start, through every node, to the drop-off."""
    k = nodes.shape[1]
    best = np.full(nodes.shape[0], np.inf)
    for perm in permutations(range(k)):
        seq = nodes[:, list(perm)]
        c = start[seq[:, 0]] + h[seq[:, -1]]
        for a, b in zip(perm, perm[1:], strict=False):
            c = c + T[nodes[:, a], nodes[:, b]]
        best = np.minimum(best, c)
    return best


def _candidate_sets(ep: np.ndarray, reach: int, cap: int) -> list[np.ndarray]:
    """Index sets (rows, ascending) of up to ``cap`` orders whose epochs lie within ``reach`` of the first's."""
    n = ep.size
    out = [np.arange(n)[:, None]]
    if cap < 2 or n < 2:
        return out
    hi = np.searchsorted(ep, ep + reach, side="right")  # orders i < j < hi[i] may share a trip with i
    cnt = np.maximum(0, hi - np.arange(n) - 1)
    first = np.repeat(np.arange(n), cnt)
    offs = np.arange(first.size) - np.repeat(np.cumsum(cnt) - cnt, cnt)
    pairs = np.stack([first, first + 1 + offs], axis=1)
    out.append(pairs)
    if cap >= 3:
        lim = hi[pairs[:, 0]]
        cnt3 = np.maximum(0, lim - pairs[:, 1] - 1)
        rows = np.repeat(np.arange(pairs.shape[0]), cnt3)
        offs3 = np.arange(rows.size) - np.repeat(np.cumsum(cnt3) - cnt3, cnt3)
        triples = np.concatenate([pairs[rows], (pairs[rows, 1] + 1 + offs3)[:, None]], axis=1)
        out.append(triples)
    return out


@dataclass
class _Columns:
    """Trip columns of one kind and start state: members (order rows), start epoch, slots occupied."""

    members: list[np.ndarray]
    epoch: np.ndarray
    occ: np.ndarray
    state: str


def _later_joins(
    T: np.ndarray, h: np.ndarray, ep: np.ndarray, sets: np.ndarray, nd: np.ndarray, e0: np.ndarray, L: float
) -> tuple[np.ndarray, np.ndarray]:
    """Per set: the fewest minutes the trip still lasts counted from its first epoch over every later arrival
    epoch (the worker still visits every order arriving from then on, then the drop-off), and the minute of
    its first join (inf: no order joins later)."""
    zero = np.zeros(T.shape[0])
    later = np.zeros(sets.shape[0])
    first_join = np.full(sets.shape[0], np.inf)
    for j in range(1, sets.shape[1]):
        ej = ep[sets[:, j]]
        joins = ej > ep[sets[:, j - 1]]
        if not joins.any():
            continue
        rest = _tour(T, h, zero, nd[:, j:])
        later = np.where(joins, np.maximum(later, (ej - e0) * L + rest), later)
        first_join = np.where(joins & np.isinf(first_join), (ej - e0) * L, first_join)
    return later, first_join


def _opening_route_runs(
    T: np.ndarray, h: np.ndarray, longest: np.ndarray, nd: np.ndarray, opening: np.ndarray, first_join: np.ndarray
) -> np.ndarray:
    """Per set: whether the route of the orders assigned at its first epoch, from the farthest start of the
    state, still runs at the first join (F5); sets without a later join pass."""
    size = nd.shape[1]
    lens = np.full(nd.shape[0], np.inf)
    n_open = opening.sum(axis=1)
    for k in range(1, size):
        rows = np.flatnonzero(n_open == k)
        if rows.size:
            lens[rows] = _tour(T, h, longest, nd[rows, :k])
    return ~(np.isfinite(first_join) & (lens <= first_join + _TOL))


def _kind_columns(
    wh: Warehouse, kind: WorkerKind, ep: np.ndarray, nodes: np.ndarray, deadline: np.ndarray, cap: int
) -> tuple[list[_Columns], int]:
    """Every feasible trip of ``kind`` (sets of <= ``cap`` orders, row indices into the arrays), per start state."""
    sc = wh.scenario
    L = float(sc.epoch_minutes)
    T = wh.minutes[kind]
    h = wh.to_dropoff_minutes[kind]
    states, m = _starts(wh, kind)
    G = float((deadline - ep * L).max()) if ep.size else 0.0
    reach = max(0, math.ceil(G / L - _TOL))
    day_end = sc.horizon_minutes + sc.semantics.day_end if sc.semantics.dropoff_before_day_end else np.inf
    per_state: dict[str, list[tuple[np.ndarray, np.ndarray, np.ndarray]]] = {s.name: [] for s in states}
    for sets in _candidate_sets(ep, reach, cap):
        if sets.size == 0:
            continue
        e0 = ep[sets[:, 0]]
        s0 = e0 * L
        due = deadline[sets].min(axis=1)
        nd = nodes[sets]
        later, first_join = _later_joins(T, h, ep, sets, nd, e0, L)
        opening = ep[sets] == e0[:, None]
        for st in states:
            dur = np.maximum(_tour(T, h, st.start, nd), later)
            ok = s0 + dur <= due + _TOL
            if day_end < np.inf:
                ok &= s0 + dur < day_end - _TOL
            if st.longest is not None and sets.shape[1] > 1:
                ok &= _opening_route_runs(T, h, st.longest, nd, opening, first_join)
            idx = np.flatnonzero(ok)
            if idx.size:
                occ = np.maximum(1, np.ceil(dur[idx] / L - _TOL)).astype(np.int64)
                per_state[st.name].append((sets[idx], e0[idx], occ))
    return [_gathered(st.name, per_state[st.name]) for st in states if per_state[st.name]], m


def _gathered(state: str, parts: list[tuple[np.ndarray, np.ndarray, np.ndarray]]) -> _Columns:
    """The columns of one start state from its (sets, epochs, slots) parts, one part per set size."""
    return _Columns(
        [p[0] for p in parts], np.concatenate([p[1] for p in parts]), np.concatenate([p[2] for p in parts]), state
    )


@dataclass
class _Pool:
    """Every candidate trip of one kind, flat: order rows (-1 padded), size, start epoch, slots, start state."""

    members: np.ndarray
    size: np.ndarray
    epoch: np.ndarray
    occ: np.ndarray
    state: list[str]
    state_of: np.ndarray


def _pool(cols: list[_Columns], rows: np.ndarray, width: int) -> _Pool:
    mem, size, epoch, occ, st = [], [], [], [], []
    names = [c.state for c in cols]
    for i, c in enumerate(cols):
        for part in c.members:
            pad = np.full((part.shape[0], width), -1, dtype=np.int64)
            pad[:, : part.shape[1]] = rows[part]
            mem.append(pad)
            size.append(np.full(part.shape[0], part.shape[1], dtype=np.int64))
        epoch.append(c.epoch)
        occ.append(c.occ)
        st.append(np.full(c.epoch.size, i, dtype=np.int64))
    if not mem:
        z = np.zeros(0, dtype=np.int64)
        return _Pool(np.zeros((0, width), dtype=np.int64), z, z, z, names, z)
    return _Pool(
        np.concatenate(mem), np.concatenate(size), np.concatenate(epoch), np.concatenate(occ), names, np.concatenate(st)
    )


@dataclass
class _KindLP:
    """One worker kind's part of the bound's LP: its candidate trips, its flow rows per (state, boundary) and
    how many boundaries they span."""

    pool: _Pool
    flow: dict[tuple[str, int], pywraplp.Constraint]
    n_b: int


def _arc(solver: pywraplp.Solver, flow: dict, frm: str, to: str, t: int) -> pywraplp.Variable:
    """An idle arc: tokens in state ``frm`` at boundary ``t`` that are in ``to`` at ``t + 1``."""
    v = solver.NumVar(0.0, solver.infinity(), "")
    flow[(frm, t)].SetCoefficient(v, -1.0)
    if (to, t + 1) in flow:
        flow[(to, t + 1)].SetCoefficient(v, 1.0)
    return v


def _flow_rows(solver: pywraplp.Solver, m: int, n_b: int, tokens: int) -> dict[tuple[str, int], pywraplp.Constraint]:
    """Flow rows per (state, boundary): inflow - outflow == 0; at boundary 0 of ``A`` the kind's tokens flow in."""
    names = ["D", *[f"F{i}" for i in range(1, m + 1)], "A"]
    flow = {(s, t): solver.Constraint(0.0, 0.0) for s in names for t in range(n_b)}
    flow[("A", 0)].SetBounds(-float(tokens), -float(tokens))
    return flow


def _idle_arcs(
    solver: pywraplp.Solver, wh: Warehouse, kind: WorkerKind, flow: dict, m: int, n_b: int
) -> list[list[tuple[pywraplp.Variable, float]]]:
    """The idle arcs of every boundary; returns per boundary the AGV arcs that may charge and their most
    charging minutes per token (F6)."""
    L = float(wh.scenario.epoch_minutes)
    inf = solver.infinity()
    chargers = set(wh.layout.chargers)
    drop_charges = any(d in chargers for d in wh.layout.dropoffs)
    charge_terms: list[list[tuple[pywraplp.Variable, float]]] = [[] for _ in range(n_b)]
    is_agv = kind is WorkerKind.AGV
    c_min = float(wh.to_charger_minutes[WorkerKind.AGV][list(wh.layout.dropoffs)].min()) if is_agv else 0.0
    for t in range(n_b):  # the arcs of the last boundary lead nowhere: the tokens end there
        hold = _arc(solver, flow, "D", "D", t)
        if is_agv and drop_charges:
            charge_terms[t].append((hold, L))
        a_hold = _arc(solver, flow, "A", "A", t)
        if is_agv:
            charge_terms[t].append((a_hold, L))
        for to in ("D", *([f"F{m}"] if m else [])):
            v = solver.NumVar(0.0, inf, "")  # an initial worker counted as standing there (a relaxation)
            flow[("A", t)].SetCoefficient(v, -1.0)
            flow[(to, t)].SetCoefficient(v, 1.0)
        if m:
            go = _arc(solver, flow, "D", "F1", t)  # a charge mission leaves the drop-off
            charge_terms[t].append((go, min(L, max(0.0, L - c_min))))
            for lvl in range(1, m + 1):
                v = _arc(solver, flow, f"F{lvl}", f"F{min(lvl + 1, m)}", t)
                charge_terms[t].append((v, min(L, max(0.0, (lvl + 1) * L - c_min))))
    return charge_terms


def _battery_rows(
    solver: pywraplp.Solver,
    wh: Warehouse,
    charge_terms: list[list[tuple[pywraplp.Variable, float]]],
    n_a: int,
    battery: float,
) -> None:
    """The AGV fleet's summed battery per boundary, from ``battery`` (F6): charging minutes only on the arcs
    that may charge, ``b <= b_prev - drain * L * N + (drain + rate) * cm``, ``0 <= b <= 100 N``."""
    sc = wh.scenario
    L = float(sc.epoch_minutes)
    inf = solver.infinity()
    b_prev: float | pywraplp.Variable = battery
    for terms in charge_terms:
        cm = solver.NumVar(0.0, n_a * L, "")
        ct = solver.Constraint(-inf, 0.0)  # charging minutes only where an AGV can charge
        ct.SetCoefficient(cm, 1.0)
        for v, w in terms:
            if w > 0:
                ct.SetCoefficient(v, -w)
        b = solver.NumVar(0.0, 100.0 * n_a, "")
        bt = solver.Constraint(-inf, -sc.battery_drain * L * n_a)
        bt.SetCoefficient(b, 1.0)
        bt.SetCoefficient(cm, -(sc.battery_drain + sc.charge_rate))
        if isinstance(b_prev, float):
            bt.SetBounds(-inf, b_prev - sc.battery_drain * L * n_a)
        else:
            bt.SetCoefficient(b_prev, -1.0)
        b_prev = b


def _kind_lp(
    solver: pywraplp.Solver,
    wh: Warehouse,
    fleet: Sequence[Worker],
    d: DayInputs,
    kind: WorkerKind,
    arrays: tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray],
    served: np.ndarray,
) -> _KindLP:
    """The trips, flow rows, idle arcs and (AGVs) battery rows of one kind; marks in ``served`` the orders
    some trip of it can fill."""
    ep, nodes, deadline, human_only = arrays
    rows = np.flatnonzero(~human_only) if kind is WorkerKind.AGV else np.arange(len(d.orders))
    cols, m = _kind_columns(wh, kind, ep[rows], nodes[rows], deadline[rows], d.cap[kind])
    pool = _pool(cols, rows, d.cap[kind])
    served[pool.members[pool.members >= 0]] = True
    n_b = max(int((pool.epoch + pool.occ).max()) if pool.size.size else 0, d.n_epochs) + 1
    flow = _flow_rows(solver, m, n_b, d.count[kind])
    charge_terms = _idle_arcs(solver, wh, kind, flow, m, n_b)
    if kind is WorkerKind.AGV:
        battery = float(sum(min(100.0, w.battery) for w in fleet if w.kind is kind))
        _battery_rows(solver, wh, charge_terms, d.count[kind], battery)
    return _KindLP(pool, flow, n_b)


def _add_trips(solver: pywraplp.Solver, cover: list[pywraplp.Constraint], k: _KindLP, idx: np.ndarray) -> None:
    """Add the trips ``idx`` of the pool as columns: their orders to the objective and the cover rows, a token
    taken from their start state at their epoch and given back on the drop-off ``occ`` boundaries later."""
    pool, flow = k.pool, k.flow
    inf = solver.infinity()
    objective = solver.Objective()
    for j in idx.tolist():
        v = solver.NumVar(0.0, inf, "")
        objective.SetCoefficient(v, float(pool.size[j]))
        for g in pool.members[j, : pool.size[j]].tolist():
            cover[g].SetCoefficient(v, 1.0)
        e0 = int(pool.epoch[j])
        flow[(pool.state[pool.state_of[j]], e0)].SetCoefficient(v, -1.0)
        back = e0 + int(pool.occ[j])
        if back < k.n_b:
            flow[("D", back)].SetCoefficient(v, 1.0)


def _priced(k: _KindLP, take: np.ndarray, pi: np.ndarray, batch: int) -> np.ndarray:
    """The trips not yet in the LP whose reduced cost exceeds ``_RC_TOL``, the best ``batch`` of them."""
    if not take.size:
        return np.zeros(0, dtype=np.int64)
    pool, flow, n_b = k.pool, k.flow, k.n_b
    phi = {s: np.array([flow[(s, t)].dual_value() for t in range(n_b)] + [0.0]) for s in {s for s, _ in flow}}
    back = np.minimum(pool.epoch + pool.occ, n_b)
    phi_start = np.zeros(pool.size.size)
    for i, s in enumerate(pool.state):
        sel = pool.state_of == i
        phi_start[sel] = phi[s][pool.epoch[sel]]
    rc = pool.size - pi[pool.members].sum(axis=1) + phi_start - phi["D"][back]
    rc[take] = -np.inf
    cand = np.flatnonzero(rc > _RC_TOL)
    if cand.size > batch:
        cand = cand[np.argsort(-rc[cand], kind="stable")[:batch]]
    return cand


def _solve(
    solver: pywraplp.Solver,
    cover: list[pywraplp.Constraint],
    kinds: list[_KindLP],
    generate: bool,
    batch: int,
    day: int,
) -> int:
    """Solve the LP, by column generation (singles first, then every trip whose reduced cost is positive, until
    none is) or with every trip from the start; returns the columns it holds."""
    used = []
    for k in kinds:
        take = k.pool.size == 1 if generate else np.ones(k.pool.size.size, dtype=bool)
        _add_trips(solver, cover, k, np.flatnonzero(take))
        used.append(take)
    solver.Objective().SetMaximization()
    while True:
        status = solver.Solve()
        if status != pywraplp.Solver.OPTIMAL:
            raise RuntimeError(f"day {day}: the bound LP did not solve to optimality (status {status})")
        pi = np.array([c.dual_value() for c in cover] + [0.0])  # index -1 (padding) reads 0
        picks = [_priced(k, take, pi, batch) for k, take in zip(kinds, used, strict=True)]
        added = 0
        for k, take, cand in zip(kinds, used, picks, strict=True):
            _add_trips(solver, cover, k, cand)
            take[cand] = True
            added += cand.size
        if not added:
            break
    return int(sum(int(t.sum()) for t in used))


def day_bound(
    wh: Warehouse,
    epochs: Sequence[Sequence[Order]],
    fleet: Sequence[Worker],
    *,
    day: int = 0,
    generate: bool = True,
    batch: int = 3000,
) -> DayBound:
    """Upper bound on the orders any policy fills on this day (docs/bound.md).

    ``generate``: price the multi-order trips in by column generation (the default; the LP
    optimum is the same as with every column from the start, ``generate=False``, only
    faster); ``batch``: the most columns added per kind and round.
    """
    t0 = time.perf_counter()
    d = day_inputs(wh, epochs, fleet)
    seen = len(d.orders)
    if seen == 0:
        return DayBound(day, 0, 0, 0.0, 0, time.perf_counter() - t0)
    if max(d.cap.values()) > BOUND_MAX_CAPACITY:
        raise ValueError(
            f"the bound enumerates trips of at most {BOUND_MAX_CAPACITY} orders; capacity {max(d.cap.values())} given"
        )
    arrays = (
        np.array([e for e, _ in d.orders], dtype=np.int64),
        np.array([o.node for _, o in d.orders], dtype=np.int64),
        np.array([o.deadline for _, o in d.orders], dtype=np.float64),
        np.array([o.human_only for _, o in d.orders], dtype=bool),
    )
    solver = pywraplp.Solver.CreateSolver("GLOP")
    cover = [solver.Constraint(-solver.infinity(), 1.0) for _ in d.orders]
    served = np.zeros(seen, dtype=bool)
    kinds = [_kind_lp(solver, wh, fleet, d, k, arrays, served) for k in KINDS if d.count[k]]
    n_cols = _solve(solver, cover, kinds, generate, batch, day)
    lp = float(solver.Objective().Value())
    # no column left out has a reduced cost above _RC_TOL, and the trips of a solution number at most
    # the orders seen (each covers one at least): the LP over every column is below lp + _RC_TOL * seen
    bound = int(math.floor(lp + _RC_TOL * seen + 1e-6))
    return DayBound(day, seen, bound, lp, int((~served).sum()), time.perf_counter() - t0, n_cols)
