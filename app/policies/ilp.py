"""The paper's task-allocation ILP on OR-Tools CP-SAT.

Variables: ``x[w, G]`` (worker w takes feasible batch G), ``y[w]`` (hold), ``z[w]``
(charge, idle AGVs only). Exactly one action per worker; every order in at most one
chosen batch; maximise the sum of the caller's per-(worker, action) scores.

CP-SAT needs integer coefficients: scores are scaled by ``SCALE`` (1e6) and rounded, so
two scores keep their order unless they differ by less than 1e-6 (a ``scale`` argument
changes it). The hold variable is eliminated (score of each other action minus the hold
score, at most one of them per worker), which shrinks the model without changing the
optimum. When hold is not allowed for a worker (the battery rule: an idle AGV that must
charge), charge is that worker's default instead: the charge variable is eliminated the
same way (gains relative to the charge score), so the worker takes exactly one of its
batches or charges. The solver runs single-threaded with a fixed seed and, by default
(``reproducible=True``), its search is bounded by CP-SAT's *deterministic time* (a count of
the work done, not the clock): ``WORK_PER_SECOND`` units per second of the time limit. The same
model then gets the same answer however busy the machine is (a model the column cap pruned, at the
scale presets only, gets ``PRUNED_WORK_PER_SECOND``). ``reproducible=False`` bounds the
search by the wall clock instead (the time limit, or what a decision's ``deadline`` leaves): a
decision never overruns its limit, but a search the clock cuts short may stop at another
solution when the machine is busier (measured: benchmarks/reproducibility.py). When the
limit stops the search before optimality, the best solution found is returned and flagged; if
that is worse than the greedy answer (:func:`greedy_assignment`, also the search's hint), the
greedy answer is returned instead (not optimal, status
``GREEDY_BETTER``, with the solver's bound); if it found none, the greedy answer is returned
and flagged as a fallback. Each worker's default (hold, or charge where hold is not allowed)
is always feasible, so an answer always exists.
"""

from __future__ import annotations

import threading
import time
from collections.abc import Sequence
from dataclasses import dataclass
from typing import Any

import numpy as np
from ortools.sat.python import cp_model, cp_model_helper

SCALE = 1e6
#: status of an answer where the search stopped on a solution worse than the greedy one (which is returned)
GREEDY_BETTER = "FEASIBLE (greedy better)"
#: with ``max_columns``, each worker keeps at least this many of its best batches
MIN_COLUMNS_PER_WORKER = 8
#: share of a decision's time limit kept back for the solver's overrun and reading its answer
DEADLINE_MARGIN = 0.1
#: deterministic time (CP-SAT's measure of search work) a reproducible search gets per second of its time
#: limit. Measured on the 2-core machine (load 4-5): a baseline day's searches need at most 0.03 units
#: (never cut at 1 s); at the scale presets (benchmarks/scale.py) a unit takes 2-3 wall seconds, and
#: 0.2 per second keeps a 1 s limit's decisions within it there (p99 0.6-0.75 s; 0.1: 0.3-0.55 s with
#: more searches cut, 0.3: up to 1.8 s)
WORK_PER_SECOND = 0.2
#: the work per second of a reproducible search whose model the column cap (``max_columns``) pruned: only at the
#: scale presets (the paper's sizes stay under the cap, so their searches keep ``WORK_PER_SECOND``). Measured with
#: benchmarks/scale_stages.py (``--variant ...:capped_work=0.1``) on epochs 150-180 of scale-100x200: CPU p99 of a
#: decision 580-625 -> 370-405 ms for Myopic-ILP at -0.02 % of its objective; at 0.15 NeurADP's p99 stays ~555 ms
PRUNED_WORK_PER_SECOND = 0.1


def decision_deadline(started: float, time_limit_s: float) -> float:
    """The ``deadline`` for :func:`solve_assignment` of a decision that started at ``started``
    (``time.perf_counter()``) and must answer within ``time_limit_s``: the search gets what is
    left after enumeration and scoring, less ``DEADLINE_MARGIN`` of the limit, and at least
    ``DEADLINE_MARGIN`` of it."""
    margin = DEADLINE_MARGIN * time_limit_s
    return max(started + time_limit_s - margin, time.perf_counter() + margin)


