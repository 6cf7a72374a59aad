"""An upper bound on the orders any policy can fill on a day whose arrivals are all known.

:func:`day_bound` solves a linear relaxation of the whole day in which each worker's day is
a sequence of *trips* (the orders it delivers at one drop-off), each trip a column: a set of
at most ``c_k`` orders with the fewest whole epochs a worker of kind ``k`` needs for it,
packed by a flow of workers over the decision epochs, with the AGVs' charging and battery.
The LP optimum, rounded down, is the bound: no policy, however clairvoyant, fills more
orders on that day under the project's floor dynamics (:mod:`app.domain.dynamics`,
:mod:`app.domain.feasibility`). The LP is solved exactly by column generation (GLOP);
a generated baseline day takes about 6.5 s of CPU (19 s where humans carry three
orders), ``benchmarks/bound.py``. The looser relaxation it replaces (per-order
trip shares, ``lp-v2``) is :mod:`sim_client.bound_shares`.

Notation: epoch ``e`` starts at minute ``e L``; order ``o`` is offered at epoch ``e_o`` at
pick-up node ``n_o`` with deadline ``D_o``. Kind ``k`` (humans, AGVs) has ``N_k`` workers of
capacity ``c_k``, travel minutes ``T_k`` (shortest paths) and ``h_k(u)`` = minutes from
``u`` to the drop-off nearest to it. For a start vector ``st`` (minutes to each node) and a
set ``S``, ``tour(st, S)`` = the shortest walk from the start through every node of ``S`` and
on to the drop-off: ``min over orders of S's nodes of st[first] + T_k legs + h_k[last]``.

Facts of the dynamics the bound rests on (each is how the simulator works):

F1. An order is offered only at its own epoch and is filled only if it is assigned then, to
    one worker, for good (:func:`sim_client.simulator.simulate_day`; unassigned orders are
    lost). A batch is accepted only if it fits the worker's free capacity, holds no human-only
    order for an AGV and its route (every pending pick-up, then the drop-off) meets every
    deadline of the orders pending and on board, and, with the day-end rule, ends before the
    horizon + 1 (:func:`~app.policies.base.validate_decision` re-plans every batch with
    :func:`~app.domain.feasibility.plan_route`). The worker then follows that route
    (:func:`~app.domain.dynamics.walk`; picking every order waiting at a node only shortens
    it), so every order assigned is delivered by its deadline: the orders filled are the
    orders assigned.
F2. A worker drops off only when nothing is left to pick, and then drops everything on board
    (:func:`~app.domain.dynamics.walk`). So cut a worker's day at its drop-offs into trips:
    trip ``j`` delivers the set ``S_j`` of the orders assigned to it from its first
    assignment at minute ``s_j`` to its drop-off at ``T_j``. All of ``S_j`` is on the worker
    before ``T_j``, so ``|S_j| <= c_k``; ``s_j`` is the epoch of ``S_j``'s earliest order
    (``e_j``); every later order of ``S_j`` is assigned at its own epoch, before ``T_j``.
F3. One action per worker and epoch, and a new trip starts only when the worker is idle
    (its first assignment after a drop-off): ``s_{j+1} >= max(s_j + L, ceil(T_j / L) L)``, so
    trip ``j`` keeps its worker from every other trip for ``occ_j = max(1, ceil((T_j - s_j) / L))``
    whole epochs from ``e_j`` on.
F4. Workers move only as their plans say (:func:`~app.domain.dynamics.apply_action`): an idle
    worker that holds stays where it stands; the only other idle action is an AGV's charge
    mission, which takes it along the next-hop path to its nearest charger
    (:meth:`~app.domain.warehouse.Warehouse.charger_for`) and charges it there. After a drop-off
    a human stands on that drop-off until its next trip. An AGV stands on it, or, once sent on
    charge missions, is in one of the positions (node, next node, minutes left on the edge) that
    epochs of hold and charge reach from a drop-off under the movement rules, no sooner than the
    fewest epochs that takes (:func:`idle_positions` replays every such sequence with
    :func:`~app.domain.dynamics.walk`); nothing but a trip takes it back to a drop-off. Before
    its first trip a worker stands where the day found it (or, an AGV, where charge missions
    took it).
F5. During trip ``j`` the worker walks from its start through every node of ``S_j`` to a
    drop-off, so ``T_j - s_j >= tour(st, S_j)`` for its start; and after each later epoch
    ``e'`` of the trip it still walks from where it is through the nodes of the orders
    assigned at or after ``e'`` to a drop-off: ``T_j - s_j >= (e' - e_j) L + tour(0, those)``.
    A worker that starts on a drop-off or an idle position follows the shortest route of its
    first batch (:func:`~app.domain.feasibility.plan_route`) and, unless an order joins first,
    drops off after at most ``tour(longest, opening orders)`` minutes (``longest[u]`` = the most
    minutes from such a start to ``u``): a later order joins only before then.
F6. An AGV's battery falls by ``drain`` %/min except while charging, when it gains
    ``rate - drain`` net per minute (capped at 100). It charges only on a charge mission
    standing on a charger: never during a trip, never between a drop-off and the next epoch,
    and not in the first ``c_min`` minutes of a mission (``c_min`` = the fewest minutes from a
    drop-off to a charger) unless a drop-off is a charger. The battery rule
    (:mod:`app.domain.feasibility`) keeps every battery at or above 0.

The relaxation, per kind ``k``: a flow of ``N_k`` tokens (workers) over the epoch boundaries
``t = 0, 1, ...`` (one slot = one epoch). A token is idle in state ``D`` (on a drop-off),
``F1 .. Fm`` (an AGV idle off the drop-offs for 1, .., ``m`` or more slots since it left one,
``m`` = the most epochs :func:`idle_positions` needs to reach a position) or ``A`` (before its first trip; all ``N_k`` tokens start there),
or busy in a trip. A trip column (a set ``S`` of ``<= c_k`` orders the kind may take, whose
epochs lie within ``ceil(G / L)`` of the first's, ``G`` = the longest window) takes a token
from state ``sigma`` at boundary ``e = min e_o`` and gives it back in ``D`` at ``e + occ``, where
``occ = max(1, ceil(dur / L))`` and ``dur = max(tour(st_sigma, S), max over later epochs e' of
(e' - e) L + tour(0, orders from e' on))`` (F3, F5); it exists only if ``e L + dur`` meets every
deadline of ``S`` (and the day's end with that rule), and, from ``D`` or ``Fl``, if the opening
orders' route can still run at the first join (F5). Start vectors (F4): ``D``: from the nearest
drop-off (``longest``: the farthest); ``Fl``: the least (``longest``: the most) over the positions
reachable within ``l`` epochs of minutes left on the edge plus ``T`` from its end; ``A``: 0
(anywhere). Idle arcs per slot: ``D -> D``, ``D -> F1`` (a charge
mission leaves), ``Fl -> F(l+1)``, ``Fm -> Fm``, ``A -> A``, and, as relaxations, ``A -> D`` and
``A -> Fm`` at any boundary. Each order is covered at most once. AGV charging minutes per slot
are at most ``L`` per token on ``Fm -> Fm`` or ``A -> A`` (or ``D -> D`` where a drop-off is a
charger), ``max(0, (l + 1) L - c_min)`` (at most ``L``) per token on ``Fl -> F(l+1)`` and
``max(0, L - c_min)`` per token leaving ``D`` (F6); the fleet's summed battery follows
``b_t <= b_{t-1} - drain L N_A + (drain + rate) C_t``, ``0 <= b_t <= 100 N_A``, from the fleet's
starting batteries. The objective is the orders of all trips.

Why it bounds every policy: take any day the simulator can play. By F2-F5 every trip of every
worker is a column (its set, its start state and epoch; its true duration is at least ``dur``,
so it is back in ``D`` no later than the column says, F3), one token per worker follows its
trips and idle spells through the states (an AGV counted in ``Fl`` stands on a position
reachable within ``l`` epochs; the charging it does fits the arc caps, F6), each order in
at most one trip (F1), and the orders of the trips are the orders filled (F1): a feasible LP
point whose objective is that day's orders filled. So the LP optimum, and its floor, bound them.
Column generation starts from the one-order trips and adds every trip whose reduced cost
exceeds ``1e-7`` until none does; the optimum over every column is then below
``lp + 1e-7 * seen`` (a solution has at most ``seen`` trips), which the rounding allows for.

What it leaves out (its slack): the LP is fractional (half trips, half tokens); an AGV off the
drop-offs starts from the best position it could have reached, and a charge visit costs no
more than its first slot; the battery is summed over the fleet; a later join is checked only
against the remaining tour (and, from a drop-off or an idle position, against the first join); first trips start
anywhere. It catches what the old per-order shares missed: tours of two or three orders cost
their full length, every trip is rounded up to whole epochs, workers wait on the drop-off for
the next epoch, and each worker does one trip at a time. Tests: tests/paper/test_bound.py
(exhaustive optima on tiny days, every policy on real days, the old bound).

Both semantics presets of :mod:`app.domain.semantics` keep F1-F6 (the ``authors`` rules pick
every order waiting at a node, continue onto the next edge of a path at an epoch's end and
count nothing dropped off after the day: none moves an idle worker, and the day-end rule is a
column filter). Rules with repositioning moves (idle workers sent elsewhere) would break F4.
Capacities above :data:`MAX_CAPACITY` (3) are refused: their columns are not enumerated.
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
#: the largest capacity whose trips are enumerated as columns (sets of up to this many orders)
MAX_CAPACITY = 3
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
    """Where an idle AGV can be at a decision epoch after a drop-off (F4 of the module docstring).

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
    generate: bool = True,
    batch: int = 3000,
) -> DayBound:
    """Upper bound on the orders any policy fills on this day (see the module docstring).

    ``generate``: price the multi-order trips in by column generation (the default; the LP
    optimum is the same as with every column from the start, ``generate=False``, only
    faster); ``batch``: the most columns added per kind and round.
    """
    t0 = time.perf_counter()
    sc = wh.scenario
    d = day_inputs(wh, epochs, fleet)
    L, n_epochs, orders, count, cap = d.L, d.n_epochs, d.orders, d.count, d.cap
    seen = len(orders)
    if seen == 0:
        return DayBound(day, 0, 0, 0.0, 0, time.perf_counter() - t0)
    if max(cap.values()) > MAX_CAPACITY:
        raise ValueError(f"the bound enumerates trips of at most {MAX_CAPACITY} orders; capacity {max(cap.values())} given")
    ep = np.array([e for e, _ in orders], dtype=np.int64)
    nodes = np.array([o.node for _, o in orders], dtype=np.int64)
    deadline = np.array([o.deadline for _, o in orders], dtype=np.float64)
    human_only = np.array([o.human_only for _, o in orders], dtype=bool)

    solver = pywraplp.Solver.CreateSolver("GLOP")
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
        take = pool.size == 1 if generate else np.ones(pool.size.size, dtype=bool)
        add(pool, flow, n_b, np.flatnonzero(take))
        used.append(take)
    objective.SetMaximization()
    while True:
        status = solver.Solve()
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
            cand = np.flatnonzero(rc > _RC_TOL)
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
    # no column left out has a reduced cost above _RC_TOL, and the trips of a solution number at most
    # the orders seen (each covers one at least): the LP over every column is below lp + _RC_TOL * seen
    bound = int(math.floor(lp + _RC_TOL * seen + 1e-6))
    return DayBound(day, seen, bound, lp, int((~served).sum()), time.perf_counter() - t0, n_cols)
