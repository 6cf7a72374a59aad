"""The share bound (``lp-v2``): a looser day bound, to compare the trip bound of :mod:`sim_client.bound` with.

An upper bound on the orders any policy can fill on a day whose arrivals are all known.
:func:`share_bound` solves a linear relaxation of the whole day with OR-Tools' LP solver
(GLOP) and returns its optimum rounded down. No policy, however clairvoyant, fills more
orders on that day under the project's floor dynamics (:mod:`app.domain.dynamics`, the
battery rule of :mod:`app.domain.feasibility`). Solving one generated baseline day takes
a few seconds.

Notation: order ``o`` arrives at minute ``a_o`` (the start of its epoch) at pick-up node
``n_o`` with deadline ``D_o``; ``G`` = the longest window ``max_o (D_o - a_o)``. Kind ``k``
(humans, AGVs) has ``N_k`` workers of capacity ``c_k`` and travel times ``T_k``; ``d`` is
the drop-off (on a layout with several, ``d`` stands for the one nearest to the node at hand:
every route ends there, and every argument below holds with it); ``h_k(o) = T_k[n_o, d]``.
Time is cut into slots of one epoch length ``L``.

Facts of the dynamics the bound rests on (each is how the simulator works):

F1. An order is filled only if it is assigned at its own epoch (else it is lost) to one
    worker, which then visits ``n_o`` and delivers it at ``d`` by ``D_o`` (the simulator
    validates every decision: an assigned order's route meets its deadline).
F2. A worker takes at most its capacity in new orders at an epoch (free capacity <= c_k).
F3. A worker drops off only when nothing is left to pick, and then drops *everything* on
    board. So cut each worker's day at its drop-off times ``T_1 < T_2 < ...`` into trips;
    trip ``j`` delivers a set ``S_j`` (at most ``c_k`` orders), and every order of ``S_j``
    was assigned at or after ``T_{j-1}`` (one assigned earlier would have been dropped at
    ``T_{j-1}`` or would have kept that drop-off from happening).
F4. Between ``T_{j-1}`` and the first assignment of trip ``j`` (minute ``s_j``) the worker
    is idle: workers move only as decisions say, so a human stands at ``d`` and an AGV is
    at ``d``, on the charge path the next-hop table gives from ``d`` to its charger, or at
    that charger (a charge mission from any of those nodes follows the same path). Call
    these nodes ``Q_k`` (an AGV caught mid-edge goes on to a node of ``Q_k``). From ``s_j``
    to ``T_j`` it visits every ``n_o`` of ``S_j`` and then ``d``, never charging (only idle
    AGVs charge), so ``T_j - s_j >= max_{o in S_j} r_k(o)`` with
    ``r_k(o) = min_{q in Q_k} T_k[q, n_o] + h_k(o)``. The first trip of a worker may start
    anywhere: ``T_1 - s_1 >= max_o h_k(o)``.
F5. The intervals ``[s_j, T_j]`` of one worker are disjoint (``s_{j+1} >= T_j``), and each
    lies inside ``[a_o - G, D_o]`` for every ``o`` in ``S_j`` (``s_j <= a_o``; the first order
    of the trip arrived at ``s_j`` and is delivered at ``T_j`` within its window, so
    ``s_j >= T_j - G > a_o - G``).
F6. An AGV's battery falls by ``drain`` %/min except while charging, when it gains
    ``rate - drain`` net per minute, is capped at 100, and never goes below 0 when the
    decisions follow the battery rule.

The relaxation (per kind ``k``; every policy's day gives a feasible point whose objective is
its orders filled, so the LP optimum, and its floor, bound every policy). Each filled order
is, for the worker that serves it, either in the worker's *first* trip (``f``), the
*opener* of a later trip (``x``: assigned at ``s_j``) or a *joiner* of a later trip (``z``:
assigned to a busy worker at a later epoch); ``f + x + z`` summed over kinds ``<= 1``, zero for
an AGV and a human-only order and where ``h_k(o) > D_o - a_o``; ``x = 0`` where
``r_k(o) > D_o - a_o`` (the opener's worker starts in ``Q_k`` at ``a_o``, F4).

* Assignments (F2): at every epoch boundary, the orders assigned and not yet delivered fit
  the kind's capacity ``N_k c_k``. An order assigned at epoch ``e`` is still held at boundary
  ``e + j`` if its minimum residence exceeds ``j L``: ``r_k(o)`` for an opener, ``h_k(o)``
  otherwise (it must still reach ``d`` from ``n_o``).
* First trips: at most ``N_k c_k`` orders (one trip per worker, F3).
* Joiners: a joiner at epoch ``e`` joins a trip opened at an epoch in ``(e - G/L, e)`` (F5);
  a trip holds at most ``c_k`` orders and at least one opener, so it takes at most
  ``(c_k - 1)`` times its openers in joiners. A transportation LP between joiner epochs
  and opener epochs states exactly that.
* Worker time (F4, F5): a later trip visits the distinct nodes ``U_j`` of its orders from
  ``Q_k``, so ``T_j - s_j >= tour(U_j) >= sum_{u in U_j} pi_k(u)`` for shares ``pi_k`` that
  satisfy the inequality for every set of at most ``c_k`` distinct nodes
  (:func:`trip_shares`, an LP over the pick-up nodes). The order first assigned at each node
  of the trip (its *leader*) carries ``pi_k(u)``; the others at that node (*followers*,
  ``phi <= x + z``) carry nothing, and a follower needs a served, non-follower order of the
  same kind at the same node arriving within ``G`` of it. First-trip orders carry
  ``h_k(o) / c_k`` (``T_1 - s_1 >= max h >= (1/c) sum h``). The carried minutes go into the
  slots that meet ``[a_o - G, D_o]`` (F5); per slot, carried minutes plus AGV charging minutes
  ``C_t`` fit in ``N_k L`` (one worker's trip intervals are disjoint and hold no charging).
* Battery (F6), summed over AGVs: ``b_t <= b_{t-1} - drain L N_A + (drain + rate) C_t``,
  ``0 <= b_t <= 100 N_A``, ``b_{-1}`` = the fleet's starting batteries.

What it ignores, so it is far from tight: the shares ``pi`` are limited by the cheapest
trips (a typical two-order tour is longer than its shares), workers wait for an epoch
boundary for free, chargers cost no travel, work may shift within an order's window, and
joiners and followers are counted by window, not by worker. On generated baseline days it
lies below the orders seen by well under 1 %: it proves only what cannot be filled at all,
not what a good policy leaves behind. It equals the orders that can be reached in time where
no resource binds, and catches the limits of per-epoch capacity and kind restrictions
(tests/paper/test_bound.py).

Both semantics presets of :mod:`app.domain.semantics` keep F1-F6 (the ``authors`` rules
pick every order waiting at a node, continue onto the next edge of a path at an epoch's end
and count nothing dropped off after the day: none moves an idle worker off ``Q_k`` or lets a
worker deliver before its route is done). Rules with repositioning moves (idle workers sent
elsewhere) would break F4; for those, ``anywhere=True`` lets every trip start anywhere
(``r = h``), which needs only F1-F3, F5 and F6.
"""