@dataclass(frozen=True)
class WorkerChoices:
    """One worker's candidate actions and their scores.

    ``batches[j]`` lists the order indices of batch j (a sequence, or the rows of an int
    array padded with -1), ``batch_scores[j]`` its score;
    ``charge_score`` is None when charging is not allowed for this worker; with
    ``hold_allowed`` False the worker may not hold (``charge_score`` is then required).
    """

    batches: Sequence[Sequence[int]] | np.ndarray
    batch_scores: np.ndarray
    hold_score: float = 0.0
    charge_score: float | None = None
    hold_allowed: bool = True

    def __post_init__(self) -> None:
        if not self.hold_allowed and self.charge_score is None:
            raise ValueError("a worker that may not hold must be allowed to charge")

    @property
    def default(self) -> tuple[str, float]:
        """The action taken without a batch and its score: hold, or charge where hold is not allowed."""
        if self.hold_allowed:
            return "hold", self.hold_score
        assert self.charge_score is not None
        return "charge", self.charge_score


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
        """Relative optimality gap (0 when proven optimal, NaN when no bound is known)."""
        if self.optimal:
            return 0.0
        if self.bound is None:
            return float("nan")
        return max(0.0, self.bound - self.objective) / max(1e-9, abs(self.objective))


def greedy_assignment(workers: Sequence[WorkerChoices]) -> tuple[list[tuple[str, int]], float]:
    """A feasible answer without a solver: the best (action, score) gains first (ties: worker, then batch index)."""
    choices: list[tuple[str, int]] = _defaults(workers)
    if not workers:
        return choices, 0.0
    defaults = [wc.default for wc in workers]
    scores = [np.asarray(wc.batch_scores, dtype=np.float64) for wc in workers]
    counts = np.array([sc.size for sc in scores], dtype=np.int64)
    bases = np.array([base for _, base in defaults], dtype=np.float64)
    chargers: list[int] = []
    charge_gains: list[float] = []
    for wi, wc in enumerate(workers):
        if wc.charge_score is not None and defaults[wi][0] == "hold":
            chargers.append(wi)
            charge_gains.append(wc.charge_score - defaults[wi][1])
    # every batch's gain over its worker's default, then every charge action's (-1: the charge action)
    g_all = np.concatenate([np.concatenate(scores) - np.repeat(bases, counts), np.array(charge_gains)])
    w_all = np.concatenate([np.repeat(np.arange(len(workers)), counts), np.array(chargers, dtype=np.int64)])
    starts = np.cumsum(counts) - counts
    j_batch = np.arange(int(counts.sum()), dtype=np.int64) - np.repeat(starts, counts)
    j_all = np.concatenate([j_batch, np.full(len(chargers), -1, dtype=np.int64)])
    keep = g_all > 0
    g_all, w_all, j_all = g_all[keep], w_all[keep], j_all[keep]
    order = np.lexsort((j_all, w_all, -g_all))  # (worker, action) pairs are unique: a total order
    done: set[int] = set()
    used: set[int] = set()
    rows: dict[int, list[list[int]]] = {}  # a worker's batches as lists, made when the worker is first reached
    left = int(np.unique(w_all).size)  # the workers with a gain
    for wi, j in zip(w_all[order].tolist(), j_all[order].tolist(), strict=True):
        if wi in done:
            continue
        if j >= 0:
            batches = rows.get(wi)
            if batches is None:
                batches = rows[wi] = _as_lists(workers[wi].batches)
            orders = [o for o in batches[j] if o >= 0]
            if any(o in used for o in orders):
                continue
            used.update(orders)
        choices[wi] = ("assign", j) if j >= 0 else ("charge", -1)
        done.add(wi)
        left -= 1
        if left == 0:
            break
    return choices, objective_of(workers, choices)


def _as_lists(batches: Sequence[Sequence[int]] | np.ndarray) -> list[list[int]]:
    """Batches (a sequence of order-index sequences, or an int array's rows) as lists of ints."""
    if isinstance(batches, np.ndarray):
        out: list[list[int]] = batches.reshape(batches.shape[0], -1).tolist()
        return out
    return [[int(o) for o in b] for b in batches]


