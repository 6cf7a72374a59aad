"""Feasible-batch enumeration for a peak epoch: 10 workers, 25 orders, capacity 2 and 3.

Times the epoch's enumeration both ways: worker by worker (``enumerate_batches``, one fleet pass per worker)
and for the whole fleet at once (``enumerate_fleet``, what ``EpochState.options`` runs; the same arrays,
checked here).
Target: median <= 5 ms at capacity 2 on the 2-core dev machine.
Run: .venv/bin/python benchmarks/enumeration.py
"""

from __future__ import annotations

from _common import describe, peak_epoch, time_ms

from app.domain.feasibility import EpochOrders, enumerate_batches, enumerate_fleet
from app.domain.params import BASELINE


def main() -> None:
    for cap in (2, 3):
        sc = BASELINE.replace(human_capacity=cap, agv_capacity=cap)
        wh, workers, orders = peak_epoch(sc, 25)
        eo = EpochOrders.of(orders)

        def per_worker(wh=wh, workers=workers, eo=eo) -> int:
            return sum(len(enumerate_batches(wh, w, eo, 900.0)) for w in workers)

        def fleet(wh=wh, workers=workers, eo=eo) -> int:
            return sum(len(o) for o in enumerate_fleet(wh, workers, eo, 900.0))

        ref = [enumerate_batches(wh, w, eo, 900.0) for w in workers]
        for a, b in zip(ref, enumerate_fleet(wh, workers, eo, 900.0), strict=True):
            for f in ("members", "sizes", "minutes", "routes"):
                assert getattr(a, f).tobytes() == getattr(b, f).tobytes(), f"enumerate_fleet differs in {f}"
        n = per_worker()
        print(f"capacity {cap}: {n} feasible batches for 10 workers x 25 orders")
        print(f"  worker by worker: {describe(time_ms(per_worker, 300))}")
        print(f"  whole fleet:      {describe(time_ms(fleet, 300))}")


if __name__ == "__main__":
    main()
