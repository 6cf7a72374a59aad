"""What the scale pruning costs: the pruned ILP against the unpruned one on the busiest epochs, both policies.

Run: .venv/bin/python benchmarks/pruning_cost.py [--scenario scale-50x100] [--busiest 2] [--long 20]
     [--configs shipped,pruned,allotted,unpruned] [--json]  (window options: benchmarks/scale.py's)
     .venv/bin/python benchmarks/pruning_cost.py --headroom 2  (the paper's size: how far from the knobs)

For each preset (``--scenario``; ``baseline`` gives the paper's size for reference), the window of
benchmarks/scale.py (day 0, seed 0, epochs 150-179 from an empty morning) is played with the floor following
Myopic-ILP; on its ``--busiest`` epochs (most orders offered), Myopic-ILP and NeurADP (benchmarks/scale.py's
untrained network of the preset's shape, unless ``--model``) decide the same state under each configuration:

- ``shipped``: the defaults (``NEAREST_ORDERS`` allotment, ``MAX_COLUMNS``, NeurADP's ``MAX_ROWS``), the 1 s
  limit bounded by work (``WORK_PER_SECOND``): what a decision does;
- ``pruned``: the same model solved on the clock with ``--long`` seconds (to optimality where it gets there);
- ``allotted``: the allotment alone (no row/column cap), ``--long`` seconds;
- ``unpruned``: every feasible batch of every worker, no cap, ``--long`` seconds;
- ``NAME=key:value,...`` (extra, on top of ``shipped``): any of ``nearest``, ``max_columns``, ``max_rows`` (a
  count or ``none``), ``limit`` (seconds), ``clock`` (0/1), ``work`` (``WORK_PER_SECOND`` for that
  configuration); with one in the list, separate the configurations by ``;``
  (``--configs "shipped;unpruned;c2000=max_columns:2000"``).

A batch's score is the same in every configuration (Myopic-ILP: its immediate reward; NeurADP: immediate +
gamma * V of its post-decision state, a row's features depend on its state and batch only), so every answer
is a feasible answer of the unpruned model and the objectives compare directly: "loss" = (unpruned best
objective - objective) / |unpruned best|, and against the unpruned model's CP-SAT bound. Per configuration:
status, objective, orders assigned, the model's size (CP-SAT variables = batch and charge columns,
constraints = one per worker and per order shared by two columns or more), the decision's wall and CPU time
and its search. Stage timers: benchmarks/scale_stages.py's.
"""

from __future__ import annotations

import json
import statistics
import time
from collections.abc import Callable
from dataclasses import dataclass
from typing import Any

import scale
from ortools.sat.python import cp_model
from scale import orders_assigned
from scale_stages import StageClock, installed

import app.policies.ilp as ilp_mod
from app.domain.params import scenario
from app.domain.warehouse import Warehouse
from app.policies.base import Decision, EpochState, Policy
from app.policies.myopic import MAX_COLUMNS, NEAREST_ORDERS, MyopicILP
from app.policies.neuradp.model import default_model_for
from app.policies.neuradp.policy import MAX_ROWS, NeurADPPolicy
from sim_client.arrivals import OrderGenerator
from sim_client.fleet import generate_fleet
from sim_client.simulator import simulate_day

DEFAULT_CONFIGS = "shipped,pruned,allotted,unpruned"


@dataclass(frozen=True)
class Config:
    """One way to decide: the pruning, the limit and what bounds it."""

    name: str
    nearest: int | None = NEAREST_ORDERS
    max_columns: int | None = MAX_COLUMNS
    max_rows: int | None = MAX_ROWS
    limit: float = 1.0
    clock: bool = False
    work: float | None = None  # WORK_PER_SECOND while it decides (None: the library's)


def named_configs(long_s: float) -> dict[str, Config]:
    return {
        "shipped": Config("shipped"),
        "pruned": Config("pruned", limit=long_s, clock=True),
        "allotted": Config("allotted", max_columns=None, max_rows=None, limit=long_s, clock=True),
        "unpruned": Config("unpruned", nearest=None, max_columns=None, max_rows=None, limit=long_s, clock=True),
    }


