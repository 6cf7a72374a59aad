"""How decision cost grows with the fleet and the orders per epoch, per policy.

Run: .venv/bin/python benchmarks/growth.py [--workers 10,25,50,100] [--ratio 2] [--sweep-at 50]
     [--orders 25,50,100,200] [--reps 2] [--limit 1.0] [--plot docs/figures/growth.png]

Two sweeps of peak-hour epochs (``_common.peak_epoch``: the baseline 10x10 layout, half the
fleet AGVs, about half of it busy with one order, every order new): workers W in --workers
with ``ratio x W`` orders, and --orders orders with --sweep-at workers. Every (cell, seed)
epoch is decided by each policy from a fresh ``EpochState`` (so enumeration is timed too);
the table gives the whole decision time (median and max over --reps seeds), the candidate
count (feasible (worker, batch) pairs enumerated, timed alone as "(enumeration)"; NeurADP:
the post-decision states it scored; Myopic-ILP: the batches left by its scale pruning, see
``app.policies.myopic.NEAREST_ORDERS``) and how many answers were the greedy fallback or not
proven optimal within --limit (a limit on the whole decision). NeurADP and Myopic-ILP are
skipped on cells with more feasible batches than --max-candidates (default: never; with
pruning they never build one ILP column per feasible batch).

NeurADP runs the shipped baseline model with ``allow_mismatch`` (trained for 5+5 workers):
its timings are what matter here, not its choices. The plot has one panel per sweep.
"""

from __future__ import annotations

import argparse
import statistics
import time
from pathlib import Path

from _common import peak_epoch

from app.domain.params import BASELINE
from app.policies.base import EpochState, Policy
from app.policies.registry import make_policy


def _ints(text: str) -> list[int]:
    return [int(x) for x in text.split(",") if x.strip()]


def build(name: str, limit: float) -> Policy:
    if name == "myopic-ilp":
        return make_policy(name, time_limit_s=limit)
    if name == "neuradp":
        pol = make_policy(name, allow_mismatch=True)
        pol.time_limit_s = limit  # type: ignore[attr-defined]
        return pol
    return make_policy(name)


SCORED = ("neuradp", "myopic-ilp")  # the policies that score every candidate and solve an ILP over them