from __future__ import annotations

import math
import time
from collections.abc import Sequence
from dataclasses import dataclass, field

import numpy as np
from ortools.linear_solver import pywraplp

from app.domain.model import Order, Worker, WorkerKind
from app.domain.warehouse import Warehouse
from sim_client.bound import KINDS, DayBound, DayInputs, day_inputs


def idle_nodes(wh: Warehouse, kind: WorkerKind) -> list[int]:
    """``Q_k`` of F4: where an idle worker of ``kind`` can stand after a drop-off."""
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


_SHARES: dict[tuple, dict[int, float]] = {}


def trip_shares(T: np.ndarray, start: np.ndarray, home: np.ndarray, nodes: Sequence[int], cap: int) -> dict[int, float]:
    """Per pick-up node ``u`` a share ``pi(u) >= 0`` with ``sum_{u in U} pi(u) <= tour(U)`` for every set ``U``
    of at most ``cap`` distinct nodes, ``tour(U)`` = the shortest walk that starts where ``start``
    says (``start[u]`` = minutes from the nearest start to ``u``), visits all of ``U`` and ends at
    the drop-off (``home[u]`` = minutes from ``u`` to it).

    An LP (GLOP) maximises the sum of shares ``p`` that satisfy the inequality for single nodes
    and pairs; the shares returned are ``p`` for ``cap <= 2`` and ``(2 / cap) p`` above. Why
    that holds for a set ``S`` of ``m`` nodes, ``2 <= m <= cap``: every pair of ``S`` has a tour no
    longer than ``S``'s (a walk through ``S`` passes through the pair), and
    ``sum_S p = (1 / (m - 1)) sum_{pairs of S} (p_a + p_b) <= (m / 2) tour(S)``, so
    ``(2 / cap) sum_S p <= tour(S)``; single nodes: ``(2 / cap) p <= p <= tour``.
    """
    nodes = sorted(set(int(n) for n in nodes))
    key = (T.tobytes(), start.tobytes(), home.tobytes(), tuple(nodes))
    if key not in _SHARES:
        single = {u: float(start[u] + home[u]) for u in nodes}
        solver = pywraplp.Solver.CreateSolver("GLOP")
        pi = {u: solver.NumVar(0.0, single[u], "") for u in nodes}
        for i, a in enumerate(nodes):
            for b in nodes[i + 1 :]:
                tour = min(start[a] + T[a, b] + home[b], start[b] + T[b, a] + home[a])
                solver.Add(pi[a] + pi[b] <= float(tour))
        solver.Maximize(solver.Sum(list(pi.values())))
        if solver.Solve() != pywraplp.Solver.OPTIMAL:
            raise RuntimeError("the trip-share LP did not solve to optimality")
        _SHARES[key] = {u: max(0.0, min(single[u], v.solution_value())) for u, v in pi.items()}
    scale = 1.0 if cap <= 2 else 2.0 / cap
    return {u: scale * v for u, v in _SHARES[key].items()}