def parse_config(spec: str, long_s: float) -> Config:
    """``shipped`` etc. (see the module's docstring) or ``NAME=key:value,...`` on top of ``shipped``."""
    known = named_configs(long_s)
    if "=" not in spec:
        return known[spec]
    name, _, rest = spec.partition("=")
    kw: dict[str, Any] = {}
    for item in rest.split(","):
        key, _, value = item.partition(":")
        if key in ("nearest", "max_columns", "max_rows"):
            kw[key] = None if value == "none" else int(value)
        elif key in ("limit", "work"):
            kw[key] = float(value)
        elif key == "clock":
            kw[key] = value not in ("0", "false")
        else:
            raise SystemExit(f"unknown configuration key {key!r} in {spec!r}")
    return Config(name, **kw)


def configure(pol: Policy, cfg: Config) -> Policy:
    """``pol`` (Myopic-ILP or NeurADP) set to decide as ``cfg`` says."""
    assert isinstance(pol, MyopicILP | NeurADPPolicy)
    pol.nearest, pol.max_columns = cfg.nearest, cfg.max_columns
    pol.time_limit_s, pol.reproducible = cfg.limit, not cfg.clock
    if isinstance(pol, NeurADPPolicy):
        pol.max_rows = cfg.max_rows
    return pol


def decide_once(pol: Policy, cfg: Config, st: EpochState, clock: StageClock) -> dict[str, Any]:
    """One decision of a fresh copy of ``st`` under ``cfg``: its answer, model, time and stages."""
    fresh = EpochState(st.warehouse, st.epoch, st.now, st.workers, st.orders)
    saved = ilp_mod.WORK_PER_SECOND
    if cfg.work is not None:
        ilp_mod.WORK_PER_SECOND = cfg.work
    try:
        clock.take()
        c, t = time.process_time(), time.perf_counter()
        d = configure(pol, cfg).decide(fresh)
        ms, cpu = (time.perf_counter() - t) * 1e3, (time.process_time() - c) * 1e3
        stages = clock.take()
    finally:
        ilp_mod.WORK_PER_SECOND = saved
    srch = stages["searches"][-1] if stages["searches"] else {"columns": 0, "rows": 0, "deterministic_time": 0.0}
    return {
        "config": cfg.name,
        "status": f"{d.info.get('status')}{' (greedy fallback)' if d.fallback else ''}",
        "optimal": d.optimal,
        "fallback": d.fallback,
        "objective": d.objective,
        "bound": d.bound,
        "orders": orders_assigned(d),
        "columns": srch["columns"],
        "rows": srch["rows"],
        "work": srch["deterministic_time"],
        "ms": ms,
        "cpu_ms": cpu,
        "enumeration_ms": stages["enumeration"] + stages["allotment"],
        "scoring_ms": stages["scoring"] + stages["features"] + stages["movement"] + stages["forward"],
        "build_ms": stages["ilp_build"],
        "search_ms": stages["search"],
    }


def with_losses(rows: list[dict[str, Any]]) -> None:
    """Each row's loss against the best answer known for the unpruned model (the best objective of all rows:
    every answer is feasible there) and against the ``unpruned`` row's CP-SAT bound (when it has one); orders
    assigned against the ``unpruned`` row's."""
    best = max(r["objective"] for r in rows)
    ref = next((r for r in rows if r["config"] == "unpruned"), None)
    bound = ref["bound"] if ref is not None and ref["bound"] is not None else float("nan")
    for r in rows:
        r["loss"] = (best - r["objective"]) / abs(best)
        r["loss_vs_bound"] = (bound - r["objective"]) / abs(bound)
        r["orders_vs_unpruned"] = r["orders"] - ref["orders"] if ref is not None else float("nan")


def print_rows(policy: str, rows: list[dict[str, Any]]) -> None:
    print(f"    {policy}:")
    print(
        f"      {'config':14s} {'status':26s} {'objective':>10s} {'loss':>7s} {'vs bound':>8s} {'orders':>6s} "
        f"{'columns':>8s} {'rows':>6s} {'work':>6s} {'wall ms':>8s} {'CPU ms':>7s} {'enum':>6s} {'score':>6s} "
        f"{'build':>6s} {'search':>7s}"
    )
    for r in rows:
        print(
            f"      {r['config']:14s} {str(r['status']):26s} {r['objective']:10.2f} {r['loss']:7.2%} "
            f"{r['loss_vs_bound']:8.2%} {r['orders']:6d} {r['columns']:8,d} {r['rows']:6,d} {r['work']:6.3f} "
            f"{r['ms']:8.0f} {r['cpu_ms']:7.0f} {r['enumeration_ms']:6.0f} {r['scoring_ms']:6.0f} "
            f"{r['build_ms']:6.0f} {r['search_ms']:7.0f}",
            flush=True,
        )


