"""The assignment ILP's model building: a reused model is the model a new CpModel gives, and so is its answer."""

from __future__ import annotations

import numpy as np
from ortools.sat.python import cp_model

from app.policies import ilp
from app.policies.ilp import WorkerChoices, greedy_assignment, solve_assignment


def _choices(seed: int, workers: int = 6, orders: int = 9) -> list[WorkerChoices]:
    rng = np.random.default_rng(seed)
    out = []
    for w in range(workers):
        m = int(rng.integers(0, 12))
        batches = np.full((m, 2), -1, dtype=np.int64)
        for j in range(m):
            size = int(rng.integers(1, 3))
            batches[j, :size] = rng.choice(orders, size=size, replace=False)
        scores = rng.normal(1.0, 1.0, size=m).round(2)  # rounded: ties between batches and workers
        charge = float(rng.normal(0.0, 0.5)) if w % 2 else None
        out.append(WorkerChoices(batches, scores, 0.0, charge, charge is None or bool(rng.integers(0, 2))))
    return out


def _fresh_proto(workers: list[WorkerChoices]) -> str:
    """The model of ``workers`` written into a new CpModel (what the solver read before models were reused)."""
    model = cp_model.CpModel()
    kept = [ilp._gains(wc, ilp.SCALE) for wc in workers]
    cols = ilp._add_columns(model.proto, workers, kept, None, ilp.SCALE)
    if cols.n:
        ilp._add_orders_and_objective(model.proto, cols)
        ilp._add_hint(model.proto, cols, greedy_assignment(workers)[0])
    return str(model.proto)


def test_reused_model_is_the_fresh_model_and_gives_the_same_answer() -> None:
    """After any earlier solve, the reused model holds exactly the fresh model's proto, and answers repeat."""
    cases = [_choices(seed) for seed in range(12)]
    first = [solve_assignment(c) for c in cases]
    for c in cases:
        solve_assignment(c)  # leaves its model in this thread's reused CpModel
        model = ilp._empty_model()
        assert str(model.proto) == str(cp_model.CpModel().proto)
        kept = [ilp._gains(wc, ilp.SCALE) for wc in c]
        cols = ilp._add_columns(model.proto, c, kept, None, ilp.SCALE)
        if cols.n:
            ilp._add_orders_and_objective(model.proto, cols)
            ilp._add_hint(model.proto, cols, greedy_assignment(c)[0])
        assert str(model.proto) == _fresh_proto(c)
    again = [solve_assignment(c) for c in reversed(cases)][::-1]
    for a, b in zip(first, again, strict=True):
        assert (a.choices, a.objective, a.bound, a.status) == (b.choices, b.objective, b.bound, b.status)


def _greedy_reference(workers: list[WorkerChoices]) -> list[tuple[str, int]]:
    """The greedy answer worker by worker: all positive gains, best first (ties: worker, then batch; charge -1)."""
    gains = []
    for wi, wc in enumerate(workers):
        kind, base = wc.default
        gains += [(float(s) - base, wi, j) for j, s in enumerate(wc.batch_scores)]
        if wc.charge_score is not None and kind == "hold":
            gains.append((wc.charge_score - base, wi, -1))
    choices = [(wc.default[0], -1) for wc in workers]
    done, used = set(), set()
    for _, wi, j in sorted((-g, wi, j) for g, wi, j in gains if g > 0):
        if wi in done:
            continue
        orders = {int(o) for o in workers[wi].batches[j] if o >= 0} if j >= 0 else set()
        if orders & used:
            continue
        used |= orders
        choices[wi] = ("assign", j) if j >= 0 else ("charge", -1)
        done.add(wi)
    return choices


def test_greedy_assignment_is_the_reference_greedy() -> None:
    """greedy_assignment takes the same actions as the plain worker-by-worker greedy, ties and charges included."""
    for seed in range(40):
        c = _choices(seed, workers=1 + seed % 8)
        choices, obj = greedy_assignment(c)
        assert choices == _greedy_reference(c)
        assert obj == ilp.objective_of(c, choices)


def test_all_gains_are_each_workers_own() -> None:
    """The gains computed over all workers at once are each worker's own, and so are its positive batches."""
    for seed in range(20):
        c = _choices(seed)
        for wc, (gains, keep) in zip(c, ilp._all_gains(c, ilp.SCALE), strict=True):
            own = np.rint((np.asarray(wc.batch_scores, dtype=np.float64) - wc.default[1]) * ilp.SCALE).astype(np.int64)
            assert gains.dtype == own.dtype and gains.tobytes() == own.tobytes()
            assert keep.dtype == np.int64 and keep.tolist() == np.flatnonzero(own > 0).tolist()


def test_a_model_the_column_cap_prunes_gets_the_pruned_work_budget(monkeypatch) -> None:  # type: ignore[no-untyped-def]
    """A search whose model the column cap pruned gets PRUNED_WORK_PER_SECOND, an unpruned one WORK_PER_SECOND."""
    seen: list[float] = []
    real = ilp._solver

    def solver(time_limit_s: float, deadline: float | None, reproducible: bool, work: float) -> cp_model.CpSolver:
        seen.append(work)
        return real(time_limit_s, deadline, reproducible, work)

    monkeypatch.setattr(ilp, "_solver", solver)
    workers = _choices(3, workers=8, orders=12)
    columns = sum(k.size for _, k in ilp._all_gains(workers, ilp.SCALE))
    assert columns > 4
    solve_assignment(workers)  # no cap
    solve_assignment(workers, max_columns=10_000)  # a cap the model stays under
    solve_assignment(workers, max_columns=4)  # a cap that prunes
    assert seen == [ilp.WORK_PER_SECOND, ilp.WORK_PER_SECOND, ilp.PRUNED_WORK_PER_SECOND]
    assert ilp.PRUNED_WORK_PER_SECOND < ilp.WORK_PER_SECOND
