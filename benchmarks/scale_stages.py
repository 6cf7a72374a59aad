"""Per-epoch cost by stage at the scale presets: where a Myopic-ILP and a NeurADP decision spend their time.

Run: .venv/bin/python benchmarks/scale_stages.py [--scenario scale-50x100,scale-100x200] [--epochs 30]
     [--clock] [--slowest 3] [--json]  (the other options are benchmarks/scale.py's)

The window, floor and policies are benchmarks/scale.py's (day 0, seed 0, epochs 150-179 after 4 warm-up
epochs, the floor following Myopic-ILP, NeurADP an untrained network of the preset's shape deciding the
same states). While it runs, the functions each stage is made of are wrapped by timers (nothing in
``app`` changes; unwrapped again at the end), which record the stage's own time per decision, the time
of the stages they call taken out:

- ``enumeration``: ``EpochState.options_for`` (each worker's feasible batches, the pruned ones above
  ``NEAREST_ORDERS`` orders), less ``allotment``: ``allot_orders`` (which orders each worker's batches
  are built from);
- ``scoring``: Myopic-ILP's immediate scores (``MyopicILP.choices`` less enumeration);
- ``features``: NeurADP's candidate rows and their post-decision features (``build_candidates``), less
  ``movement``: ``walk_routes`` (every candidate row's step of the epoch);
- ``forward``: the value network's forward pass (``NeurADPPolicy.values``);
- ``ilp_build``: the ILP's inputs (NeurADP's ``worker_choices``) and model (``solve_assignment`` up to the
  search: gains, column cap, the proto, the greedy hint, the solver's parameters);
- ``search``: ``CpSolver.solve`` (CP-SAT itself; its deterministic time, status and the model's size are
  recorded with it);
- ``read``: reading the answer (``solve_assignment`` after the search, ``decision_from_assignment``,
  NeurADP's ``to_option_indices``);
- ``gc``: the garbage collector's pauses (``gc.callbacks``), taken out of the stage they fell in;
- ``other``: the decision's own time (as benchmarks/scale.py measures it) less the sum of the stages.

Per stage: p50, p99 and max over the window (ms) and its share of the window's decision time; then the
slowest epochs stage by stage. The wrappers cost a few microseconds a call (about fifteen calls a
decision), so the decision times match benchmarks/scale.py's.
"""

from __future__ import annotations

import contextlib
import functools
import gc
import json
import statistics
import time
from collections import defaultdict
from collections.abc import Callable, Iterator
from typing import Any

import scale
from _common import p99
from ortools.sat.python import cp_model

import app.policies.base as base_mod
import app.policies.ilp as ilp_mod
import app.policies.myopic as myopic_mod
import app.policies.neuradp.features as features_mod
import app.policies.neuradp.policy as neuradp_mod
from app.domain.warehouse import Warehouse
from app.policies.base import Decision, EpochState, Policy

STAGES = ("enumeration", "allotment", "scoring", "features", "movement", "forward", "ilp_build", "search", "read", "gc")
#: a decision slower than this is "over budget" (the issue's p99 goal at 100 workers)
BUDGET_MS = 500.0


