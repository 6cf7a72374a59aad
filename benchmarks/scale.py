"""Decisions at 10x the paper's warehouse: the scale presets, Myopic-ILP and NeurADP, epoch by epoch.

Run: .venv/bin/python benchmarks/scale.py [--scenario scale-50x100,scale-100x200] [--first-epoch 150]
     [--epochs 30] [--warmup 4] [--limit 1.0] [--clock] [--reference 2] [--model PATH] [--json]
     [--nearest N|none] [--max-columns N|none] [--max-rows N|none] [--work-per-second X]

For each preset, one generated day (``--seed``, ``--day``) is played from an empty morning:
the epochs before ``--first-epoch - --warmup`` offer no orders (the fleet idles and charges),
the ``--warmup`` epochs before the window are decided but not counted, then ``--epochs``
epochs of the day's real orders are measured. The floor follows the first policy's decisions (Myopic-ILP);
NeurADP decides the very same states (a fresh ``EpochState`` each, so enumeration is timed
for both), alternating which goes first. Per policy: the whole decision time per epoch
(enumeration, scoring, ILP model building and search; median, p99, max; and its CPU time, what
it takes on a free core: median, p99), the optimality gap
of each answer against the CP-SAT bound of the model it solved (median, p99), how many
epochs were not proven optimal, how many fell back to the greedy answer (no solution
within the limit; no bound then, so the gap figures are over the other epochs) and how many
answered with the greedy solution because the search had stopped on a worse one ("greedy
better": a feasible answer with the solver's bound, counted in the gap figures).

``--reference N``: on the N busiest epochs of the window, Myopic-ILP's model without scale
pruning (every feasible batch, ``nearest``/``max_columns`` off) is solved with a 20 s limit;
the fast answer's objective is compared with that bound (what the pruning and the time limit
cost together, in immediate reward).

NeurADP: the shipped baseline model cannot be used here (its node embedding is sized for the
100-node baseline layout), so without ``--model`` it runs a value network of the preset's
shape, seeded (``torch.manual_seed(0)``) with a non-zero output layer: untrained, so its
choices mean nothing, but every step costs what a trained model's does.

``--nearest``, ``--max-columns``, ``--max-rows`` (a count, ``none`` or ``default``) and ``--work-per-second`` decide
with other scale pruning or search work than the policies' defaults. Stage by stage: benchmarks/scale_stages.py.
"""

from __future__ import annotations

import argparse
import json
import statistics
import time
from collections.abc import Callable
from typing import Any

from _common import p99

import app.policies.ilp as ilp_mod
from app.domain.model import ActionKind
from app.domain.params import scenario
from app.domain.warehouse import Warehouse
from app.policies.base import Decision, EpochState, Policy
from app.policies.ilp import GREEDY_BETTER, solve_assignment
from app.policies.myopic import MyopicILP
from sim_client.arrivals import OrderGenerator
from sim_client.fleet import generate_fleet
from sim_client.simulator import simulate_day


def neuradp_for(wh: Warehouse, model: str | None, limit: float, reproducible: bool = True) -> Policy:
    import torch

    from app.policies.neuradp.model import ModelConfig, ValueNet
    from app.policies.neuradp.policy import NeurADPPolicy

    if model:
        return NeurADPPolicy.from_model(model, warehouse=wh, time_limit_s=limit, reproducible=reproducible)
    torch.manual_seed(0)
    net = ValueNet(ModelConfig.for_warehouse(wh))
    head = net.mlp[-1]
    assert isinstance(head, torch.nn.Linear)
    torch.nn.init.normal_(head.weight, std=0.05)
    return NeurADPPolicy(net, time_limit_s=limit, reproducible=reproducible)


def orders_assigned(d: Decision) -> int:
    """The new orders a decision hands out."""
    return sum(len(a.batch.orders) for a in d.actions.values() if a.kind is ActionKind.ASSIGN and a.batch)


def gap(d: Decision) -> float:
    if d.optimal:
        return 0.0
    if d.bound is None or d.objective is None:
        return float("nan")
    return max(0.0, d.bound - d.objective) / max(1e-9, abs(d.bound))


