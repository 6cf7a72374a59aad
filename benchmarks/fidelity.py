"""Fidelity: replay the authors' recorded days and compare with the authors' simulator and the paper.

Reads ``../shared/data/authors-baseline`` (100 recorded baseline days: orders and each day's
fleet) and ``../shared/data/authors-sensitivity`` (each sensitivity scenario's fleets of days
0-9; orders = the baseline's days 0-9, except ``human-only-40`` with its own CSV). Neither is
part of the project; the tests never need them.

By default every day is played in the ``authors`` semantics (app/domain/semantics.py: the
seven rules of the authors' simulator) and Myopic-ILP is run under both idle-AGV tie rules,
so each figure has its column in the authors' table (the sensitivity README):

    .venv/bin/python benchmarks/fidelity.py --jobs 2                              # everything
    .venv/bin/python benchmarks/fidelity.py --only sensitivity --scenarios delay-10 --policies hf-20
    .venv/bin/python benchmarks/fidelity.py --only baseline --days 50 --semantics project \
        --policies hf-20,rf-20,myopic-ilp

The authors' per-day figures are not published, only 10-day (and the baseline's 100-day)
means; so per-day agreement cannot be checked against them here. What is printed per day is
HF-20's orders filled and, with ``--compare-semantics``, the days on which the project's own
semantics and the authors' semantics differ.
"""

from __future__ import annotations

import argparse
import statistics
import sys
import time
from pathlib import Path
from typing import Any

from app.domain.params import PRESETS, Scenario
from app.domain.semantics import SEMANTICS, Semantics
from sim_client.replay import run_replay
from sim_client.simulator import DayResult
from sim_client.spec import ReplaySpec

#: the first ``shared/data`` beside the checkout or above it (../shared from the repository root)
SHARED = next(
    (p / "shared/data" for p in Path(__file__).resolve().parents if (p / "shared/data/authors-baseline").is_dir()),
    Path(__file__).resolve().parents[2] / "shared/data",
)

#: the authors' simulator on the 100 recorded baseline days (SCENARIO.md)
BASELINE_100 = {"hf-20": 1944.7, "rf-20": 1918.4, "myopic-ilp": 1966.5}
#: the paper's 50-day figures
PAPER = {
    "baseline": {"myopic-ilp": 1966.66, "hf-20": 1946.02, "rf-20": 1918.80},
    "delay-10": {"myopic-ilp": 1722.38, "hf-20": 1695.52},
    "delay-20": {"myopic-ilp": 1935.16, "hf-20": 1934.34},
    "capacity-a2-h3": {"myopic-ilp": 2140.88, "hf-20": 2125.10},
    "capacity-a3-h2": {"myopic-ilp": 2115.02, "hf-20": 2121.90},
    "workers-10h-0a": {"myopic-ilp": 2019.24, "hf-20": 2027.26},
    "workers-0h-10a": {"myopic-ilp": 1880.76, "hf-20": 1826.42},
    "speed-h0.5-a1": {"myopic-ilp": 1651.30, "hf-20": 1510.86},
    "human-only-40": {"myopic-ilp": 1899.98, "hf-20": 1872.00},
}
#: the authors' simulator on days 0-9 of each scenario (authors-sensitivity/README.md):
#: (Myopic-ILP stay first, Myopic-ILP charge first, HF-20); None = not measured
AUTHORS_10 = {
    "baseline": (1927.1, 1979.8, 1947.6),
    "delay-10": (1721.7, 1852.9, 1695.0),
    "delay-20": (1931.4, 1972.6, 1939.4),
    "capacity-a2-h3": (2136.9, 2190.6, 2122.1),
    "capacity-a3-h2": (2107.1, None, 2121.9),
    "workers-10h-0a": (2023.3, 2023.3, 2029.9),
    "workers-0h-10a": (1840.7, 1891.9, 1827.9),
    "speed-h0.5-a1": (1642.2, 1676.8, 1516.6),
    "human-only-40": (1876.5, None, 1825.0),
}
TIES = ("stay-first", "charge-first")


def replay(
    sc: Scenario, policies: list[str], days: int, orders: Path, fleet: Path, jobs: int
) -> dict[str, list[DayResult]]:
    # the shipped NeurADP model is tied to the default semantics; elsewhere it runs as a (flagged) mismatch
    kw = {"neuradp": {"allow_mismatch": True}} if sc.semantics != Semantics() else {}
    spec = ReplaySpec(
        scenario=sc, policies=policies, days=days, orders_file=str(orders), fleet_file=str(fleet), policy_kwargs=kw
    )
    out: dict[str, list[DayResult]] = {p: [] for p in policies}
    for pol, _, res in run_replay(spec, jobs=jobs):
        out[pol].append(res)
    for p in out:
        out[p].sort(key=lambda r: r.day)
    return out


def runs(sem: Semantics, policies: list[str], ties: tuple[str, ...]) -> list[tuple[str, str, Semantics]]:
    """(label, policy, semantics) per column: Myopic-ILP once per tie rule asked for."""
    cols = []
    for p in policies:
        if p == "myopic-ilp":
            cols += [(f"myopic-ilp/{t}", p, sem.replace(idle_tie=t)) for t in ties]
        else:
            cols.append((p, p, sem))
    return cols


def reference(scenario: str, label: str, days: int) -> float | None:
    if scenario == "baseline" and days == 100:
        return BASELINE_100.get(label.split("/")[0]) if not label.startswith("myopic-ilp/") else None
    if days != 10 or scenario not in AUTHORS_10:
        return None
    stay, charge, hf = AUTHORS_10[scenario]
    return {"myopic-ilp/stay-first": stay, "myopic-ilp/charge-first": charge, "hf-20": hf}.get(label)