class StageClock:
    """Each wrapped stage's own time (seconds) for the decision in progress, and its searches.

    A wrapped call pushes a frame; on return its elapsed time less its wrapped callees' goes to its stage,
    and the whole elapsed time to its caller's callees. ``solve_assignment``'s own time is split at the end
    of its search into model building (before) and reading the answer (after)."""

    def __init__(self) -> None:
        self.acc: dict[str, float] = defaultdict(float)
        self.searches: list[dict[str, Any]] = []
        self._stack: list[float] = []
        self._search_end: float | None = None
        self._child_at_end = 0.0
        self._gc_start = 0.0

    def take(self) -> dict[str, Any]:
        """The stages (ms) and searches recorded since the last call, and a fresh start."""
        out: dict[str, Any] = {s: self.acc.get(s, 0.0) * 1e3 for s in STAGES}
        out["searches"] = self.searches
        self.acc = defaultdict(float)
        self.searches = []
        return out

    def _close(self, t0: float) -> tuple[float, float, float]:
        """Pops the frame started at ``t0``: (its elapsed time, its callees' time, the end instant)."""
        end = time.perf_counter()
        elapsed = end - t0
        child = self._stack.pop()
        if self._stack:
            self._stack[-1] += elapsed
        return elapsed, child, end

    def stage(self, name: str, fn: Callable[..., Any]) -> Callable[..., Any]:
        @functools.wraps(fn)
        def timed(*args: Any, **kw: Any) -> Any:
            self._stack.append(0.0)
            t0 = time.perf_counter()
            try:
                return fn(*args, **kw)
            finally:
                elapsed, child, _ = self._close(t0)
                self.acc[name] += elapsed - child

        return timed

    def solve_assignment(self, fn: Callable[..., Any]) -> Callable[..., Any]:
        @functools.wraps(fn)
        def timed(*args: Any, **kw: Any) -> Any:
            self._stack.append(0.0)
            self._search_end = None
            t0 = time.perf_counter()
            try:
                return fn(*args, **kw)
            finally:
                elapsed, child, end = self._close(t0)
                read = 0.0
                if self._search_end is not None:  # after the search: its own time less its callees' since then
                    read = (end - self._search_end) - (child - self._child_at_end)
                self.acc["read"] += read
                self.acc["ilp_build"] += elapsed - child - read

        return timed

    def search(self, fn: Callable[..., Any]) -> Callable[..., Any]:
        @functools.wraps(fn)
        def timed(solver: cp_model.CpSolver, model: cp_model.CpModel, *args: Any, **kw: Any) -> Any:
            self._stack.append(0.0)
            c0, t0 = time.process_time(), time.perf_counter()
            try:
                return fn(solver, model, *args, **kw)
            finally:
                cpu = time.process_time() - c0
                elapsed, child, end = self._close(t0)
                self.acc["search"] += elapsed - child
                resp = solver.response_proto
                self.searches.append(
                    {
                        "ms": elapsed * 1e3,
                        "cpu_ms": cpu * 1e3,
                        "status": solver.status_name(resp.status),
                        "deterministic_time": float(resp.deterministic_time),
                        "columns": len(model.proto.variables),
                        "rows": len(model.proto.constraints),
                    }
                )
                self._search_end = end
                self._child_at_end = self._stack[-1] if self._stack else 0.0

        return timed

    def gc_callback(self, phase: str, info: dict[str, Any]) -> None:
        if phase == "start":
            self._gc_start = time.perf_counter()
            return
        d = time.perf_counter() - self._gc_start
        self.acc["gc"] += d
        if self._stack:  # out of the stage it fell in
            self._stack[-1] += d


@contextlib.contextmanager
def installed(clock: StageClock) -> Iterator[StageClock]:
    """The stages' functions wrapped by ``clock`` (see the module's docstring) while the block runs."""
    patches: list[tuple[Any, str, Callable[..., Any]]] = [
        (EpochState, "options_for", clock.stage("enumeration", EpochState.options_for)),
        (base_mod, "allot_orders", clock.stage("allotment", base_mod.allot_orders)),
        (myopic_mod.MyopicILP, "choices", clock.stage("scoring", myopic_mod.MyopicILP.choices)),
        (neuradp_mod, "build_candidates", clock.stage("features", neuradp_mod.build_candidates)),
        (features_mod, "walk_routes", clock.stage("movement", features_mod.walk_routes)),
        (neuradp_mod.NeurADPPolicy, "values", clock.stage("forward", neuradp_mod.NeurADPPolicy.values)),
        (neuradp_mod, "worker_choices", clock.stage("ilp_build", neuradp_mod.worker_choices)),
        (myopic_mod, "solve_assignment", clock.solve_assignment(myopic_mod.solve_assignment)),
        (neuradp_mod, "solve_assignment", clock.solve_assignment(neuradp_mod.solve_assignment)),
        (cp_model.CpSolver, "solve", clock.search(cp_model.CpSolver.solve)),
        (myopic_mod, "decision_from_assignment", clock.stage("read", myopic_mod.decision_from_assignment)),
        (neuradp_mod, "decision_from_assignment", clock.stage("read", neuradp_mod.decision_from_assignment)),
        (neuradp_mod, "to_option_indices", clock.stage("read", neuradp_mod.to_option_indices)),
    ]
    saved = [(owner, attr, owner.__dict__[attr]) for owner, attr, _ in patches]
    for owner, attr, fn in patches:
        setattr(owner, attr, fn)
    gc.callbacks.append(clock.gc_callback)
    try:
        yield clock
    finally:
        gc.callbacks.remove(clock.gc_callback)
        for owner, attr, fn in saved:
            setattr(owner, attr, fn)