class Timed:
    """Decides each measured epoch with every policy (the floor follows the first one) and records it."""

    def __init__(self, policies: dict[str, Policy], first: int) -> None:
        self.name = "timed"
        self.policies = policies
        self.first = first
        self.rows: dict[str, list[dict[str, float]]] = {n: [] for n in policies}
        self.states: list[EpochState] = []
        self.flip = False

    def decide(self, state: EpochState) -> Decision:
        names = list(self.policies)
        lead = names[0]
        if state.epoch < self.first:
            return self.policies[lead].decide(state)
        self.states.append(state)
        order = names[::-1] if self.flip else names
        self.flip = not self.flip
        out: Decision | None = None
        for name in order:
            st = EpochState(state.warehouse, state.epoch, state.now, state.workers, state.orders)
            c, t = time.process_time(), time.perf_counter()
            d = self.policies[name].decide(st)
            ms, cpu_ms = (time.perf_counter() - t) * 1e3, (time.process_time() - c) * 1e3
            cands = d.info.get("candidates")
            self.rows[name].append(
                {
                    "epoch": state.epoch,
                    "orders": len(state.orders),
                    "ms": ms,
                    "cpu_ms": cpu_ms,  # the process's CPU time: the wall time of a machine with a free core
                    "gap": gap(d),
                    "optimal": float(d.optimal),
                    "fallback": float(d.fallback),
                    "greedy_better": float(d.info.get("status") == GREEDY_BETTER),
                    "objective": float(d.objective or 0.0),
                    "assigned": float(orders_assigned(d)),
                    "candidates": float(cands) if isinstance(cands, int) else float("nan"),
                    "ilp_ms": float(d.solve_ms),  # model building + search
                    "features_ms": float(d.info.get("features_ms", 0.0)),  # type: ignore[arg-type]
                    "forward_ms": float(d.info.get("forward_ms", 0.0)),  # type: ignore[arg-type]
                }
            )
            if name == lead:
                out = d
        assert out is not None
        return out


def summary(rows: list[dict[str, float]]) -> dict[str, Any]:
    ms = [r["ms"] for r in rows]
    cpu = [r["cpu_ms"] for r in rows]
    gaps = [r["gap"] for r in rows if r["gap"] == r["gap"]]  # a fallback has no bound: counted apart
    worst = max(rows, key=lambda r: r["ms"])
    return {
        "worst_epoch": {k: worst[k] for k in ("epoch", "orders", "ms", "ilp_ms", "features_ms", "forward_ms")},
        "epochs": len(rows),
        "median_ms": statistics.median(ms),
        "p99_ms": p99(ms),
        "max_ms": max(ms),
        "cpu_median_ms": statistics.median(cpu),
        "cpu_p99_ms": p99(cpu),
        "gap_median": statistics.median(gaps) if gaps else float("nan"),
        "gap_p99": p99(gaps) if gaps else float("nan"),
        "not_optimal": sum(1 for r in rows if not r["optimal"]),
        "fallbacks": sum(1 for r in rows if r["fallback"]),
        "greedy_better": sum(1 for r in rows if r["greedy_better"]),
    }


def parser(description: str = __doc__.split("\n")[0]) -> argparse.ArgumentParser:
    """The benchmark's options (shared with benchmarks/scale_stages.py)."""
    ap = argparse.ArgumentParser(description=description)
    ap.add_argument("--scenario", default="scale-50x100,scale-100x200", help="comma-separated presets")
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--day", type=int, default=0)
    ap.add_argument("--first-epoch", type=int, default=150, help="first measured epoch (150: the busy part of the day)")
    ap.add_argument("--epochs", type=int, default=30, help="measured epochs")
    ap.add_argument("--warmup", type=int, default=4, help="epochs decided (Myopic-ILP) before the window, not measured")
    ap.add_argument("--limit", type=float, default=1.0, help="decision time limit, seconds")
    ap.add_argument(
        "--clock",
        action="store_true",
        help="bound each decision by the wall clock (DISPATCH_REPRODUCIBLE=false), not by the search's work",
    )
    ap.add_argument("--policies", default="myopic-ilp,neuradp", help="the floor follows the first")
    ap.add_argument(
        "--model", default=None, help="a NeurADP model trained for the preset (default: untrained, see above)"
    )
    ap.add_argument(
        "--reference", type=int, default=2, help="busiest epochs solved without pruning for a reference bound"
    )
    for opt, what in (
        ("--nearest", "orders each worker's batches are built from above that many (NEAREST_ORDERS)"),
        ("--max-columns", "the ILP's batch columns (MAX_COLUMNS)"),
        ("--max-rows", "NeurADP's rows scored by V (MAX_ROWS)"),
    ):
        ap.add_argument(opt, type=cap_arg, default="default", help=f"scale pruning: {what}; a count, none or default")
    ap.add_argument(
        "--work-per-second", type=float, default=None, help="CP-SAT work per second of the limit (WORK_PER_SECOND)"
    )
    ap.add_argument("--json", action="store_true")
    return ap