@dataclass
class _ShareLP:
    """The share LP being built: the solver and the variables each group of rows reads, per worker kind."""

    solver: pywraplp.Solver
    n_slots: int
    slot_load: dict[WorkerKind, list[list]]
    first: dict[WorkerKind, list] = field(default_factory=lambda: {k: [] for k in KINDS})
    openers: dict[tuple[WorkerKind, int], list] = field(default_factory=dict)
    joiners: dict[tuple[WorkerKind, int], list] = field(default_factory=dict)
    #: (kind, epoch boundary) -> orders still assigned and not delivered there
    held: dict[tuple[WorkerKind, int], list] = field(default_factory=dict)
    #: (kind, node) -> [(arrival, later-trip order served, follower)] for the same-node rule
    at_node: dict[tuple[WorkerKind, int], list] = field(default_factory=dict)
    served_terms: list = field(default_factory=list)
    unreachable: int = 0


@dataclass(frozen=True)
class _Minutes:
    """Per kind the minutes the share LP reads: ``h`` (node to drop-off), ``r`` (idle start to node to drop-off,
    F4) and the trip shares ``pi`` (kinds with workers only)."""

    h: dict[WorkerKind, np.ndarray]
    r: dict[WorkerKind, np.ndarray]
    pi: dict[WorkerKind, dict[int, float]]


def _minutes(wh: Warehouse, d: DayInputs, anywhere: bool) -> _Minutes:
    """``h``, ``r`` and ``pi`` of every kind (``anywhere``: every trip may start anywhere, ``r = h``)."""
    h: dict[WorkerKind, np.ndarray] = {}
    r: dict[WorkerKind, np.ndarray] = {}
    pi: dict[WorkerKind, dict[int, float]] = {}
    order_nodes = sorted({o.node for _, o in d.orders} | set(wh.layout.shelf_nodes))  # one share LP per layout
    for k in KINDS:
        T = wh.minutes[k]
        h[k] = wh.to_dropoff_minutes[k]  # every route ends at the drop-off nearest to its last pick-up
        start = np.zeros(T.shape[0]) if anywhere else T[idle_nodes(wh, k), :].min(axis=0)
        r[k] = start + h[k]
        if d.count[k]:
            pi[k] = trip_shares(T, start, h[k], order_nodes, d.cap[k])
    return _Minutes(h, r, pi)


