"""Per-epoch decision latency of NeurADP vs Myopic-ILP, measured in one run on the same epochs.

Both policies decide every epoch of the same generated baseline days (seed 0, day indices
given by --first-day, default the test days 0..); the simulated floor follows NeurADP's
decisions and Myopic-ILP is timed on the very same states, so both see identical epochs.
Torch runs on one thread. After start-up (model loaded, warehouse built) the objects alive are
frozen out of the cyclic garbage collector (``gc.freeze()``, what a long-running service would
do after start-up; ``--no-gc-freeze`` leaves the collector as it is). Prints median / p99 / max
per policy and the NeurADP/Myopic ratios, and, over the busiest 5 % of the epochs, where each decision
spends its time (NeurADP: features, forward pass, ILP; Myopic-ILP: its ILP).

    .venv/bin/python benchmarks/neuradp_latency.py --days 2 [--model models/neuradp-baseline.pt]
"""

from __future__ import annotations

import argparse
import gc
import json
import statistics
import time

from app.domain.params import scenario
from app.domain.warehouse import Warehouse
from app.policies.base import Decision, EpochState
from app.policies.myopic import MyopicILP
from app.policies.neuradp.policy import NeurADPPolicy
from app.stats import percentile
from sim_client.arrivals import OrderGenerator
from sim_client.fleet import generate_fleet
from sim_client.simulator import simulate_day


class Timed:
    """Times NeurADP and Myopic-ILP on every epoch (fresh EpochState each, so no shared caches); acts as NeurADP."""

    def __init__(self, neuradp: NeurADPPolicy, myopic: MyopicILP) -> None:
        self.name = "timed"
        self.neuradp, self.myopic = neuradp, myopic
        self.ms: dict[str, list[float]] = {"neuradp": [], "myopic-ilp": []}
        self.rows: list[int] = []
        self.offered: list[int] = []
        self.parts: dict[str, list[float]] = {"features_ms": [], "forward_ms": []}
        self.ilp_ms: dict[str, list[float]] = {"neuradp": [], "myopic-ilp": []}
        self.flip = False

    def decide(self, state: EpochState) -> Decision:
        fresh = EpochState(state.warehouse, state.epoch, state.now, state.workers, state.orders)
        order = [("myopic-ilp", self.myopic, fresh), ("neuradp", self.neuradp, state)]
        if self.flip:
            order.reverse()
        self.flip = not self.flip
        self.offered.append(len(state.orders))
        out: Decision | None = None
        for name, pol, st in order:
            t = time.perf_counter()
            d = pol.decide(st)
            self.ms[name].append((time.perf_counter() - t) * 1e3)
            self.ilp_ms[name].append(d.solve_ms)
            if name == "neuradp":
                out = d
                self.rows.append(int(d.info["candidates"]))  # type: ignore[call-overload]
                for k in self.parts:
                    self.parts[k].append(float(d.info[k]))  # type: ignore[arg-type]
        assert out is not None
        return out


def peak(timed: Timed, share: float = 0.05) -> dict[str, float]:
    """Medians over the busiest ``share`` of the epochs (most orders offered): each policy's decision and ILP ms,
    NeurADP's features, forward pass and candidates."""
    n = max(1, int(round(share * len(timed.offered))))
    idx = sorted(range(len(timed.offered)), key=lambda i: (-timed.offered[i], i))[:n]

    def med(xs: list[float] | list[int]) -> float:
        return statistics.median(float(xs[i]) for i in idx)

    out: dict[str, float] = {"epochs": n, "min_offered": min(timed.offered[i] for i in idx)}
    for name in ("neuradp", "myopic-ilp"):
        out[f"{name}_ms"] = med(timed.ms[name])
        out[f"{name}_ilp_ms"] = med(timed.ilp_ms[name])
    out["neuradp_features_ms"] = med(timed.parts["features_ms"])
    out["neuradp_forward_ms"] = med(timed.parts["forward_ms"])
    out["neuradp_candidates"] = med(timed.rows)
    return out


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--scenario", default="baseline")
    ap.add_argument("--days", type=int, default=2)
    ap.add_argument("--first-day", type=int, default=0)
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--model", default=None)
    ap.add_argument("--max-batches", type=int, default=None, help="cap NeurADP's batches per worker (default: all)")
    ap.add_argument("--no-gc-freeze", action="store_true", help="do not gc.freeze() after start-up")
    ap.add_argument("--json", action="store_true")
    a = ap.parse_args()
    wh = Warehouse.from_scenario(scenario(a.scenario))
    timed = Timed(NeurADPPolicy.from_model(a.model, warehouse=wh, max_batches=a.max_batches), MyopicILP())
    gen = OrderGenerator(wh.scenario, a.seed)
    if not a.no_gc_freeze:
        gc.collect()
        gc.freeze()
    for d in range(a.first_day, a.first_day + a.days):
        simulate_day(wh, timed, gen.day(d), generate_fleet(wh, a.seed, d), day=d)
    res: dict[str, object] = {
        "gc_freeze": not a.no_gc_freeze,
        "epochs": len(timed.rows),
        "max_candidates": max(timed.rows),
        "mean_candidates": statistics.fmean(timed.rows),
    }
    for name, xs in timed.ms.items():
        res[name] = {"median_ms": statistics.median(xs), "p99_ms": percentile(xs, 0.99), "max_ms": max(xs)}
    for k, xs in timed.parts.items():
        res[f"neuradp_{k}"] = {"median": statistics.median(xs), "p99": percentile(xs, 0.99)}
    pk = peak(timed)
    res["peak"] = pk
    n, m = res["neuradp"], res["myopic-ilp"]
    res["ratio_median"] = n["median_ms"] / m["median_ms"]  # type: ignore[index]
    res["ratio_p99"] = n["p99_ms"] / m["p99_ms"]  # type: ignore[index]
    if a.json:
        print(json.dumps(res, indent=2))
        return
    print(
        f"{res['epochs']} epochs (gc.freeze after start-up: {res['gc_freeze']}), candidates per epoch mean "
        f"{res['mean_candidates']:.0f}, max {res['max_candidates']}"
    )
    for name in ("neuradp", "myopic-ilp"):
        r = res[name]
        print(f"{name:11s} median {r['median_ms']:7.2f} ms  p99 {r['p99_ms']:7.2f} ms  max {r['max_ms']:7.2f} ms")  # type: ignore[index]
    for k in timed.parts:
        r = res[f"neuradp_{k}"]
        print(f"  neuradp {k:12s} median {r['median']:6.2f}  p99 {r['p99']:6.2f}")  # type: ignore[index]
    print(f"ratio NeurADP / Myopic-ILP: median {res['ratio_median']:.2f}, p99 {res['ratio_p99']:.2f}")
    print(
        f"the busiest {pk['epochs']} epochs ({pk['min_offered']}+ orders offered), medians: NeurADP "
        f"{pk['neuradp_ms']:.2f} ms (features {pk['neuradp_features_ms']:.2f}, forward {pk['neuradp_forward_ms']:.2f}, "
        f"ILP {pk['neuradp_ilp_ms']:.2f}; {pk['neuradp_candidates']:.0f} candidates), "
        f"Myopic-ILP {pk['myopic-ilp_ms']:.2f} ms (ILP {pk['myopic-ilp_ilp_ms']:.2f})"
    )


if __name__ == "__main__":
    main()
