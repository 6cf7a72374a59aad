"""One simulated baseline day with the greedy test policy (and the HF-20 heuristic).

Target: a greedy day <= 2 s on the 2-core dev machine.
Run: .venv/bin/python benchmarks/greedy_day.py
"""

from __future__ import annotations

import statistics
import time

from app.domain.params import BASELINE
from app.domain.warehouse import Warehouse
from app.policies.registry import make_policy
from sim_client.arrivals import OrderGenerator
from sim_client.fleet import generate_fleet
from sim_client.simulator import simulate_day


def main() -> None:
    wh = Warehouse.from_scenario(BASELINE)
    gen = OrderGenerator(BASELINE, 0)
    for name in ("greedy", "hf-20"):
        walls = []
        for day in range(5):
            epochs, fleet = gen.day(day), generate_fleet(wh, 0, day)
            t = time.perf_counter()
            r = simulate_day(wh, make_policy(name), epochs, fleet, day=day)
            walls.append(time.perf_counter() - t)
        print(
            f"{name}: one baseline day median {statistics.median(walls):.2f} s over 5 days (last: filled "
            f"{r.filled}/{r.seen})"
        )


if __name__ == "__main__":
    main()
