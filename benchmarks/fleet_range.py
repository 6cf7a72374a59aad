"""NeurADP with one model on fleets of other sizes than its training fleet, against Myopic-ILP.

The value network is per worker, so a model trained on one fleet (the shipped baseline model:
5 humans + 5 AGVs) can decide for a fleet of another size. This plays the model and Myopic-ILP
on the same test days (order generator seed 0, days ``--first-day`` … ``+--days−1``, each day's
generated fleet) for fleets of the scenario that differ from the training fleet in one kind:
humans ``H−span … H+span`` with the training AGVs, and AGVs ``A−span … A+span`` with the
training humans (H, A: the model's training fleet; the training fleet itself is played once).
The orders do not depend on the fleet, so every fleet sees the same orders.

Per fleet it prints the orders seen and filled per day (mean ± sd over the days), NeurADP's
margin over Myopic-ILP in points of orders seen (``100 · (NeurADP − Myopic-ILP) / seen``, the
mean over the days, ± the per-day sd) and on how many days NeurADP is ahead. The days run
through the replay's direct policy path (``sim_client.replay.run_replay``, ``transport="direct"``:
what ``sim_client replay --transport direct`` does). The model is first checked against the
scenario with its training fleet (any other mismatch is refused); the other fleets are played
with ``allow_mismatch``, since the range is what this measures. Usage::

    .venv/bin/python benchmarks/fleet_range.py --days 10 --first-day 0 --jobs 1
    .venv/bin/python benchmarks/fleet_range.py --model models/neuradp-baseline.pt --span 3 --jobs 2

The figures for the shipped model: docs/results.md, "NeurADP on other fleet sizes".
"""

from __future__ import annotations

import argparse
import resource
import statistics
import sys
import time
from pathlib import Path

from app.domain.params import PRESETS, Scenario
from app.domain.warehouse import Warehouse
from app.policies.neuradp.model import check_model, read_model
from sim_client.replay import run_replay
from sim_client.spec import ReplaySpec

POLICIES = ("myopic-ilp", "neuradp")


def fleets(humans: int, agvs: int, span: int) -> list[tuple[int, int]]:
    """The fleets played: each kind varied by ``-span … +span`` with the other at its training size (no empty fleet)."""
    out = [(h, agvs) for h in range(max(0, humans - span), humans + span + 1)]
    out += [(humans, a) for a in range(max(0, agvs - span), agvs + span + 1) if a != agvs]
    return [(h, a) for h, a in out if h + a > 0]


def play(sc: Scenario, model: Path, days: int, first_day: int, jobs: int) -> dict[str, list[tuple[int, int]]]:
    """Per policy, (filled, seen) of each day, in day order."""
    kw = {"neuradp": {"model_path": str(model), "allow_mismatch": True}}
    spec = ReplaySpec(
        scenario=sc, policies=list(POLICIES), days=days, first_day=first_day, policy_kwargs=kw, transport="direct"
    )
    got: dict[str, dict[int, tuple[int, int]]] = {p: {} for p in POLICIES}
    for policy, i, res in run_replay(spec, jobs=jobs):
        got[policy][i] = (res.filled, res.seen)
    return {p: [d[i] for i in sorted(d)] for p, d in got.items()}


def row(humans: int, agvs: int, trained: tuple[int, int], res: dict[str, list[tuple[int, int]]]) -> dict:
    """The table's figures for one fleet."""
    my, neur = res["myopic-ilp"], res["neuradp"]
    seen = [s for _, s in my]
    assert seen == [s for _, s in neur], "both policies must see the same orders"
    pts = [100.0 * (n - m) / s for (n, _), (m, _), s in zip(neur, my, seen, strict=True)]
    mean_seen = statistics.fmean(seen)
    f_my, f_neur = [f for f, _ in my], [f for f, _ in neur]
    sd = statistics.stdev if len(pts) > 1 else (lambda _xs: 0.0)
    return {
        "humans": humans,
        "agvs": agvs,
        "d_humans": humans - trained[0],
        "d_agvs": agvs - trained[1],
        "seen": mean_seen,
        "myopic": statistics.fmean(f_my),
        "myopic_sd": sd(f_my),
        "neuradp": statistics.fmean(f_neur),
        "neuradp_sd": sd(f_neur),
        "margin": 100.0 * (statistics.fmean(f_neur) - statistics.fmean(f_my)) / mean_seen,
        "margin_sd": sd(pts),
        "ahead": sum(p > 0 for p in pts),
        "days": len(pts),
    }


