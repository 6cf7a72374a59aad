"""DOCSTRING PLACEHOLDER (written below once the model is settled)."""

from __future__ import annotations

import math
import time
from collections.abc import Sequence
from dataclasses import dataclass
from itertools import permutations

import numpy as np
from ortools.linear_solver import pywraplp

from app.domain.model import Order, Worker, WorkerKind
from app.domain.warehouse import Warehouse

KINDS = (WorkerKind.HUMAN, WorkerKind.AGV)
#: the largest capacity whose trips are enumerated as columns (sets of up to this many orders)
MAX_CAPACITY = 3
_TOL = 1e-9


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


def idle_nodes(wh: Warehouse, kind: WorkerKind) -> list[int]:
    """``Q_k``: where an idle worker of ``kind`` can stand after a drop-off (F5 of the module docstring)."""
    drops = list(wh.layout.dropoffs)
    if kind is WorkerKind.HUMAN or not wh.layout.chargers:
        return drops
    nh = wh.next_hop_list
    out = set(drops)
    todo = list(drops)
    while todo:  # every node a charge mission can reach from a node already reachable
        u = todo.pop()
        target = wh.charger_for(u)
        v = u
        while v != target:
            v = nh[v][target]
            if v not in out:
                out.add(v)
                todo.append(v)
    return sorted(out)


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
        q = [p for p in idle_nodes(wh, kind) if p not in set(drops)]
        if q:
            L = float(wh.scenario.epoch_minutes)
            back = d_start[q]  # minutes a charge mission travels from a drop-off to p, at least
            m = max(1, math.ceil(float(back.max()) / L - _TOL))
            for lvl in range(1, m + 1):
                # an AGV idle off the drop-off for lvl slots has travelled at most lvl * L minutes: it stands on a
                # node p with back[p] <= lvl * L, or is on an edge towards p, back[p] - lvl * L minutes short of it
                lag = np.maximum(0.0, back - lvl * L)
                st = np.minimum(d_start, (lag[:, None] + T[q, :]).min(axis=0))
                states.append(_Start(f"F{lvl}", st, None))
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


def _kind_columns(
    wh: Warehouse, kind: WorkerKind, ep: np.ndarray, nodes: np.ndarray, deadline: np.ndarray, cap: int
) -> tuple[list[_Columns], int]:
    """Every feasible trip of ``kind`` (sets of <= ``cap`` orders, row indices into the arrays), per start state."""
    sc = wh.scenario
    L = float(sc.epoch_minutes)
    T = wh.minutes[kind]
    h = wh.to_dropoff_minutes[kind]
    states, m = _starts(wh, kind)
    zero = np.zeros(T.shape[0])
    G = float((deadline - ep * L).max()) if ep.size else 0.0
    reach = max(0, math.ceil(G / L - _TOL))
    day_end = sc.horizon_minutes + sc.semantics.day_end if sc.semantics.dropoff_before_day_end else np.inf
    per_state: dict[str, list[tuple[np.ndarray, np.ndarray, np.ndarray]]] = {s.name: [] for s in states}
    for sets in _candidate_sets(ep, reach, cap):
        if sets.size == 0:
            continue
        size = sets.shape[1]
        e0 = ep[sets[:, 0]]
        s0 = e0 * L
        due = deadline[sets].min(axis=1)
        nd = nodes[sets]
        # after each later arrival epoch the worker still visits every order arriving from then on, then the drop-off
        later = np.zeros(sets.shape[0])
        first_join = np.full(sets.shape[0], np.inf)
        for j in range(1, size):
            ej = ep[sets[:, j]]
            joins = ej > ep[sets[:, j - 1]]
            if not joins.any():
                continue
            rest = _tour(T, h, zero, nd[:, j:])
            later = np.where(joins, np.maximum(later, (ej - e0) * L + rest), later)
            first_join = np.where(joins & np.isinf(first_join), (ej - e0) * L, first_join)
        # the route of the orders assigned at the first epoch, from a drop-off: must still run at the first join
        opening = ep[sets] == e0[:, None]
        for st in states:
            dur = np.maximum(_tour(T, h, st.start, nd), later)
            ok = s0 + dur <= due + _TOL
            if day_end < np.inf:
                ok &= s0 + dur < day_end - _TOL
            if st.longest is not None and size > 1:
                lens = np.full(sets.shape[0], np.inf)
                n_open = opening.sum(axis=1)
                for k in range(1, size):
                    rows = np.flatnonzero(n_open == k)
                    if rows.size:
                        lens[rows] = _tour(T, h, st.longest, nd[rows, :k])
                ok &= ~(np.isfinite(first_join) & (lens <= first_join + _TOL))
            idx = np.flatnonzero(ok)
            if idx.size:
                occ = np.maximum(1, np.ceil(dur[idx] / L - _TOL)).astype(np.int64)
                per_state[st.name].append((sets[idx], e0[idx], occ))
    out = []
    for st in states:
        parts = per_state[st.name]
        if not parts:
            continue
        out.append(
            _Columns(
                [p[0] for p in parts],
                np.concatenate([p[1] for p in parts]),
                np.concatenate([p[2] for p in parts]),
                st.name,
            )
        )
    return out, m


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
    return _Pool(np.concatenate(mem), np.concatenate(size), np.concatenate(epoch), np.concatenate(occ), names, np.concatenate(st))