def measure(
    policies: dict[str, Policy], workers: int, orders: int, reps: int, max_candidates: int = 10**9
) -> dict[str, dict[str, float]]:
    sc = BASELINE.replace(name=f"growth-{workers}x{orders}", humans=workers // 2, agvs=workers - workers // 2)
    out: dict[str, dict[str, float]] = {}
    enum_ms: list[float] = []
    n_feasible: list[int] = []
    for seed in range(reps):
        wh, ws, os_ = peak_epoch(sc, orders, seed=seed)
        state = EpochState(wh, 180, 900.0, tuple(ws), tuple(os_))
        t = time.perf_counter()
        n_feasible.append(sum(len(o) for o in state.options))
        enum_ms.append((time.perf_counter() - t) * 1e3)
    feasible = statistics.median(n_feasible)
    out["(enumeration)"] = {
        "median_ms": statistics.median(enum_ms),
        "max_ms": max(enum_ms),
        "candidates": feasible,
        "fallbacks": 0,
        "not_optimal": 0,
    }
    for name, pol in policies.items():
        if name in SCORED and feasible > max_candidates:
            out[name] = {"skipped": 1.0, "candidates": feasible}
            continue
        ms: list[float] = []
        cands: list[int] = []
        fallbacks = not_optimal = 0
        for seed in range(reps):
            wh, ws, os_ = peak_epoch(sc, orders, seed=seed)
            state = EpochState(wh, 180, 900.0, tuple(ws), tuple(os_))
            t = time.perf_counter()
            d = pol.decide(state)
            ms.append((time.perf_counter() - t) * 1e3)
            info_c = d.info.get("candidates")
            # what the policy scored: NeurADP's post-decision states, else the batches it chose from (scale pruning)
            used = state.options_for(getattr(pol, "nearest", None))
            cands.append(int(info_c) if isinstance(info_c, int) else sum(len(o) for o in used))
            fallbacks += int(d.fallback)
            not_optimal += int(not d.optimal)
        out[name] = {
            "median_ms": statistics.median(ms),
            "max_ms": max(ms),
            "candidates": statistics.median(cands),
            "fallbacks": fallbacks,
            "not_optimal": not_optimal,
        }
    return out


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--workers", type=_ints, default=[10, 25, 50, 100], help="fleet sizes of the first sweep")
    ap.add_argument("--ratio", type=float, default=2.0, help="orders per epoch per worker in the first sweep")
    ap.add_argument("--sweep-at", type=int, default=50, help="fleet size of the orders sweep")
    ap.add_argument("--orders", type=_ints, default=[25, 50, 100, 200], help="orders per epoch of the second sweep")
    ap.add_argument("--policies", default="neuradp,myopic-ilp,hf-20,rf-20,greedy")
    ap.add_argument("--reps", type=int, default=2, help="epochs (seeds) per cell")
    ap.add_argument("--limit", type=float, default=1.0, help="ILP time limit, seconds")
    ap.add_argument(
        "--max-candidates",
        type=int,
        default=10**9,
        help="skip NeurADP and Myopic-ILP on cells with more feasible batches (default: never)",
    )
    ap.add_argument("--plot", type=Path, default=Path("docs/figures/growth.png"), help="PNG to write ('' for none)")
    args = ap.parse_args()

    names = [p.strip() for p in args.policies.split(",") if p.strip()]
    policies = {n: build(n, args.limit) for n in names}
    # warm-up (model load, torch and CP-SAT first calls) outside the timings
    measure(policies, 10, 10, 1)

    sweeps: dict[str, list[tuple[int, int, dict[str, dict[str, float]]]]] = {"workers": [], "orders": []}
    cells = [("workers", w, max(1, round(args.ratio * w))) for w in args.workers] + [
        ("orders", args.sweep_at, o) for o in args.orders
    ]
    print(
        f"{'sweep':8s} {'workers':>7s} {'orders':>6s}  {'policy':11s} {'median ms':>10s} {'max ms':>9s} "
        f"{'candidates':>10s} {'fallback':>8s} {'not opt.':>8s}"
    )
    for sweep, w, o in cells:
        res = measure(policies, w, o, args.reps, args.max_candidates)
        sweeps[sweep].append((w, o, res))
        for n, r in res.items():
            if "skipped" in r:
                print(
                    f"{sweep:8s} {w:7d} {o:6d}  {n:11s} {'skipped':>10s} ({r['candidates']:.0f} feasible batches > "
                    "--max-candidates)",
                    flush=True,
                )
                continue
            print(
                f"{sweep:8s} {w:7d} {o:6d}  {n:11s} {r['median_ms']:10.1f} {r['max_ms']:9.1f} {r['candidates']:10.0f} "
                f"{r['fallbacks']:5.0f}/{args.reps} {r['not_optimal']:5.0f}/{args.reps}",
                flush=True,
            )
    if str(args.plot):
        import matplotlib

        matplotlib.use("Agg")
        import matplotlib.pyplot as plt
        from matplotlib.ticker import NullFormatter

        fig, axes = plt.subplots(2, 2, figsize=(11, 8))
        for col, (sweep, xkey, title) in enumerate(
            (
                ("workers", 0, f"workers W, {args.ratio:g}xW orders per epoch"),
                ("orders", 1, f"{args.sweep_at} workers, orders per epoch"),
            )
        ):
            rows = sweeps[sweep]
            xs = [r[xkey] for r in rows]
            for n in ["(enumeration)", *names]:
                pts = [(r[xkey], r[2][n]) for r in rows if "skipped" not in r[2][n]]
                if not pts:
                    continue
                style = {"ls": ":", "color": "black"} if n == "(enumeration)" else {}
                axes[0][col].plot([x for x, _ in pts], [v["median_ms"] for _, v in pts], marker="o", label=n, **style)
                if n in ("(enumeration)", "neuradp"):
                    label = "feasible batches" if n == "(enumeration)" else "NeurADP post-decision states"
                    axes[1][col].plot(
                        [x for x, _ in pts], [v["candidates"] for _, v in pts], marker="o", label=label, **style
                    )
            axes[0][col].set_title(f"decision time (median of {args.reps}): {title}", fontsize=9)
            axes[0][col].set_ylabel("ms per epoch")
            axes[1][col].set_ylabel("candidates")
            axes[1][col].set_xlabel("workers" if xkey == 0 else "orders per epoch")
            for ax in (axes[0][col], axes[1][col]):
                ax.set_xscale("log")
                ax.set_yscale("log")
                ax.set_xticks(xs, [str(x) for x in xs])
                ax.xaxis.set_minor_formatter(NullFormatter())
                ax.grid(True, which="both", alpha=0.3)
        axes[0][0].axhline(args.limit * 1e3, color="grey", ls="--", lw=0.8)
        axes[0][1].axhline(args.limit * 1e3, color="grey", ls="--", lw=0.8)
        axes[0][0].legend(fontsize=8)
        axes[1][0].legend(fontsize=8)
        fig.tight_layout()
        args.plot.parent.mkdir(parents=True, exist_ok=True)
        fig.savefig(args.plot, dpi=110)
        print(f"plot written to {args.plot}")


if __name__ == "__main__":
    main()