def _order_rows(lp: _ShareLP, d: DayInputs, mins: _Minutes, G: float) -> None:
    """Per order and kind its variables (first trip, opener, joiner, follower), where it is held, the minutes
    it carries into the slots of its window; per order: served at most once."""
    solver, L = lp.solver, d.L
    for e, o in d.orders:
        window = o.deadline - e * L
        lo, hi = max(0.0, o.arrival - G), o.deadline
        slots = [t for t in range(lp.n_slots) if t * L < hi - 1e-9 and (t + 1) * L > lo + 1e-9]
        terms = []
        for k in KINDS:
            hk, rk = float(mins.h[k][o.node]), float(mins.r[k][o.node])
            if d.count[k] == 0 or (o.human_only and k is WorkerKind.AGV) or hk > window + 1e-9:
                continue
            f = solver.NumVar(0.0, 1.0, "")  # in a worker's first trip
            z = solver.NumVar(0.0, 1.0, "")  # joins a later trip opened at an earlier epoch
            x = solver.NumVar(0.0, 1.0 if rk <= window + 1e-9 else 0.0, "")  # opens a later trip
            phi = solver.NumVar(0.0, 1.0, "")  # of x + z: a later trip already visits its node for another order
            solver.Add(phi <= x + z)
            terms += [x, f, z]
            lp.first[k].append(f)
            lp.openers.setdefault((k, e), []).append(x)
            lp.joiners.setdefault((k, e), []).append(z)
            lp.at_node.setdefault((k, o.node), []).append((o.arrival, x + z, phi))
            for j in range(d.n_epochs - e):
                still = [v for v, res in ((x, rk), (f, hk), (z, hk)) if j == 0 or res > j * L + 1e-9]
                if not still:
                    break
                lp.held.setdefault((k, e + j), []).extend(still)
            need = mins.pi[k][o.node] * (x + z - phi) + hk * f / d.cap[k]
            ys = [solver.NumVar(0.0, solver.infinity(), "") for _ in slots]
            for t, y in zip(slots, ys, strict=True):
                lp.slot_load[k][t].append(y)
            if ys:
                solver.Add(solver.Sum(ys) == need)
            else:  # no slot meets the window (cannot happen for a positive window): serve nothing
                solver.Add(x + f + z == 0)
        if not terms:
            lp.unreachable += 1
            continue
        solver.Add(solver.Sum(terms) <= 1.0)
        lp.served_terms.extend(terms)


def _capacity_rows(lp: _ShareLP, d: DayInputs) -> None:
    """First trips and the orders held at each boundary fit the kind's capacity (F2, F3)."""
    solver = lp.solver
    for k in KINDS:
        if lp.first[k]:
            solver.Add(solver.Sum(lp.first[k]) <= d.count[k] * d.cap[k])
    for (k, _e), vs in lp.held.items():
        solver.Add(solver.Sum(vs) <= d.count[k] * d.cap[k])


def _joiner_rows(lp: _ShareLP, d: DayInputs, lookback: int) -> None:
    """Every joiner joins a trip opened <= ``lookback`` epochs before; a trip takes <= c - 1 joiners."""
    solver = lp.solver
    for k in KINDS:
        budget: dict[int, list] = {}
        for e in range(d.n_epochs):
            zs = lp.joiners.get((k, e))
            if not zs:
                continue
            links = []
            for e2 in range(max(0, e - lookback), e):
                if lp.openers.get((k, e2)):
                    u = solver.NumVar(0.0, solver.infinity(), "")
                    links.append(u)
                    budget.setdefault(e2, []).append(u)
            solver.Add(solver.Sum(zs) <= solver.Sum(links) if links else solver.Sum(zs) == 0)
        for e2, us in budget.items():
            solver.Add(solver.Sum(us) <= (d.cap[k] - 1) * solver.Sum(lp.openers[(k, e2)]))


