"""An upper bound on the orders any policy can fill on a day whose arrivals are all known.

:func:`day_bound` solves a linear relaxation of the whole day with OR-Tools' LP solver
(GLOP) and returns its optimum rounded down. No policy, however clairvoyant, fills more
orders on that day under the project's floor dynamics (:mod:`app.domain.dynamics`, the
battery rule of :mod:`app.domain.feasibility`). Solving one generated baseline day takes
about a second.

Notation: order ``o`` arrives at minute ``a_o`` (the start of its epoch) at pick-up node
``n_o`` with deadline ``D_o``; ``G`` = the longest window ``max_o (D_o - a_o)``. Kind ``k``
(humans, AGVs) has ``N_k`` workers of capacity ``c_k`` and travel times ``T_k``; ``d`` is
the drop-off; ``h_k(o) = T_k[n_o, d]``. Time is cut into slots of one epoch length ``L``.

Facts of the dynamics the bound rests on (each is how the simulator works):

F1. An order is filled only if it is assigned at its own epoch (else it is lost) to one
    worker, which then visits ``n_o`` and delivers it at ``d`` by ``D_o``.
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

The relaxation. For each order and kind, ``x_{o,k}`` (served in a later trip) and ``f_{o,k}``
(served in a worker's first trip) in [0, 1], ``sum_k x + f <= 1``, zero for an AGV and a
human-only order and zero where ``h_k(o) > D_o - a_o`` (F1). Since ``max r >= (1/c) sum r``,
splitting every trip's time ``T_j - s_j`` into shares of ``r_k(o)/c_k`` per order (first
trips: ``h_k(o)/c_k``) leaves every share inside the order's window (F5); the LP places
``y_{o,k,t} >= 0`` minutes of those shares in the slots ``t`` that meet the window:
``sum_t y_{o,k,t} = (r_k(o) x_{o,k} + h_k(o) f_{o,k}) / c_k``. Per slot and kind, shares
plus AGV charging minutes ``C_t`` fit in the workers' time: ``sum_o y + C_t <= N_k L``
(F4, F5: one worker's trip intervals are disjoint and hold no charging). First trips:
``sum_o f_{o,k} <= N_k c_k``; per epoch: ``sum_{o in epoch} (x + f)_{o,k} <= N_k c_k`` (F2).
Battery (F6), summed over AGVs: ``b_t <= b_{t-1} - drain L N_A + (drain + rate) C_t``,
``0 <= b_t <= 100 N_A``, ``b_{-1}`` = the fleet's starting batteries. Every policy's day gives
a feasible point of this LP (set ``x``/``f`` to 1 on its filled orders and read ``y``, ``C``
off its trips) whose objective is its orders filled, so the LP optimum is an upper bound,
and so is its floor (orders come whole).

What it ignores (why it is not tight): routes that visit two pick-ups cost at least the
longer of the two legs, not their sum's share; workers may be anywhere of ``Q_k`` for free;
chargers cost no travel; work may shift within an order's whole window. Where no resource
binds (few orders, far apart in time) it equals the orders that can be reached in time.

Semantics with repositioning moves (idle workers sent elsewhere) break F4; for those,
``anywhere=True`` makes every trip a first trip (``r = h``), which needs only F1-F3, F5, F6.
"""

from __future__ import annotations

import math
import time
from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np
from ortools.linear_solver import pywraplp

from app.domain.model import Order, Worker, WorkerKind
from app.domain.warehouse import Warehouse

KINDS = (WorkerKind.HUMAN, WorkerKind.AGV)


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

    def to_dict(self) -> dict[str, float | int]:
        return {
            "day": self.day,
            "seen": self.seen,
            "bound": self.bound,
            "lp": self.lp,
            "unreachable": self.unreachable,
            "solve_s": self.solve_s,
        }


def idle_nodes(wh: Warehouse, kind: WorkerKind) -> list[int]:
    """``Q_k`` of F4: where an idle worker of ``kind`` can stand after a drop-off."""
    d = wh.dropoff
    if kind is WorkerKind.HUMAN or not wh.layout.chargers:
        return [d]
    nh = wh.next_hop_list
    out = {d}
    todo = [d]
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