@contextlib.contextmanager
def capped_work(work: float) -> Iterator[None]:
    """While the block runs, a reproducible search whose model the column cap (``max_columns``) pruned gets ``work``
    units of CP-SAT work per second of its limit (:data:`app.policies.ilp.PRUNED_WORK_PER_SECOND`, set for the
    block); a model the cap leaves alone, as at the paper's size, is searched as before."""
    saved = ilp_mod.PRUNED_WORK_PER_SECOND
    ilp_mod.PRUNED_WORK_PER_SECOND = work
    try:
        yield
    finally:
        ilp_mod.PRUNED_WORK_PER_SECOND = saved


class Staged:
    """A policy whose every decision from epoch ``first`` on leaves its stages in ``rows``; with ``work``,
    :data:`app.policies.ilp.WORK_PER_SECOND` is that while it decides; with ``capped``, the search of a model the
    column cap pruned gets that work per second (:func:`capped_work`)."""

    def __init__(
        self, inner: Policy, clock: StageClock, first: int, work: float | None = None, capped: float | None = None
    ) -> None:
        self.inner = inner
        self.name = inner.name
        self.clock = clock
        self.first = first
        self.work = work
        self.capped = capped
        self.rows: list[dict[str, Any]] = []

    def decide(self, state: EpochState) -> Decision:
        saved = ilp_mod.WORK_PER_SECOND
        if self.work is not None:
            ilp_mod.WORK_PER_SECOND = self.work
        self.clock.take()
        try:
            with capped_work(self.capped) if self.capped is not None else contextlib.nullcontext():
                d = self.inner.decide(state)
        finally:
            ilp_mod.WORK_PER_SECOND = saved
        stages = self.clock.take()
        if state.epoch >= self.first:
            self.rows.append(stages)
        return d


def merged(timed: list[dict[str, float]], staged: list[dict[str, Any]]) -> list[dict[str, Any]]:
    """Each measured decision's time (benchmarks/scale.py's row) with its stages and ``other`` (the rest)."""
    assert len(timed) == len(staged), (len(timed), len(staged))
    out = []
    for t, s in zip(timed, staged, strict=True):
        row = {**t, **s}
        row["other"] = t["ms"] - sum(s[k] for k in STAGES)
        out.append(row)
    return out


def stage_summary(rows: list[dict[str, Any]]) -> dict[str, Any]:
    """p50 / p99 / max of each stage and its share of the window's decision time; the cross-check."""
    total = sum(r["ms"] for r in rows)
    out: dict[str, Any] = {"epochs": len(rows)}
    for k in (*STAGES, "other"):
        xs = [r[k] for r in rows]
        out[k] = {"p50": statistics.median(xs), "p99": p99(xs), "max": max(xs), "share": sum(xs) / total}
    ms = [r["ms"] for r in rows]
    out["decision"] = {"p50": statistics.median(ms), "p99": p99(ms), "max": max(ms), "share": 1.0}
    cpu = [r["cpu_ms"] for r in rows]
    out["decision_cpu"] = {"p50": statistics.median(cpu), "p99": p99(cpu), "max": max(cpu)}
    covered = [(r["ms"] - r["other"]) / r["ms"] for r in rows]
    out["stages_over_decision"] = {"min": min(covered), "median": statistics.median(covered)}
    searches = [s for r in rows for s in r["searches"]]
    work = sum(s["deterministic_time"] for s in searches)
    out["search_ms_per_work_unit"] = sum(s["ms"] for s in searches) / work if work > 0 else float("nan")
    out["search_cpu_ms_per_work_unit"] = sum(s["cpu_ms"] for s in searches) / work if work > 0 else float("nan")
    out["fallbacks"] = sum(1 for r in rows if r["fallback"])
    out["not_optimal"] = sum(1 for r in rows if not r["optimal"])
    over = [r for r in rows if r["ms"] > BUDGET_MS]
    out["over_budget"] = {
        "epochs": len(over),
        "epochs_cpu": sum(1 for r in rows if r["cpu_ms"] > BUDGET_MS),
        "search_share": sum(r["search"] for r in over) / max(1e-9, sum(r["ms"] for r in over)),
        "not_optimal": sum(1 for r in over if any(s["status"] != "OPTIMAL" for s in r["searches"])),
    }
    return out