def day_bound(
    wh: Warehouse,
    epochs: Sequence[Sequence[Order]],
    fleet: Sequence[Worker],
    *,
    day: int = 0,
    tolerance: float = 1e-7,
    solver_name: str = "CLP",
    batch: int = 50000,
) -> DayBound:
    """Upper bound on the orders any policy fills on this day (see the module docstring)."""
    t0 = time.perf_counter()
    sc = wh.scenario
    L = float(sc.epoch_minutes)
    n_epochs = min(len(epochs), sc.epochs)
    orders = [(e, o) for e in range(n_epochs) for o in epochs[e]]
    seen = len(orders)
    if seen == 0:
        return DayBound(day, 0, 0, 0.0, 0, time.perf_counter() - t0)
    count = {k: sum(1 for w in fleet if w.kind is k) for k in KINDS}
    cap = {k: max([w.capacity for w in fleet if w.kind is k], default=0) for k in KINDS}
    if max(cap.values()) > MAX_CAPACITY:
        raise ValueError(f"the bound enumerates trips of at most {MAX_CAPACITY} orders; capacity {max(cap.values())} given")
    ep = np.array([e for e, _ in orders], dtype=np.int64)
    nodes = np.array([o.node for _, o in orders], dtype=np.int64)
    deadline = np.array([o.deadline for _, o in orders], dtype=np.float64)
    human_only = np.array([o.human_only for _, o in orders], dtype=bool)

    solver = pywraplp.Solver.CreateSolver(solver_name)
    solver.SuppressOutput()
    inf = solver.infinity()
    cover = [solver.Constraint(-inf, 1.0) for _ in orders]
    objective = solver.Objective()
    served = np.zeros(seen, dtype=bool)
    chargers = set(wh.layout.chargers)
    drop_charges = any(d in chargers for d in wh.layout.dropoffs)
    pools: list[tuple[_Pool, dict[tuple[str, int], pywraplp.Constraint], int]] = []
    for kind in KINDS:
        if count[kind] == 0:
            continue
        rows = np.flatnonzero(~human_only) if kind is WorkerKind.AGV else np.arange(seen)
        cols, m = _kind_columns(wh, kind, ep[rows], nodes[rows], deadline[rows], cap[kind])
        pool = _pool(cols, rows, cap[kind])
        served[pool.members[pool.members >= 0]] = True
        n_b = max(int((pool.epoch + pool.occ).max()) if pool.size.size else 0, n_epochs) + 1
        names = ["D", *[f"F{i}" for i in range(1, m + 1)], "A"]
        # flow rows: (state, boundary): inflow - outflow == 0 (boundary 0 of A: N_k tokens flow in)
        flow = {(s, t): solver.Constraint(0.0, 0.0) for s in names for t in range(n_b)}
        flow[("A", 0)].SetBounds(-float(count[kind]), -float(count[kind]))

        def arc(frm: str, to: str, t: int, flow: dict = flow) -> pywraplp.Variable:
            v = solver.NumVar(0.0, inf, "")
            flow[(frm, t)].SetCoefficient(v, -1.0)
            if (to, t + 1) in flow:
                flow[(to, t + 1)].SetCoefficient(v, 1.0)
            return v

        charge_terms: list[list[tuple[pywraplp.Variable, float]]] = [[] for _ in range(n_b)]
        is_agv = kind is WorkerKind.AGV
        c_min = float(wh.to_charger_minutes[WorkerKind.AGV][list(wh.layout.dropoffs)].min()) if is_agv else 0.0
        for t in range(n_b):  # the arcs of the last boundary lead nowhere: the tokens end there
            hold = arc("D", "D", t)
            if is_agv and drop_charges:
                charge_terms[t].append((hold, L))
            a_hold = arc("A", "A", t)
            if is_agv:
                charge_terms[t].append((a_hold, L))
            for to in ("D", *([f"F{m}"] if m else [])):
                v = solver.NumVar(0.0, inf, "")  # an initial worker counted as standing there (a relaxation)
                flow[("A", t)].SetCoefficient(v, -1.0)
                flow[(to, t)].SetCoefficient(v, 1.0)
            if m:
                go = arc("D", "F1", t)  # a charge mission leaves the drop-off
                charge_terms[t].append((go, min(L, max(0.0, L - c_min))))
                for lvl in range(1, m + 1):
                    v = arc(f"F{lvl}", f"F{min(lvl + 1, m)}", t)
                    charge_terms[t].append((v, min(L, max(0.0, (lvl + 1) * L - c_min))))
        if is_agv:
            n_a = count[kind]
            b_prev: float | pywraplp.Variable = float(sum(min(100.0, w.battery) for w in fleet if w.kind is kind))
            for t in range(n_b):
                cm = solver.NumVar(0.0, n_a * L, "")
                ct = solver.Constraint(-inf, 0.0)  # charging minutes only where an AGV can charge
                ct.SetCoefficient(cm, 1.0)
                for v, w in charge_terms[t]:
                    if w > 0:
                        ct.SetCoefficient(v, -w)
                b = solver.NumVar(0.0, 100.0 * n_a, "")
                # b <= b_prev - drain * L * N + (drain + rate) * cm
                bt = solver.Constraint(-inf, -sc.battery_drain * L * n_a)
                bt.SetCoefficient(b, 1.0)
                bt.SetCoefficient(cm, -(sc.battery_drain + sc.charge_rate))
                if isinstance(b_prev, float):
                    bt.SetBounds(-inf, b_prev - sc.battery_drain * L * n_a)
                else:
                    bt.SetCoefficient(b_prev, -1.0)
                b_prev = b
        pools.append((pool, flow, n_b))

    def add(pool: _Pool, flow: dict, n_b: int, idx: np.ndarray) -> None:
        for j in idx.tolist():
            v = solver.NumVar(0.0, inf, "")
            objective.SetCoefficient(v, float(pool.size[j]))
            for g in pool.members[j, : pool.size[j]].tolist():
                cover[g].SetCoefficient(v, 1.0)
            e0 = int(pool.epoch[j])
            flow[(pool.state[pool.state_of[j]], e0)].SetCoefficient(v, -1.0)
            back = e0 + int(pool.occ[j])
            if back < n_b:
                flow[("D", back)].SetCoefficient(v, 1.0)

    # column generation: singles first, then every trip whose reduced cost is positive, until none is
    used = []
    for pool, flow, n_b in pools:
        take = pool.size == 1
        add(pool, flow, n_b, np.flatnonzero(take))
        used.append(take)
    objective.SetMaximization()
    n_cols = 0
    rounds = 0
    while True:
        status = solver.Solve()
        rounds += 1
        if status != pywraplp.Solver.OPTIMAL:
            raise RuntimeError(f"day {day}: the bound LP did not solve to optimality (status {status})")
        pi = np.array([c.dual_value() for c in cover] + [0.0])  # index -1 (padding) reads 0
        picks = []
        for (pool, flow, n_b), take in zip(pools, used, strict=True):
            if not take.size:
                picks.append(np.zeros(0, dtype=np.int64))
                continue
            phi = {s: np.array([flow[(s, t)].dual_value() for t in range(n_b)] + [0.0]) for s in {s for s, _ in flow}}
            back = np.minimum(pool.epoch + pool.occ, n_b)
            phi_start = np.zeros(pool.size.size)
            for i, s in enumerate(pool.state):
                sel = pool.state_of == i
                phi_start[sel] = phi[s][pool.epoch[sel]]
            rc = pool.size - pi[pool.members].sum(axis=1) + phi_start - phi["D"][back]
            rc[take] = -np.inf
            cand = np.flatnonzero(rc > tolerance)
            if cand.size > batch:
                cand = cand[np.argsort(-rc[cand], kind="stable")[:batch]]
            picks.append(cand)
        added = 0
        for (pool, flow, n_b), take, cand in zip(pools, used, picks, strict=True):
            add(pool, flow, n_b, cand)
            take[cand] = True
            added += cand.size
        if not added:
            break
    n_cols = int(sum(int(t.sum()) for t in used))
    lp = float(objective.Value())
    return DayBound(day, seen, int(math.floor(lp + 1e-6)), lp, int((~served).sum()), time.perf_counter() - t0, n_cols)