def day_bound(
    wh: Warehouse,
    epochs: Sequence[Sequence[Order]],
    fleet: Sequence[Worker],
    *,
    day: int = 0,
    anywhere: bool = False,
) -> DayBound:
    """Upper bound on the orders any policy fills on this day (see the module docstring)."""
    t0 = time.perf_counter()
    sc = wh.scenario
    L = float(sc.epoch_minutes)
    n_epochs = min(len(epochs), sc.epochs)
    orders = [(e, o) for e in range(n_epochs) for o in epochs[e]]
    seen = len(orders)
    count = {k: sum(1 for w in fleet if w.kind is k) for k in KINDS}
    cap = {k: max([w.capacity for w in fleet if w.kind is k], default=0) for k in KINDS}
    if seen == 0:
        return DayBound(day, 0, 0, 0.0, 0, time.perf_counter() - t0)
    G = max(o.deadline - o.arrival for _, o in orders)
    d = wh.dropoff
    h: dict[WorkerKind, np.ndarray] = {}
    r: dict[WorkerKind, np.ndarray] = {}
    for k in KINDS:
        T = wh.minutes[k]
        h[k] = T[:, d]
        if anywhere:
            r[k] = h[k]
        else:
            q = idle_nodes(wh, k)
            r[k] = T[q, :].min(axis=0) + T[:, d]
    last = max(o.deadline for _, o in orders)
    n_slots = max(1, math.ceil(last / L - 1e-9))

    solver = pywraplp.Solver.CreateSolver("GLOP")
    inf = solver.infinity()
    slot_load: dict[WorkerKind, list[list]] = {k: [[] for _ in range(n_slots)] for k in KINDS}
    first: dict[WorkerKind, list] = {k: [] for k in KINDS}
    openers: dict[tuple[WorkerKind, int], list] = {}
    joiners: dict[tuple[WorkerKind, int], list] = {}
    # (kind, epoch boundary) -> orders still assigned and not delivered there
    held: dict[tuple[WorkerKind, int], list] = {}
    lookback = max(0, math.ceil(G / L - 1e-9) - 1)  # earlier epochs a joined trip can have opened in
    served_terms = []
    unreachable = 0
    for i, (e, o) in enumerate(orders):
        window = o.deadline - e * L
        lo, hi = max(0.0, o.arrival - G), o.deadline
        slots = [t for t in range(n_slots) if t * L < hi - 1e-9 and (t + 1) * L > lo + 1e-9]
        terms = []
        for k in KINDS:
            hk, rk = float(h[k][o.node]), float(r[k][o.node])
            if count[k] == 0 or (o.human_only and k is WorkerKind.AGV) or hk > window + 1e-9:
                continue
            f = solver.NumVar(0.0, 1.0, "")  # opens a worker's first trip
            z = solver.NumVar(0.0, 1.0, "")  # joins a trip opened at an earlier epoch
            x = solver.NumVar(0.0, 1.0 if rk <= window + 1e-9 else 0.0, "")  # opens a later trip
            terms += [x, f, z]
            first[k].append(f)
            openers.setdefault((k, e), []).extend((x, f))
            joiners.setdefault((k, e), []).append(z)
            for j in range(n_epochs - e):
                still = [v for v, res in ((x, rk), (f, hk), (z, hk)) if j == 0 or res > j * L + 1e-9]
                if not still:
                    break
                held.setdefault((k, e + j), []).extend(still)
            need = (rk * x + hk * (f + z)) / cap[k]
            ys = [solver.NumVar(0.0, inf, "") for _ in slots]
            for t, y in zip(slots, ys, strict=True):
                slot_load[k][t].append(y)
            if ys:
                solver.Add(solver.Sum(ys) == need)
            else:  # no slot meets the window (cannot happen for a positive window): serve nothing
                solver.Add(x + f + z == 0)
        if not terms:
            unreachable += 1
            continue
        solver.Add(solver.Sum(terms) <= 1.0)
        served_terms.extend(terms)
    for k in KINDS:
        if first[k]:
            solver.Add(solver.Sum(first[k]) <= count[k] * cap[k])
    for (k, _e), vs in held.items():
        solver.Add(solver.Sum(vs) <= count[k] * cap[k])
    for (k, e), zs in joiners.items():
        earlier = [v for e2 in range(max(0, e - lookback), e) for v in openers.get((k, e2), [])]
        solver.Add(solver.Sum(zs) <= (cap[k] - 1) * solver.Sum(earlier) if earlier else solver.Sum(zs) == 0)
    agvs = [w for w in fleet if w.kind is WorkerKind.AGV]
    b_prev: float | pywraplp.Variable = float(sum(min(100.0, w.battery) for w in agvs))
    for k in KINDS:
        if count[k] == 0:
            continue
        for t in range(n_slots):
            load = solver.Sum(slot_load[k][t]) if slot_load[k][t] else 0.0
            if k is WorkerKind.AGV:
                c = solver.NumVar(0.0, count[k] * L, f"c{t}")
                b = solver.NumVar(0.0, 100.0 * count[k], f"b{t}")
                solver.Add(b <= b_prev - sc.battery_drain * L * count[k] + (sc.battery_drain + sc.charge_rate) * c)
                b_prev = b
                solver.Add(load + c <= count[k] * L)
            elif slot_load[k][t]:
                solver.Add(load <= count[k] * L)
    solver.Maximize(solver.Sum(served_terms) if served_terms else 0.0)
    status = solver.Solve()
    if status != pywraplp.Solver.OPTIMAL:
        raise RuntimeError(f"day {day}: the bound LP did not solve to optimality (status {status})")
    lp = float(solver.Objective().Value()) if served_terms else 0.0
    return DayBound(day, seen, int(math.floor(lp + 1e-6)), lp, unreachable, time.perf_counter() - t0)