def _defaults(workers: Sequence[WorkerChoices]) -> list[tuple[str, int]]:
    return [(wc.default[0], -1) for wc in workers]


def objective_of(workers: Sequence[WorkerChoices], choices: Sequence[tuple[str, int]]) -> float:
    total = 0.0
    for wc, (kind, j) in zip(workers, choices, strict=True):
        if kind == "assign":
            total += float(wc.batch_scores[j])
        elif kind == "charge":
            assert wc.charge_score is not None
            total += wc.charge_score
        else:
            if not wc.hold_allowed:
                raise ValueError("an answer holds a worker that may not hold")
            total += wc.hold_score
    return total


def _members(batches: Sequence[Sequence[int]] | np.ndarray) -> np.ndarray:
    """Batches as an ``(m, width)`` int array of order indices, ``-1`` padded."""
    if isinstance(batches, np.ndarray):
        return batches.reshape(batches.shape[0], -1).astype(np.int64, copy=False)
    width = max((len(b) for b in batches), default=1)
    out = np.full((len(batches), max(width, 1)), -1, dtype=np.int64)
    for j, b in enumerate(batches):
        out[j, : len(b)] = b
    return out


def solve_assignment(
    workers: Sequence[WorkerChoices],
    *,
    time_limit_s: float = 1.0,
    scale: float = SCALE,
    max_batches_per_worker: int | None = None,
    max_columns: int | None = None,
    deadline: float | None = None,
    reproducible: bool = True,
) -> Assignment:
    """Solve the assignment ILP over the workers' candidate actions.

    ``max_batches_per_worker`` keeps only each worker's best batches by score (an
    approximation for very large epochs; None, the default, keeps them all: exact).
    ``max_columns`` (scale pruning; None: exact) does the same only when the model would
    have more than ``max_columns`` batch columns (batches better than the worker's default)
    in all: each worker then keeps its best ``max(MIN_COLUMNS_PER_WORKER, max_columns //
    workers with columns)``; an epoch under the limit is solved exactly.
    The model is written straight into CP-SAT's proto with numpy, so building it costs a
    few microseconds per variable. ``reproducible`` (the default): the search may do
    ``WORK_PER_SECOND * time_limit_s`` of CP-SAT's deterministic time, whatever the clock says
    (``deadline`` is not read), so the same workers always get the same answer; otherwise
    ``time_limit_s`` bounds the search's wall time, and ``deadline`` (a ``time.perf_counter()``
    instant) ends it sooner when that comes first.
    """
    t0 = time.perf_counter()
    model = _empty_model()
    kept = _all_gains(workers, scale)
    cap = _column_cap(kept, max_batches_per_worker, max_columns)
    pruned = max_columns is not None and sum(k.size for _, k in kept) > max_columns  # the column cap bites
    cols = _add_columns(model.proto, workers, kept, cap, scale)
    if cols.n == 0:
        choices: list[tuple[str, int]] = _defaults(workers)
        obj = objective_of(workers, choices)
        return Assignment(choices, obj, True, False, (time.perf_counter() - t0) * 1e3, "TRIVIAL", obj)
    _add_orders_and_objective(model.proto, cols)
    greedy, greedy_obj = greedy_assignment(workers)
    _add_hint(model.proto, cols, greedy)
    solver = _solver(time_limit_s, deadline, reproducible, PRUNED_WORK_PER_SECOND if pruned else WORK_PER_SECOND)
    status = solver.solve(model)
    name = solver.status_name(status)
    if status in (cp_model.OPTIMAL, cp_model.FEASIBLE):
        values = np.asarray(solver.response_proto.solution, dtype=np.int64)
        choices = _defaults(workers)
        for v in np.flatnonzero(values[: cols.n]):
            wi, j = int(cols.worker_of[v]), int(cols.j_of[v])
            choices[wi] = ("charge", -1) if j == -2 else ("assign", j)
        obj = objective_of(workers, choices)
        base_total = sum(wc.default[1] for wc in workers)
        bound = solver.best_objective_bound / scale + base_total
        ms = (time.perf_counter() - t0) * 1e3
        if obj < greedy_obj - 1e-9:  # stopped early on a worse solution than its greedy hint: answer with that
            return Assignment(greedy, greedy_obj, False, False, ms, GREEDY_BETTER, bound)
        return Assignment(choices, obj, status == cp_model.OPTIMAL, False, ms, name, bound)
    obj = objective_of(workers, greedy)
    return Assignment(greedy, obj, False, True, (time.perf_counter() - t0) * 1e3, name, None)