def cpu_s() -> float:
    """CPU seconds of this process and its finished children (the replay's worker processes)."""
    me, kids = resource.getrusage(resource.RUSAGE_SELF), resource.getrusage(resource.RUSAGE_CHILDREN)
    return me.ru_utime + me.ru_stime + kids.ru_utime + kids.ru_stime


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--model", type=Path, default=Path("models/neuradp-baseline.pt"), help="NeurADP model file (.pt)")
    ap.add_argument("--scenario", default="baseline", help="preset name (the model's training scenario)")
    ap.add_argument("--days", type=int, default=10, help="test days per fleet")
    ap.add_argument("--first-day", type=int, default=0, help="first test day index")
    ap.add_argument("--jobs", type=int, default=1, help="processes simulating days")
    ap.add_argument("--span", type=int, default=2, help="workers of each kind added and removed (default 2)")
    args = ap.parse_args()
    if args.scenario not in PRESETS:
        sys.exit(f"error: unknown scenario {args.scenario!r}")
    if not args.model.is_file():
        sys.exit(f"error: model file {args.model} not found")
    if args.days < 1 or args.first_day < 0 or args.span < 0:
        sys.exit("error: need --days >= 1, --first-day >= 0 and --span >= 0")
    sc = PRESETS[args.scenario]
    net, meta = read_model(args.model)
    trained_sc = meta.get("scenario", {})
    trained = (int(trained_sc.get("humans", sc.humans)), int(trained_sc.get("agvs", sc.agvs)))
    try:  # the model must fit the scenario with its own training fleet: only the fleet size is varied
        check_model(net, meta, Warehouse.from_scenario(sc.replace(humans=trained[0], agvs=trained[1])))
    except ValueError as e:
        sys.exit(f"error: {e}")
    t0, c0 = time.perf_counter(), cpu_s()
    rows = []
    for h, a in fleets(*trained, args.span):
        rows.append(
            row(h, a, trained, play(sc.replace(humans=h, agvs=a), args.model, args.days, args.first_day, args.jobs))
        )
        r = rows[-1]
        print(f"{h} humans + {a} AGVs: {r['margin']:+.2f} points", file=sys.stderr, flush=True)
    wall, cpu = time.perf_counter() - t0, cpu_s() - c0
    last = args.first_day + args.days - 1
    print(
        f"{args.scenario}, model {args.model} (trained on {trained[0]} humans + {trained[1]} AGVs), "
        f"test days {args.first_day}–{last} ({args.days}), orders seen {rows[0]['seen']:,.1f} per day"
    )
    print()
    print("| humans | AGVs | Δ (h, a) | Myopic-ILP filled | NeurADP filled | NeurADP − Myopic-ILP (pts) | days ahead |")
    print("|---|---|---|---|---|---|---|")
    for r in rows:
        print(
            f"| {r['humans']} | {r['agvs']} | {r['d_humans']:+d}, {r['d_agvs']:+d} | "
            f"{r['myopic']:,.1f} ± {r['myopic_sd']:.1f} | {r['neuradp']:,.1f} ± {r['neuradp_sd']:.1f} | "
            f"{r['margin']:+.2f} ± {r['margin_sd']:.2f} | {r['ahead']} of {r['days']} |"
        )
    print()
    print(
        f"filled: mean ± sd over the days; margin: mean ± per-day sd. wall {wall:,.0f} s, CPU {cpu:,.0f} s "
        f"(--jobs {args.jobs})"
    )


if __name__ == "__main__":
    main()