def mean_by_config(results: list[dict[str, Any]]) -> dict[str, dict[str, dict[str, float]]]:
    """Per policy and configuration, the means over the epochs of loss, orders against unpruned and time."""
    samples: dict[tuple[str, str], dict[str, list[float]]] = {}
    for res in results:
        for pol, rows in res["policies"].items():
            for r in rows:
                acc = samples.setdefault((pol, r["config"]), {})
                for k in ("loss", "loss_vs_bound", "orders_vs_unpruned", "ms", "cpu_ms", "columns"):
                    acc.setdefault(k, []).append(float(r[k]))
    out: dict[str, dict[str, dict[str, float]]] = {}
    for (pol, cfg), acc in samples.items():
        out.setdefault(pol, {})[cfg] = {k: _mean([x for x in v if x == x]) for k, v in acc.items()}  # NaN: none
    return out


def _mean(xs: list[float]) -> float:
    return statistics.fmean(xs) if xs else float("nan")


def run_preset(name: str, a: Any, configs: list[Config]) -> list[dict[str, Any]]:
    """The ``--busiest`` epochs of the preset's window, each decided by both policies under every configuration."""
    floor_args = type(a)(**{**vars(a), "policies": "myopic-ilp", "reference": 0})
    _, timed = scale.run_scenario(name, floor_args)
    rows = timed.rows["myopic-ilp"]
    busiest = sorted(range(len(rows)), key=lambda i: (-rows[i]["orders"], i))[: a.busiest]
    wh = timed.states[0].warehouse
    sc = wh.scenario
    shipped = default_model_for(sc.name, sc.semantics.name)  # a trained model where the project ships one
    model = a.model or (str(shipped) if shipped.name != "neuradp-baseline.pt" or sc.name == "baseline" else None)
    pols = {"myopic-ilp": MyopicILP(), "neuradp": scale.neuradp_for(wh, model, 1.0)}
    if not a.json:
        print(f"  NeurADP: {model or 'untrained network of the preset shape (benchmarks/scale.py)'}", flush=True)
    clock = StageClock()
    results = []
    with installed(clock):
        for i in busiest:
            st = timed.states[i]
            res: dict[str, Any] = {"epoch": st.epoch, "orders": len(st.orders), "policies": {}}
            if not a.json:
                print(f"  epoch {st.epoch}: {len(st.orders)} orders offered, {len(st.workers)} workers", flush=True)
            for p in [x.strip() for x in a.policies.split(",") if x.strip()]:
                out = [decide_once(pols[p], cfg, st, clock) for cfg in configs]
                with_losses(out)
                res["policies"][p] = out
                if not a.json:
                    print_rows(p, out)
            results.append(res)
    return results


#: the scenarios of the reference outputs (``NAME@SEMANTICS`` for another semantics) and the paper's largest ILPs
HEADROOM_SCENARIOS = "baseline,baseline-disrupted,delay-10,baseline@authors,capacity-a2-h3,capacity-a3-h2"


def headroom(specs: str, days: int) -> dict[str, dict[str, float]]:
    """At the paper's size, how far every decision stays from the scale knobs: over ``days`` test days of each
    scenario (order seed 0, generated fleets; the floor following each policy, NeurADP with the scenario's
    shipped model), the most orders offered in an epoch (against ``NEAREST_ORDERS``), the most batch columns an
    ILP had before any cap (``MAX_COLUMNS``), the most rows NeurADP scored (``MAX_ROWS``) and the most CP-SAT
    work a search did (against ``WORK_PER_SECOND`` x the 1 s limit) and how many searches were cut."""
    seen: dict[str, float] = {}

    def note(key: str, value: float) -> None:
        seen[key] = max(seen.get(key, 0.0), value)

    real_cap, real_solve = ilp_mod._column_cap, cp_model.CpSolver.solve

    def column_cap(kept: list[tuple[Any, Any]], *args: Any) -> int | None:
        note("columns", float(sum(k.size for _, k in kept)))
        return real_cap(kept, *args)

    def solve(solver: cp_model.CpSolver, model: cp_model.CpModel, *args: Any, **kw: Any) -> Any:
        status = real_solve(solver, model, *args, **kw)
        note("work", float(solver.response_proto.deterministic_time))
        seen["cut"] = seen.get("cut", 0.0) + float(status not in (cp_model.OPTIMAL, cp_model.INFEASIBLE))
        seen["searches"] = seen.get("searches", 0.0) + 1.0
        return status

    out: dict[str, dict[str, float]] = {}
    setattr(ilp_mod, "_column_cap", column_cap)  # noqa: B010 (a function replaced for the run)
    setattr(cp_model.CpSolver, "solve", solve)  # noqa: B010 (a method replaced for the run)
    try:
        for spec in [x.strip() for x in specs.split(",") if x.strip()]:
            name, _, sem = spec.partition("@")
            sc = scenario(name) if not sem else scenario(name).replace(semantics=sem)
            wh = Warehouse.from_scenario(sc)
            for pol in (MyopicILP(), NeurADPPolicy.from_model(warehouse=wh)):
                seen = {}
                for day in range(days):
                    orders = OrderGenerator(sc, 0).day(day)
                    note("orders", float(max(len(e) for e in orders)))
                    simulate_day(wh, Rows(pol, note), orders, generate_fleet(wh, 0, day), day=day)
                out[f"{spec} {pol.name}"] = dict(seen)
    finally:
        setattr(ilp_mod, "_column_cap", real_cap)  # noqa: B010
        setattr(cp_model.CpSolver, "solve", real_solve)  # noqa: B010
    return out