def slowest_line(r: dict[str, Any]) -> str:
    parts = " + ".join(f"{k} {r[k]:.0f}" for k in (*STAGES, "other") if abs(r[k]) >= 0.5)
    srch = "; ".join(
        f"{s['status']}, {s['deterministic_time']:.3f} work units, {s['columns']:,} columns, {s['rows']:,} rows"
        for s in r["searches"]
    )
    return f"epoch {r['epoch']:.0f} ({r['orders']:.0f} orders): {r['ms']:.0f} ms = {parts}  [search: {srch or 'none'}]"


def print_policy(name: str, rows: list[dict[str, Any]], summ: dict[str, Any], slowest: int) -> None:
    d, c = summ["decision"], summ["decision_cpu"]
    print(
        f"  {name}: {summ['epochs']} epochs, decision p50 {d['p50']:.0f}  p99 {d['p99']:.0f}  max {d['max']:.0f} ms "
        f"(CPU p50 {c['p50']:.0f}  p99 {c['p99']:.0f}  max {c['max']:.0f})"
    )
    print(f"    {'stage':12s} {'p50 ms':>8s} {'p99 ms':>8s} {'max ms':>8s} {'share':>7s}")
    for k in (*STAGES, "other"):
        s = summ[k]
        if s["max"] < 0.05 and abs(s["share"]) < 1e-4:
            continue
        print(f"    {k:12s} {s['p50']:8.1f} {s['p99']:8.1f} {s['max']:8.1f} {s['share']:7.1%}")
    cov = summ["stages_over_decision"]
    ob = summ["over_budget"]
    print(
        f"    sum of the stages / decision time: median {cov['median']:.1%}, min {cov['min']:.1%}; search "
        f"{summ['search_ms_per_work_unit']:.0f} ms ({summ['search_cpu_ms_per_work_unit']:.0f} CPU) per unit of CP-SAT "
        f"work (window); not optimal {summ['not_optimal']}, fallbacks {summ['fallbacks']}; "
        f"over {BUDGET_MS:.0f} ms: {ob['epochs']} epochs ({ob['epochs_cpu']} in CPU time; "
        f"search {ob['search_share']:.0%} of their time, "
        f"{ob['not_optimal']} stopped by the limit)"
    )
    for r in sorted(rows, key=lambda r: -r["ms"])[:slowest]:
        print("    slowest " + slowest_line(r))


def parse_variant(spec: str) -> tuple[str, str, dict[str, Any]]:
    """``LABEL=BASE:key=value,...`` (BASE ``myopic-ilp`` or ``neuradp``; keys ``nearest``, ``max_columns``,
    ``max_rows``: a count or ``none``; ``work``: WORK_PER_SECOND; ``capped_work``: the work per second of a search
    whose model the column cap pruned, :func:`capped_work`) as (label, base, settings)."""
    label, _, rest = spec.partition("=")
    base, _, kvs = rest.partition(":")
    if base not in ("myopic-ilp", "neuradp") or not label:
        raise SystemExit(f"--variant {spec!r}: LABEL=myopic-ilp:key=value,... or LABEL=neuradp:...")
    kw: dict[str, Any] = {}
    for item in [x for x in kvs.split(",") if x]:
        key, _, value = item.partition("=")
        if key in ("work", "capped_work"):
            kw[key] = float(value)
        elif key in ("nearest", "max_columns", "max_rows"):
            kw[key] = None if value == "none" else int(value)
        else:
            raise SystemExit(f"--variant {spec!r}: unknown key {key!r}")
    return label, base, kw