def parse_args() -> argparse.Namespace:
    return parser().parse_args()


def reference_epochs(timed: Timed, n: int) -> list[dict[str, object]]:
    """The ``n`` busiest measured epochs solved again without pruning: how far Myopic-ILP's answer is below that
    bound."""
    myo = timed.rows["myopic-ilp"]
    busiest = sorted(range(len(myo)), key=lambda i: (-myo[i]["orders"], i))[:n]
    refs: list[dict[str, object]] = []
    exact = MyopicILP(nearest=None, max_columns=None)
    for i in busiest:
        st = timed.states[i]
        fresh = EpochState(st.warehouse, st.epoch, st.now, st.workers, st.orders)
        choices = exact.choices(fresh)
        cols = sum(len(c.batch_scores) for c in choices)
        ref = solve_assignment(choices, time_limit_s=20.0, reproducible=False)  # 20 s of search on the clock
        bound = ref.bound if ref.bound is not None else float("nan")
        refs.append(
            {
                "epoch": st.epoch,
                "orders": len(st.orders),
                "columns_unpruned": cols,
                "reference_status": ref.status,
                "loss_vs_unpruned_bound": (bound - myo[i]["objective"]) / abs(bound),
            }
        )
    return refs


def make_policies(wh: Warehouse, a: argparse.Namespace) -> dict[str, Policy]:
    """The policies named by ``--policies`` (Myopic-ILP, NeurADP) with the run's limit, bound and pruning
    (``--nearest``, ``--max-columns``, ``--max-rows``: the policies' defaults unless given; ``--work-per-second``
    sets :data:`app.policies.ilp.WORK_PER_SECOND` for the rest of the process)."""
    if a.work_per_second is not None:
        ilp_mod.WORK_PER_SECOND = a.work_per_second
    prune = {k: getattr(a, k) for k in ("nearest", "max_columns") if getattr(a, k) != "default"}
    pols: dict[str, Policy] = {}
    for p in [x.strip() for x in a.policies.split(",") if x.strip()]:
        if p == "myopic-ilp":
            pols[p] = MyopicILP(time_limit_s=a.limit, reproducible=not a.clock, **prune)
            continue
        pol = neuradp_for(wh, a.model, a.limit, not a.clock)
        for k, v in {**prune, "max_rows": a.max_rows}.items():
            if v != "default":
                setattr(pol, k, v)
        pols[p] = pol
    return pols


def cap_arg(text: str) -> int | None | str:
    """A pruning option's value: a count, ``none`` (no pruning) or ``default`` (the policy's own)."""
    return text if text == "default" else None if text == "none" else int(text)