def _follower_rows(lp: _ShareLP, G: float) -> None:
    """A follower's node is visited for a leader of its own trip (an order at the same node within ``G``)."""
    solver = lp.solver
    for entries in lp.at_node.values():
        for i, (a, _served, phi) in enumerate(entries):
            leaders = [sv - ph for j, (a2, sv, ph) in enumerate(entries) if j != i and abs(a2 - a) <= G + 1e-9]
            solver.Add(phi <= solver.Sum(leaders) if leaders else phi == 0)


def _slot_rows(lp: _ShareLP, wh: Warehouse, d: DayInputs, fleet: Sequence[Worker]) -> None:
    """Per slot, carried minutes plus AGV charging fit the kind's worker minutes; the AGVs' summed battery (F6)."""
    solver, sc, L, count = lp.solver, wh.scenario, d.L, d.count
    agvs = [w for w in fleet if w.kind is WorkerKind.AGV]
    b_prev: float | pywraplp.Variable = float(sum(min(100.0, w.battery) for w in agvs))
    for k in KINDS:
        if count[k] == 0:
            continue
        for t in range(lp.n_slots):
            load = solver.Sum(lp.slot_load[k][t]) if lp.slot_load[k][t] else 0.0
            if k is WorkerKind.AGV:
                c = solver.NumVar(0.0, count[k] * L, f"c{t}")
                b = solver.NumVar(0.0, 100.0 * count[k], f"b{t}")
                solver.Add(b <= b_prev - sc.battery_drain * L * count[k] + (sc.battery_drain + sc.charge_rate) * c)
                b_prev = b
                solver.Add(load + c <= count[k] * L)
            elif lp.slot_load[k][t]:
                solver.Add(load <= count[k] * L)


def share_bound(
    wh: Warehouse,
    epochs: Sequence[Sequence[Order]],
    fleet: Sequence[Worker],
    *,
    day: int = 0,
    anywhere: bool = False,
) -> DayBound:
    """Upper bound on the orders any policy fills on this day (see the module docstring)."""
    t0 = time.perf_counter()
    d = day_inputs(wh, epochs, fleet)
    seen = len(d.orders)
    if seen == 0:
        return DayBound(day, 0, 0, 0.0, 0, time.perf_counter() - t0)
    G = max(o.deadline - o.arrival for _, o in d.orders)
    mins = _minutes(wh, d, anywhere)
    last = max(o.deadline for _, o in d.orders)
    n_slots = max(1, math.ceil(last / d.L - 1e-9))
    lp = _ShareLP(pywraplp.Solver.CreateSolver("GLOP"), n_slots, {k: [[] for _ in range(n_slots)] for k in KINDS})
    # earlier epochs a joined trip can have opened in (F5: s_j > a_o - G; >= when an order sits on the drop-off)
    drops = set(wh.layout.dropoffs)
    at_drop = any(o.node in drops for _, o in d.orders)
    lookback = math.floor(G / d.L + 1e-9) if at_drop else max(0, math.ceil(G / d.L - 1e-9) - 1)
    _order_rows(lp, d, mins, G)
    _capacity_rows(lp, d)
    _joiner_rows(lp, d, lookback)
    _follower_rows(lp, G)
    _slot_rows(lp, wh, d, fleet)
    solver = lp.solver
    solver.Maximize(solver.Sum(lp.served_terms) if lp.served_terms else 0.0)
    status = solver.Solve()
    if status != pywraplp.Solver.OPTIMAL:
        raise RuntimeError(f"day {day}: the bound LP did not solve to optimality (status {status})")
    value = float(solver.Objective().Value()) if lp.served_terms else 0.0
    return DayBound(day, seen, int(math.floor(value + 1e-6)), value, lp.unreachable, time.perf_counter() - t0)
