"""Compare two ``sim_client replay --format json`` outputs, timings aside: the check that a speed change kept the
figures (the same orders, decisions and results for the same seeds).

    sim_client replay --days 2 --jobs 1 --no-db --format json > before.json   # on the old tree
    sim_client replay --days 2 --jobs 1 --no-db --format json > after.json    # on the new one
    python benchmarks/same_figures.py before.json after.json

Ignores every wall-time and decision-time field (``wall_s``, ``decide_ms_*``) and the run ids; prints
"identical (timings ignored)" and exits 0, or prints each differing field (path, first value, second value)
and exits 1.
"""

from __future__ import annotations

import argparse
import json
import sys
from pathlib import Path
from typing import Any

IGNORED = {"run_ids"}


def strip(x: Any) -> Any:
    """``x`` without its timing fields and run ids."""
    if isinstance(x, dict):
        return {
            k: strip(v) for k, v in x.items() if k not in IGNORED and "wall" not in k and not k.startswith("decide_ms")
        }
    if isinstance(x, list):
        return [strip(v) for v in x]
    return x


def differences(a: Any, b: Any, path: str = "") -> list[str]:
    """Every field where ``a`` and ``b`` differ, as 'path: a != b'."""
    if type(a) is not type(b):
        return [f"{path}: {a!r} != {b!r}"]
    if isinstance(a, dict):
        return [d for k in sorted(set(a) | set(b)) for d in differences(a.get(k), b.get(k), f"{path}.{k}")]
    if isinstance(a, list):
        out = [f"{path}: {len(a)} items != {len(b)}"] if len(a) != len(b) else []
        return out + [d for i, (u, v) in enumerate(zip(a, b, strict=False)) for d in differences(u, v, f"{path}[{i}]")]
    return [] if a == b else [f"{path}: {a!r} != {b!r}"]


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("first", help="replay JSON")
    ap.add_argument("second", help="replay JSON")
    args = ap.parse_args()
    try:
        a, b = (strip(json.loads(Path(p).read_text(encoding="utf-8"))) for p in (args.first, args.second))
    except (OSError, json.JSONDecodeError) as exc:
        print(f"same_figures: {exc}", file=sys.stderr)
        return 2
    diff = differences(a, b)
    if not diff:
        print("identical (timings ignored)")
        return 0
    print("\n".join(diff))
    return 1


if __name__ == "__main__":
    sys.exit(main())
