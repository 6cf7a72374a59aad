"""The paper's task-allocation ILP on OR-Tools CP-SAT.

Variables: ``x[w, G]`` (worker w takes feasible batch G), ``y[w]`` (hold), ``z[w]``
(charge, idle AGVs only). Exactly one action per worker; every order in at most one
chosen batch; maximise the sum of the caller's per-(worker, action) scores.

CP-SAT needs integer coefficients: scores are scaled by ``SCALE`` (1e6) and rounded, so
two scores keep their order unless they differ by less than 1e-6 (a ``scale`` argument
changes it). The hold variable is eliminated (score of each other action minus the hold
score, at most one of them per worker), which shrinks the model without changing the
optimum. The solver runs single-threaded with a fixed seed, so an epoch's answer is
reproducible. When the time limit stops it before optimality, the best solution found
is returned and flagged; if it found none, a greedy feasible answer is returned and
flagged as a fallback. Holding is always feasible, so an answer always exists.
"""

from __future__ import annotations

import time
from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np
from ortools.sat.python import cp_model

SCALE = 1e6


@dataclass(frozen=True)
class WorkerChoices:
    """One worker's candidate actions and their scores.

    ``batches[j]`` lists the order indices of batch j, ``batch_scores[j]`` its score;
    ``charge_score`` is None when charging is not allowed for this worker.
    """

    batches: Sequence[Sequence[int]]
    batch_scores: np.ndarray
    hold_score: float = 0.0
    charge_score: float | None = None


@dataclass(frozen=True)
class Assignment:
    """The ILP's answer: per worker ``("assign", j)``, ``("hold", -1)`` or ``("charge", -1)``."""

    choices: list[tuple[str, int]]
    objective: float
    optimal: bool
    fallback: bool
    solve_ms: float
    status: str
    #: the solver's proven upper bound on the objective (== objective when optimal)
    bound: float | None = None

    @property
    def gap(self) -> float:
        """Relative optimality gap (0 when proven optimal)."""
        if self.bound is None or self.optimal:
            return 0.0
        return max(0.0, self.bound - self.objective) / max(1e-9, abs(self.objective))


def greedy_assignment(workers: Sequence[WorkerChoices]) -> tuple[list[tuple[str, int]], float]:
    """A feasible answer without a solver: the best (action, score) gains first."""
    cands: list[tuple[float, int, str, int]] = []
    for wi, wc in enumerate(workers):
        for j, s in enumerate(wc.batch_scores):
            cands.append((float(s) - wc.hold_score, wi, "assign", j))
        if wc.charge_score is not None:
            cands.append((wc.charge_score - wc.hold_score, wi, "charge", -1))
    cands.sort(key=lambda c: (-c[0], c[1], c[3]))
    choices: list[tuple[str, int]] = [("hold", -1)] * len(workers)
    done: set[int] = set()
    used: set[int] = set()
    for gain, wi, kind, j in cands:
        if gain <= 0 or wi in done:
            continue
        if kind == "assign":
            orders = workers[wi].batches[j]
            if any(o in used for o in orders):
                continue
            used.update(orders)
        choices[wi] = (kind, j)
        done.add(wi)
    return choices, objective_of(workers, choices)


def objective_of(workers: Sequence[WorkerChoices], choices: Sequence[tuple[str, int]]) -> float:
    total = 0.0
    for wc, (kind, j) in zip(workers, choices, strict=True):
        if kind == "assign":
            total += float(wc.batch_scores[j])
        elif kind == "charge":
            assert wc.charge_score is not None
            total += wc.charge_score
        else:
            total += wc.hold_score
    return total


def solve_assignment(
    workers: Sequence[WorkerChoices], *, time_limit_s: float = 1.0, scale: float = SCALE
) -> Assignment:
    """Solve the assignment ILP over the workers' candidate actions."""
    t0 = time.perf_counter()
    model = cp_model.CpModel()
    var_info: list[tuple[int, str, int]] = []
    lits: list[cp_model.IntVar] = []
    coefs: list[int] = []
    order_vars: dict[int, list[cp_model.IntVar]] = {}
    for wi, wc in enumerate(workers):
        wvars: list[cp_model.IntVar] = []
        gains = np.asarray(wc.batch_scores, dtype=np.float64) - wc.hold_score
        igains = np.rint(gains * scale).astype(np.int64)
        for j, orders in enumerate(wc.batches):
            if igains[j] <= 0:
                continue  # never better than holding: cannot be part of a strictly better answer
            v = model.new_bool_var("")
            wvars.append(v)
            var_info.append((wi, "assign", j))
            lits.append(v)
            coefs.append(int(igains[j]))
            for o in orders:
                order_vars.setdefault(o, []).append(v)
        if wc.charge_score is not None:
            g = int(round((wc.charge_score - wc.hold_score) * scale))
            if g > 0:
                v = model.new_bool_var("")
                wvars.append(v)
                var_info.append((wi, "charge", -1))
                lits.append(v)
                coefs.append(g)
        if len(wvars) > 1:
            model.add_at_most_one(wvars)
    for vs in order_vars.values():
        if len(vs) > 1:
            model.add_at_most_one(vs)
    if not lits:
        choices: list[tuple[str, int]] = [("hold", -1)] * len(workers)
        obj = objective_of(workers, choices)
        return Assignment(choices, obj, True, False, (time.perf_counter() - t0) * 1e3, "TRIVIAL", obj)
    model.maximize(cp_model.LinearExpr.weighted_sum(lits, coefs))
    greedy, _ = greedy_assignment(workers)
    hinted = {(wi, k, j) for wi, (k, j) in enumerate(greedy) if k != "hold"}
    for v, info in zip(lits, var_info, strict=True):
        model.add_hint(v, info in hinted)
    solver = cp_model.CpSolver()
    solver.parameters.num_workers = 1
    solver.parameters.random_seed = 0
    # presolve costs more than it saves on these small set-packing models (measured: about
    # half the solve time without it, same optima; benchmarks/ilp_solve.py)
    solver.parameters.cp_model_presolve = False
    solver.parameters.max_time_in_seconds = max(0.001, float(time_limit_s))
    status = solver.solve(model)
    name = solver.status_name(status)
    if status in (cp_model.OPTIMAL, cp_model.FEASIBLE):
        choices = [("hold", -1)] * len(workers)
        for v, (wi, kind, j) in zip(lits, var_info, strict=True):
            if solver.boolean_value(v):
                choices[wi] = (kind, j)
        obj = objective_of(workers, choices)
        hold_total = sum(wc.hold_score for wc in workers)
        bound = solver.best_objective_bound / scale + hold_total
        return Assignment(choices, obj, status == cp_model.OPTIMAL, False, (time.perf_counter() - t0) * 1e3, name, bound)
    obj = objective_of(workers, greedy)
    return Assignment(greedy, obj, False, True, (time.perf_counter() - t0) * 1e3, name, None)