_THREAD = threading.local()
#: a 0/1 variable, copied into each model (one ``extend``, not one ``add`` per variable)
_BOOL = cp_model_helper.IntegerVariableProto()
_BOOL.domain.extend((0, 1))


def _empty_model() -> cp_model.CpModel:
    """This thread's CP-SAT model, emptied: the same proto a new ``CpModel()`` starts with, without the
    constructor's cost (it sets up its whole API on every instance; more than writing a small model)."""
    model: cp_model.CpModel | None = getattr(_THREAD, "model", None)
    if model is None:
        model = _THREAD.model = cp_model.CpModel()
        return model
    proto = model.proto
    proto.variables.clear()
    proto.constraints.clear()
    proto.clear_objective()
    proto.clear_solution_hint()
    return model


def _gains(wc: WorkerChoices, scale: float) -> tuple[np.ndarray, np.ndarray]:
    """A worker's scaled gains over its default per batch, and the batches with a gain > 0."""
    return _all_gains([wc], scale)[0]


def _all_gains(workers: Sequence[WorkerChoices], scale: float) -> list[tuple[np.ndarray, np.ndarray]]:
    """:func:`_gains` of every worker, computed over all workers' batches at once (the same numbers)."""
    if not workers:
        return []
    scores = [np.asarray(wc.batch_scores, dtype=np.float64) for wc in workers]
    counts = [sc.size for sc in scores]
    bases = np.array([wc.default[1] for wc in workers], dtype=np.float64)
    gains = np.rint((np.concatenate(scores) - np.repeat(bases, counts)) * scale).astype(np.int64)
    positive = np.flatnonzero(gains > 0)  # never better than the default: never strictly improves an answer
    bounds = np.cumsum([0, *counts]).tolist()
    cuts = np.searchsorted(positive, bounds).tolist()
    return [
        (gains[lo:hi], positive[cuts[i] : cuts[i + 1]] - lo)
        for i, (lo, hi) in enumerate(zip(bounds[:-1], bounds[1:], strict=True))
    ]