class Rows:
    """A policy whose decisions note the orders offered and the candidate rows scored (NeurADP)."""

    def __init__(self, inner: Policy, note: Callable[[str, float], None]) -> None:
        self.inner, self.name, self.note = inner, inner.name, note

    def decide(self, state: EpochState) -> Decision:
        self.note("orders", float(len(state.orders)))
        d = self.inner.decide(state)
        cands = d.info.get("candidates")
        if isinstance(cands, int):
            self.note("rows", float(cands))
        return d


def print_headroom(out: dict[str, dict[str, float]], days: int) -> None:
    limit = ilp_mod.WORK_PER_SECOND * 1.0
    print(
        f"headroom at the paper's size ({days} test days each): the scale knobs are NEAREST_ORDERS {NEAREST_ORDERS}, "
        f"MAX_COLUMNS {MAX_COLUMNS:,}, MAX_ROWS {MAX_ROWS:,}, search work {limit:.3f} units (WORK_PER_SECOND x 1 s)"
    )
    for key, m in out.items():
        rows = f"  rows {m['rows']:6,.0f}" if "rows" in m else " " * 14
        print(
            f"  {key:36s} orders/epoch max {m['orders']:3.0f}  columns max {m['columns']:6,.0f}{rows}  "
            f"work max {m['work']:.4f}  searches cut {m['cut']:.0f}/{m['searches']:,.0f}",
            flush=True,
        )


def main() -> None:
    ap = scale.parser(__doc__.split("\n")[0])
    ap.add_argument("--busiest", type=int, default=2, help="busiest epochs of the window decided every way")
    ap.add_argument("--long", type=float, default=20.0, help="the generous limit (s, on the clock)")
    ap.add_argument("--configs", default=DEFAULT_CONFIGS, help="comma-separated; see the module's docstring")
    ap.add_argument("--headroom", type=int, default=0, help="only the paper-size headroom over this many test days")
    ap.add_argument("--headroom-scenarios", default=HEADROOM_SCENARIOS)
    ap.set_defaults(scenario="scale-50x100,scale-100x200,baseline")
    a = ap.parse_args()
    if a.headroom:
        room = headroom(a.headroom_scenarios, a.headroom)
        print(json.dumps(room, indent=2)) if a.json else print_headroom(room, a.headroom)
        return
    specs = [s for s in a.configs.split(";" if ";" in a.configs else ",") if s]
    configs = [parse_config(s, a.long) for s in specs]
    report: dict[str, Any] = {}
    for name in [s.strip() for s in a.scenario.split(",") if s.strip()]:
        if not a.json:
            print(f"{name}: busiest {a.busiest} of epochs {a.first_epoch}..{a.first_epoch + a.epochs - 1}", flush=True)
        results = run_preset(name, a, configs)
        report[name] = {"epochs": results, "means": mean_by_config(results)}
        if not a.json:
            for p, cfgs in report[name]["means"].items():
                for c, m in cfgs.items():
                    print(
                        f"  mean {p:10s} {c:14s} loss {m['loss']:7.3%} (vs unpruned bound {m['loss_vs_bound']:7.3%}) "
                        f"orders vs unpruned {m['orders_vs_unpruned']:+6.1f}  columns {m['columns']:8,.0f}  "
                        f"wall {m['ms']:7.0f} ms  CPU {m['cpu_ms']:7.0f} ms"
                    )
    if a.json:
        print(json.dumps(report, indent=2, default=float))


if __name__ == "__main__":
    main()