def staged_policies(
    wh: Warehouse, a: Any, clock: StageClock, variants: list[tuple[str, str, dict[str, Any]]]
) -> dict[str, Staged]:
    """benchmarks/scale.py's policies, then each variant (its base policy with other settings), all staged."""
    out = {p: Staged(pol, clock, a.first_epoch) for p, pol in scale.make_policies(wh, a).items()}
    for label, base, kw in variants:
        pol = scale.make_policies(wh, type(a)(**{**vars(a), "policies": base}))[base]
        for k, v in kw.items():
            if k not in ("work", "capped_work"):
                setattr(pol, k, v)
        out[label] = Staged(pol, clock, a.first_epoch, kw.get("work"), kw.get("capped_work"))
    return out


def print_variant(label: str, base: str, rows: list[dict[str, Any]], ref: list[dict[str, Any]]) -> None:
    """A variant's answers against its base policy's on the same states (objective, orders handed out)."""
    rel = [(r["objective"] - b["objective"]) / max(1e-9, abs(b["objective"])) for r, b in zip(rows, ref, strict=True)]
    worse = sum(1 for x in rel if x < -1e-12)
    better = sum(1 for x in rel if x > 1e-12)
    assigned = sum(r["assigned"] - b["assigned"] for r, b in zip(rows, ref, strict=True))
    print(
        f"    {label} against {base} on the same states: objective mean {statistics.fmean(rel):+.3%}, worst "
        f"{min(rel):+.3%} ({worse} epochs worse, {better} better); orders handed out {assigned:+.0f} over the window"
    )


def main() -> None:
    ap = scale.parser(__doc__.split("\n")[0])
    ap.add_argument("--slowest", type=int, default=3, help="slowest epochs shown stage by stage")
    ap.add_argument(
        "--variant",
        action="append",
        default=[],
        help="LABEL=BASE:key=value,... also decides the same states (e.g. myopic-w0.1=myopic-ilp:work=0.1)",
    )
    ap.set_defaults(reference=0)
    a = ap.parse_args()
    variants = [parse_variant(v) for v in a.variant]
    report: dict[str, Any] = {}
    for name in [s.strip() for s in a.scenario.split(",") if s.strip()]:
        clock = StageClock()
        staged: dict[str, Staged] = {}

        def policies(wh: Warehouse, clock: StageClock = clock, staged: dict[str, Staged] = staged) -> dict[str, Policy]:
            staged.update(staged_policies(wh, a, clock, variants))
            return dict(staged)

        with installed(clock):
            out, timed = scale.run_scenario(name, a, policies)
        report[name] = {"workers": out["workers"], "orders_per_epoch_max": out["orders_per_epoch_max"]}
        if not a.json:
            print(
                f"{name}: {out['workers']} workers, orders per epoch median {out['orders_per_epoch_median']:.0f} "
                f"max {out['orders_per_epoch_max']}, epochs {a.first_epoch}..{a.first_epoch + a.epochs - 1}, "
                f"limit {a.limit} s ({'clock' if a.clock else 'work'})",
                flush=True,
            )
        for p, st in staged.items():
            rows = merged(timed.rows[p], st.rows)
            summ = stage_summary(rows)
            report[name][p] = {"stages": summ, "epochs": rows}
            if not a.json:
                print_policy(p, rows, summ, a.slowest)
        for label, base, _ in variants:
            if base in timed.rows and not a.json:
                print_variant(label, base, timed.rows[label], timed.rows[base])
    if a.json:
        print(json.dumps(report, indent=2, default=float))


if __name__ == "__main__":
    main()