def _column_cap(
    kept: list[tuple[np.ndarray, np.ndarray]], max_batches_per_worker: int | None, max_columns: int | None
) -> int | None:
    """The most batch columns one worker keeps (None: all); see :func:`solve_assignment`."""
    cap = max_batches_per_worker
    if max_columns is not None:
        total = sum(k.size for _, k in kept)
        if total > max_columns:
            busy = sum(1 for _, k in kept if k.size)
            scale_cap = max(MIN_COLUMNS_PER_WORKER, max_columns // max(1, busy))
            cap = scale_cap if cap is None else min(cap, scale_cap)
    return cap


@dataclass
class _Columns:
    """The model's variables: per variable its worker, batch index (-2: charge) and scaled gain;
    ``order_members``/``order_vars``: the order index and variable of every batch slot (-1: padding)."""

    n: int
    worker_of: np.ndarray
    j_of: np.ndarray
    gain_of: np.ndarray
    order_members: list[np.ndarray]
    order_vars: list[np.ndarray]


def _add_columns(
    proto: Any,
    workers: Sequence[WorkerChoices],
    kept: list[tuple[np.ndarray, np.ndarray]],
    cap: int | None,
    scale: float,
) -> _Columns:
    """One variable per kept batch (and charge) of each worker, worker by worker, with the worker's
    at-most-one constraint (the variables themselves are added by :func:`_add_orders_and_objective`)."""
    var_worker: list[np.ndarray] = []
    var_j: list[np.ndarray] = []
    var_gain: list[np.ndarray] = []
    order_members: list[np.ndarray] = []
    order_vars: list[np.ndarray] = []
    n = 0
    for wi, wc in enumerate(workers):
        first = n
        base_kind, base = wc.default
        gains, keep = kept[wi]
        if gains.size:
            if cap is not None and keep.size > cap:
                # the best by gain; ties: the lower batch index (a stable sort, deterministic)
                keep = np.sort(keep[np.argsort(-gains[keep], kind="stable")[:cap]])
            if keep.size:
                members = _members(wc.batches)[keep]
                ids = np.arange(n, n + keep.size, dtype=np.int64)
                var_worker.append(np.full(keep.size, wi, dtype=np.int64))
                var_j.append(keep)
                var_gain.append(gains[keep])
                order_members.append(members.ravel())
                order_vars.append(np.repeat(ids, members.shape[1]))
                n += keep.size
        if wc.charge_score is not None and base_kind == "hold":
            g = int(round((wc.charge_score - base) * scale))
            if g > 0:
                var_worker.append(np.array([wi]))
                var_j.append(np.array([-2]))  # -2 marks the charge variable
                var_gain.append(np.array([g]))
                n += 1
        if n - first > 1:
            proto.constraints.add().at_most_one.literals.extend(range(first, n))
    if n == 0:
        empty = np.zeros(0, dtype=np.int64)
        return _Columns(0, empty, empty, empty, order_members, order_vars)
    worker_of, j_of, gain_of = np.concatenate(var_worker), np.concatenate(var_j), np.concatenate(var_gain)
    return _Columns(n, worker_of, j_of, gain_of, order_members, order_vars)


def _add_orders_and_objective(proto: Any, cols: _Columns) -> None:
    """The 0/1 variables, every order in at most one chosen batch, and the objective (the gains)."""
    n = cols.n
    proto.variables.extend([_BOOL] * n)
    if cols.order_members:
        om = np.concatenate(cols.order_members)
        ov = np.concatenate(cols.order_vars)
        valid = om >= 0
        om, ov = om[valid], ov[valid]
        order = np.argsort(om, kind="stable")
        om, ov = om[order], ov[order]
        cuts = np.flatnonzero(np.diff(om)) + 1
        for group in np.split(ov, cuts):
            if group.size > 1:
                proto.constraints.add().at_most_one.literals.extend(group.tolist())
    # CP-SAT minimises: maximise sum(gain * x) as minimise sum(-gain * x), reported scaled by -1
    proto.objective.vars.extend(range(n))
    proto.objective.coeffs.extend((-cols.gain_of).tolist())
    proto.objective.scaling_factor = -1.0


def _add_hint(proto: Any, cols: _Columns, greedy: list[tuple[str, int]]) -> None:
    """The greedy answer as the search's starting hint."""
    lookup = {wj: v for v, wj in enumerate(zip(cols.worker_of.tolist(), cols.j_of.tolist(), strict=True))}
    hinted = (lookup.get((wi, j if k == "assign" else -2)) for wi, (k, j) in enumerate(greedy) if k != "hold")
    hint = [h for h in hinted if h is not None]
    proto.solution_hint.vars.extend(hint)
    proto.solution_hint.values.extend([1] * len(hint))


def _solver(
    time_limit_s: float, deadline: float | None, reproducible: bool, work_per_second: float = WORK_PER_SECOND
) -> cp_model.CpSolver:
    """CP-SAT single-threaded with a fixed seed, its search bounded by work (``work_per_second`` x the limit) or by
    the clock."""
    solver = cp_model.CpSolver()
    solver.parameters.num_workers = 1
    solver.parameters.random_seed = 0
    # Measured on these small set-packing models (the 25 largest epochs of a baseline day, all
    # solved to the same optima): presolve off halves the solve time; probing off halves it
    # again (median 34 -> 16 ms); linearization level 2 (the set-packing LP) halves the worst
    # case (101 -> 48 ms).
    solver.parameters.cp_model_presolve = False
    solver.parameters.cp_model_probing_level = 0
    solver.parameters.linearization_level = 2
    if reproducible:  # bounded by work, not by the clock: the answer does not depend on the machine's load
        solver.parameters.max_deterministic_time = max(1e-4, work_per_second * float(time_limit_s))
    else:
        limit = float(time_limit_s) if deadline is None else min(float(time_limit_s), deadline - time.perf_counter())
        solver.parameters.max_time_in_seconds = max(0.001, limit)
    return solver