def fmt(x: float | None, spec: str = ",.1f") -> str:
    return "–" if x is None else format(x, spec)


def run_scenario(
    name: str,
    sc: Scenario,
    days: int,
    orders: Path,
    fleet: Path,
    sem: Semantics,
    policies: list[str],
    ties: tuple[str, ...],
    jobs: int,
    compare: bool,
) -> list[dict[str, Any]]:
    t0 = time.perf_counter()
    rows: list[dict[str, Any]] = []
    per_day: dict[str, list[int]] = {}
    for label, pol, s in runs(sem, policies, ties):
        res = replay(sc.replace(semantics=s), [pol], days, orders, fleet, jobs)[pol]
        filled = [r.filled for r in res]
        mean = statistics.fmean(filled)
        ref = reference(name, label, days)
        paper = PAPER.get(name, {}).get(pol)
        rows.append(
            {
                "scenario": name,
                "policy": label,
                "filled": mean,
                "authors": ref,
                "diff": None if ref is None else (mean - ref) / ref,
                "paper": paper,
                "accepted": statistics.fmean(r.accepted for r in res),
                "charges": statistics.fmean(r.charge_decisions for r in res),
                "battery": statistics.fmean(r.mean_agv_battery for r in res),
                "min_battery": min(r.min_agv_battery for r in res),
            }
        )
        per_day[label] = filled
        if compare and pol == "hf-20" and s.name != "project":
            proj = replay(sc, [pol], days, orders, fleet, jobs)[pol]
            diffs = [(r.day, r.filled, q.filled) for r, q in zip(res, proj, strict=True) if r.filled != q.filled]
            print(
                f"  {name} hf-20: {len(diffs)} of {days} days differ between {s.name} and project semantics: "
                f"{diffs[:10]}"
            )
    print(f"\n### {name}: days 0-{days - 1}, semantics {sem.to_dict()} ({time.perf_counter() - t0:.0f} s)\n")
    print(
        "| policy | filled | authors' simulator | diff | paper | accepted | charge decisions/day | mean AGV battery | "
        "min AGV battery |"
    )
    print("|---|---|---|---|---|---|---|---|---|")
    for r in rows:
        diff = "–" if r["diff"] is None else f"{r['diff']:+.2%}"
        print(
            f"| {r['policy']} | {r['filled']:,.2f} | {fmt(r['authors'])} | {diff} | {fmt(r['paper'], ',.2f')} | "
            f"{r['accepted']:,.2f} | {r['charges']:.1f} | {r['battery']:.2f} | {r['min_battery']:.2f} |"
        )
    print()
    for label, filled in per_day.items():
        print(f"{label} per day: {filled}")
    return rows


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--data", default=str(SHARED), help="folder holding authors-baseline/ and authors-sensitivity/")
    ap.add_argument("--only", choices=("baseline", "sensitivity", "both"), default="both")
    ap.add_argument("--days", type=int, default=50, help="recorded baseline days (sensitivity scenarios: always 10)")
    ap.add_argument("--scenarios", default=",".join(AUTHORS_10), help="sensitivity scenarios, comma list")
    ap.add_argument("--policies", default="hf-20,myopic-ilp")
    ap.add_argument("--semantics", default="authors", choices=tuple(SEMANTICS))
    ap.add_argument(
        "--switch",
        action="append",
        default=[],
        metavar="NAME=VALUE",
        help="override one semantics switch, e.g. --switch pick_all_at_node=false (repeatable)",
    )
    ap.add_argument(
        "--ties",
        default=None,
        help="Myopic-ILP idle tie rules to run (default: both in authors semantics, else the semantics' own)",
    )
    ap.add_argument(
        "--compare-semantics", action="store_true", help="also list HF-20 days that differ from the project semantics"
    )
    ap.add_argument("--jobs", type=int, default=2)
    args = ap.parse_args()
    base = Path(args.data) / "authors-baseline"
    sens = Path(args.data) / "authors-sensitivity"
    if not (base / "orders.csv").exists():
        sys.exit(f"error: no recorded days at {base} (expected orders.csv and initial_fleet.json)")
    sem = SEMANTICS[args.semantics]
    overrides: dict[str, Any] = {}
    for item in args.switch:
        key, _, value = item.partition("=")
        overrides[key] = {"true": True, "false": False}.get(value.lower(), value)
    if overrides:
        try:
            sem = Semantics.of({"preset": args.semantics, **overrides})
        except ValueError as exc:
            sys.exit(f"error: {exc}")
    ties = tuple(args.ties.split(",")) if args.ties else (TIES if sem.name == "authors" else (sem.idle_tie,))
    policies = args.policies.split(",")
    t0 = time.perf_counter()
    if args.only in ("baseline", "both"):
        run_scenario(
            "baseline",
            PRESETS["baseline"],
            args.days,
            base / "orders.csv",
            base / "initial_fleet.json",
            sem,
            policies,
            ties,
            args.jobs,
            args.compare_semantics,
        )
    if args.only in ("sensitivity", "both"):
        for name in args.scenarios.split(","):
            if name not in AUTHORS_10:
                sys.exit(f"error: unknown sensitivity scenario {name!r}: use {', '.join(AUTHORS_10)}")
            orders = sens / "human-only-40.orders.csv" if name == "human-only-40" else base / "orders.csv"
            run_scenario(
                name,
                PRESETS[name],
                10,
                orders,
                sens / f"{name}.fleet.json",
                sem,
                policies,
                ties,
                args.jobs,
                args.compare_semantics,
            )
    print(f"\ntotal {time.perf_counter() - t0:.0f} s with {args.jobs} job(s)")


if __name__ == "__main__":
    main()