def run_scenario(
    name: str, a: argparse.Namespace, policies: Callable[[Warehouse], dict[str, Policy]] | None = None
) -> tuple[dict[str, Any], Timed]:
    """Plays the preset's window with every policy timed (the floor follows the first); its figures and timings.

    ``policies(warehouse)``: the policies deciding, by name (default: :func:`make_policies`; e.g. wrappers that
    record each decision's stages)."""
    sc = scenario(name)
    t = time.perf_counter()
    wh = Warehouse.from_scenario(sc)
    layout_s = time.perf_counter() - t
    pols = make_policies(wh, a) if policies is None else policies(wh)
    timed = Timed(pols, a.first_epoch)
    day = OrderGenerator(sc, a.seed).day(a.day)
    start = max(0, a.first_epoch - a.warmup)
    window: list[list[Any]] = [[] for _ in range(start)] + [list(e) for e in day[start : a.first_epoch + a.epochs]]
    t = time.perf_counter()
    res = simulate_day(wh, timed, window, generate_fleet(wh, a.seed, a.day), day=a.day)
    wall = time.perf_counter() - t
    out: dict[str, Any] = {
        "workers": sc.workers,
        "layout": sc.layout,
        "layout_tables_s": layout_s,
        "orders_per_epoch_median": statistics.median(r["orders"] for r in timed.rows[next(iter(pols))]),
        "orders_per_epoch_max": max(r["orders"] for r in timed.rows[next(iter(pols))]),
        "wall_s": wall,
        "floor_seen": res.seen,
        "floor_filled": res.filled,
    }
    for p, rows in timed.rows.items():
        out[p] = summary(rows)
        cands = [r["candidates"] for r in rows if r["candidates"] == r["candidates"]]
        if cands:
            out[p]["candidates_median"] = statistics.median(cands)  # type: ignore[index]
    if a.reference and "myopic-ilp" in timed.rows:
        out["reference"] = reference_epochs(timed, a.reference)
    return out, timed


def print_scenario(name: str, out: dict[str, Any], timed: Timed, a: argparse.Namespace) -> None:
    print(
        f"{name}: {out['workers']} workers on {out['layout']}, orders per epoch median "
        f"{out['orders_per_epoch_median']:.0f} "
        f"max {out['orders_per_epoch_max']}, epochs {a.first_epoch}..{a.first_epoch + a.epochs - 1} "
        f"(warm-up {a.warmup}), limit {a.limit} s ({'clock' if a.clock else 'work'}), layout tables "
        f"{out['layout_tables_s']:.2f} s, "
        f"run {out['wall_s']:.0f} s",
        flush=True,
    )
    for p in timed.rows:
        r = out[p]
        print(
            f"  {p:11s} decision median {r['median_ms']:6.0f} ms  p99 {r['p99_ms']:6.0f}  max {r['max_ms']:6.0f}  "
            f"(CPU median {r['cpu_median_ms']:.0f}  p99 {r['cpu_p99_ms']:.0f})  "
            f"gap median {r['gap_median']:.2%}  p99 {r['gap_p99']:.2%} (solved epochs)  not optimal "
            f"{r['not_optimal']}/{r['epochs']}  "
            f"fallbacks {r['fallbacks']}  greedy better {r['greedy_better']}"
            + (f"  scored rows median {r['candidates_median']:.0f}" if "candidates_median" in r else ""),
            flush=True,
        )
        wst = r["worst_epoch"]
        rest = wst["ms"] - wst["ilp_ms"] - wst["features_ms"] - wst["forward_ms"]
        print(
            f"    slowest epoch {wst['epoch']:.0f} ({wst['orders']:.0f} orders): {wst['ms']:.0f} ms = ILP "
            f"build+search {wst['ilp_ms']:.0f}"
            + (
                f" + post-decision features {wst['features_ms']:.0f} + forward {wst['forward_ms']:.0f}"
                if wst["features_ms"]
                else ""
            )
            + f" + enumeration and the rest {rest:.0f}",
            flush=True,
        )
    for ref in out.get("reference", []):
        loss = ref["loss_vs_unpruned_bound"]
        what = f"Myopic-ILP's answer {loss:.2%} below its bound" if loss == loss else "no bound found"
        print(
            f"  reference epoch {ref['epoch']} ({ref['orders']} orders, {ref['columns_unpruned']} unpruned columns, "
            f"{ref['reference_status']} in 20 s): {what}",
            flush=True,
        )


def main() -> None:
    a = parse_args()
    report: dict[str, object] = {}
    for name in [s.strip() for s in a.scenario.split(",") if s.strip()]:
        out, timed = run_scenario(name, a)
        report[name] = out
        if not a.json:
            print_scenario(name, out, timed, a)
    if a.json:
        print(json.dumps(report, indent=2, default=float))


if __name__ == "__main__":
    main()
