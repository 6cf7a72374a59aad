"""Feasible-batch enumeration for a peak epoch: 10 workers, 25 orders, capacity 2 and 3.

Target: median <= 5 ms at capacity 2 on the 2-core dev machine.
Run: .venv/bin/python benchmarks/enumeration.py
"""

from __future__ import annotations

from _common import describe, peak_epoch, time_ms

from app.domain.feasibility import EpochOrders, enumerate_batches
from app.domain.params import BASELINE


def main() -> None:
    for cap in (2, 3):
        sc = BASELINE.replace(human_capacity=cap, agv_capacity=cap)
        wh, workers, orders = peak_epoch(sc, 25)

        def run(wh=wh, workers=workers, orders=orders) -> int:
            eo = EpochOrders.of(orders)
            return sum(len(enumerate_batches(wh, w, eo, 900.0)) for w in workers)

        n = run()
        print(f"capacity {cap}: {n} feasible batches for 10 workers x 25 orders; {describe(time_ms(run, 300))}")


if __name__ == "__main__":
    main()
