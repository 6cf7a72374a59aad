"""What the scale pruning costs: the pruned ILP against the unpruned one on the busiest epochs, both policies.

Run: .venv/bin/python benchmarks/pruning_cost.py [--scenario scale-50x100] [--busiest 2] [--long 20]
     [--configs shipped,pruned,allotted,unpruned] [--json]  (window options: benchmarks/scale.py's)

For each preset (``--scenario``; ``baseline`` gives the paper's size for reference), the window of
benchmarks/scale.py (day 0, seed 0, epochs 150-179 from an empty morning) is played with the floor following
Myopic-ILP; on its ``--busiest`` epochs (most orders offered), Myopic-ILP and NeurADP (benchmarks/scale.py's
untrained network of the preset's shape, unless ``--model``) decide the same state under each configuration:

- ``shipped``: the defaults (``NEAREST_ORDERS`` allotment, ``MAX_COLUMNS``, NeurADP's ``MAX_ROWS``), the 1 s
  limit bounded by work (``WORK_PER_SECOND``): what a decision does;
- ``pruned``: the same model solved on the clock with ``--long`` seconds (to optimality where it gets there);
- ``allotted``: the allotment alone (no row/column cap), ``--long`` seconds;
- ``unpruned``: every feasible batch of every worker, no cap, ``--long`` seconds;
- ``NAME=key:value,...`` (extra): any of ``nearest``, ``max_columns``, ``max_rows`` (a count or ``none``),
  ``limit`` (seconds), ``clock`` (0/1), ``work`` (``WORK_PER_SECOND`` for that configuration).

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
from dataclasses import dataclass
from typing import Any

import scale
from scale_stages import StageClock, installed

import app.policies.ilp as ilp_mod
from app.domain.model import ActionKind
from app.policies.base import Decision, EpochState, Policy
from app.policies.myopic import MAX_COLUMNS, NEAREST_ORDERS, MyopicILP
from app.policies.neuradp.model import default_model_for
from app.policies.neuradp.policy import MAX_ROWS, NeurADPPolicy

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


def orders_assigned(d: Decision) -> int:
    return sum(len(a.batch.orders) for a in d.actions.values() if a.kind is ActionKind.ASSIGN and a.batch)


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
        out.setdefault(pol, {})[cfg] = {k: statistics.fmean(v) for k, v in acc.items()}
    return out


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


def main() -> None:
    ap = scale.parser(__doc__.split("\n")[0])
    ap.add_argument("--busiest", type=int, default=2, help="busiest epochs of the window decided every way")
    ap.add_argument("--long", type=float, default=20.0, help="the generous limit (s, on the clock)")
    ap.add_argument("--configs", default=DEFAULT_CONFIGS, help="comma-separated; see the module's docstring")
    ap.set_defaults(scenario="scale-50x100,scale-100x200,baseline")
    a = ap.parse_args()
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
