"""NeurADP's margin over Myopic-ILP and HF-20 on the test days, per model and over seeds.

Plays every model given on two day sets and prints, per model and as mean ± sd over the
models (e.g. the same config trained with three seeds), NeurADP's orders filled and its
margin in points of orders seen over Myopic-ILP and HF-20 on the same days:

* ``generated``: test days 0 … N−1 of the scenario's order generator (seed 0), as
  ``sim_client replay --days N`` plays them (training and model-selection days are ≥ 500,000);
* ``recorded``: the paper's recorded test days, the first N days of
  ``../shared/data/authors-baseline`` (orders and each day's starting fleet), when that folder
  exists (a user's checkout has none: the set is then skipped, and said so).

Myopic-ILP and HF-20 are played once per day set; every model plays the same days. Results
of each (day set, policy or model file) are cached in ``--cache`` (JSON, keyed by the model
file's content hash) so an interrupted run resumes. Usage::

    .venv/bin/python benchmarks/margin.py models/neuradp-baseline.pt /tmp/s1.pt /tmp/s2.pt --days 50 --jobs 2
"""

from __future__ import annotations

import argparse
import hashlib
import json
import statistics
import sys
from pathlib import Path

from app.domain.params import PRESETS
from sim_client.replay import run_replay
from sim_client.spec import ReplaySpec

RECORDED = Path(__file__).resolve().parents[2] / "shared" / "data" / "authors-baseline"


def file_key(path: Path) -> str:
    return hashlib.sha256(path.read_bytes()).hexdigest()[:16]


def play(spec_kw: dict, policy: str, days: int, jobs: int, model: Path | None) -> list[dict]:
    kw = {"neuradp": {"model_path": str(model)}} if model else {}
    spec = ReplaySpec(
        scenario=spec_kw["scenario"],
        policies=[policy],
        days=days,
        policy_kwargs=kw,
        orders_file=spec_kw.get("orders_file"),
        fleet_file=spec_kw.get("fleet_file"),
    )
    out = [(i, res) for _, i, res in run_replay(spec, jobs=jobs)]
    out.sort(key=lambda t: t[0])
    return [{"filled": r.filled, "seen": r.seen} for _, r in out]


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("models", nargs="+", type=Path, help="NeurADP model files (.pt)")
    ap.add_argument("--scenario", default="baseline")
    ap.add_argument("--days", type=int, default=50)
    ap.add_argument("--jobs", type=int, default=2)
    ap.add_argument("--sets", default="generated,recorded", help="day sets, comma list")
    ap.add_argument("--cache", type=Path, default=Path("var/margin-cache.json"))
    args = ap.parse_args()
    for m in args.models:
        if not m.is_file():
            sys.exit(f"error: model file {m} not found")
    if args.scenario not in PRESETS:
        sys.exit(f"error: unknown scenario {args.scenario!r}")
    sc = PRESETS[args.scenario]
    sets: dict[str, dict] = {}
    for name in args.sets.split(","):
        if name == "generated":
            sets[name] = {"scenario": sc}
        elif name == "recorded":
            if args.scenario != "baseline":
                print("recorded: only the baseline has recorded test days; skipped", file=sys.stderr)
            elif not (RECORDED / "orders.csv").exists():
                print(f"recorded: no recorded days at {RECORDED}; skipped", file=sys.stderr)
            else:
                sets[name] = {
                    "scenario": sc,
                    "orders_file": str(RECORDED / "orders.csv"),
                    "fleet_file": str(RECORDED / "initial_fleet.json"),
                }
        else:
            sys.exit(f"error: unknown day set {name!r} (generated, recorded)")
    cache: dict = json.loads(args.cache.read_text()) if args.cache.exists() else {}

    def cached(key: str, fn) -> list[dict]:
        if key not in cache:
            cache[key] = fn()
            args.cache.parent.mkdir(parents=True, exist_ok=True)
            args.cache.write_text(json.dumps(cache))
        return cache[key]

    for set_name, skw in sets.items():
        base = f"{args.scenario}/{set_name}/{args.days}"
        ref = {
            p: cached(f"{base}/{p}", lambda p=p, skw=skw: play(skw, p, args.days, args.jobs, None))
            for p in ("myopic-ilp", "hf-20")
        }
        seen = statistics.fmean(d["seen"] for d in ref["myopic-ilp"])
        fill = {p: statistics.fmean(d["filled"] for d in v) for p, v in ref.items()}
        print(
            f"\n{set_name} test days ({args.days}, scenario {args.scenario}): orders seen {seen:,.2f}; "
            f"Myopic-ILP {fill['myopic-ilp']:,.2f}, HF-20 {fill['hf-20']:,.2f}"
        )
        print(f"{'model':<40} {'NeurADP filled':>15} {'− Myopic-ILP (pts)':>19} {'− HF-20 (pts)':>14}")
        m_my, m_hf = [], []
        for m in args.models:
            res = cached(
                f"{base}/neuradp/{file_key(m)}", lambda m=m, skw=skw: play(skw, "neuradp", args.days, args.jobs, m)
            )
            f = statistics.fmean(d["filled"] for d in res)
            a, b = 100 * (f - fill["myopic-ilp"]) / seen, 100 * (f - fill["hf-20"]) / seen
            m_my.append(a)
            m_hf.append(b)
            print(f"{str(m):<40} {f:>15,.2f} {a:>+19.2f} {b:>+14.2f}")
        if len(args.models) > 1:
            print(
                f"{'mean ± sd over ' + str(len(args.models)) + ' models':<40} {'':>15} "
                f"{statistics.fmean(m_my):>+13.2f} ± {statistics.stdev(m_my):.2f} "
                f"{statistics.fmean(m_hf):>+8.2f} ± {statistics.stdev(m_hf):.2f}"
            )


if __name__ == "__main__":
    main()
