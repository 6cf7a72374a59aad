"""Shared set-up for the benchmarks (run from the repository root)."""

from __future__ import annotations

import importlib.util
import statistics
import time
from collections.abc import Callable
from pathlib import Path
from types import ModuleType

import numpy as np

from app.domain.model import Order, Worker, WorkerKind
from app.domain.params import Scenario
from app.domain.warehouse import Warehouse
from app.stats import percentile


def peak_epoch(
    sc: Scenario, n_orders: int, seed: int = 0, busy_share: float = 0.5
) -> tuple[Warehouse, list[Worker], list[Order]]:
    """A peak-hour epoch: the scenario's fleet, about half of it carrying one order, ``n_orders`` new orders."""
    wh = Warehouse.from_scenario(sc)
    rng = np.random.default_rng(seed)
    shelves = wh.layout.shelf_nodes
    now = 900.0
    workers: list[Worker] = []
    kinds = [WorkerKind.HUMAN] * sc.humans + [WorkerKind.AGV] * sc.agvs
    for i, kind in enumerate(kinds):
        cap = wh.capacity(kind)
        node = int(rng.choice(shelves))
        pending: tuple[Order, ...] = ()
        if rng.random() < busy_share:
            pending = (Order(f"old{i}", int(rng.choice(shelves)), now - 5, now + 10),)
        workers.append(
            Worker(
                f"w{i}",
                kind,
                cap,
                node,
                battery=float(rng.integers(30, 101)) if kind is WorkerKind.AGV else 100.0,
                pending=pending,
            )
        )
    orders = [Order(str(k), int(rng.choice(shelves)), now, now + sc.max_delay) for k in range(n_orders)]
    return wh, workers, orders


def time_ms(fn: Callable[[], object], reps: int) -> list[float]:
    fn()  # warm caches
    out = []
    for _ in range(reps):
        t = time.perf_counter()
        fn()
        out.append((time.perf_counter() - t) * 1e3)
    return out


def p99(xs: list[float]) -> float:
    """The 99th percentile of ``xs`` (``app.stats.percentile``: the nearest rank)."""
    return percentile(xs, 0.99)


def tests_helper(name: str) -> ModuleType:
    """The module ``tests/<name>.py`` (a helper the tests and a benchmark share), loaded from its file."""
    path = Path(__file__).resolve().parents[1] / "tests" / f"{name}.py"
    spec = importlib.util.spec_from_file_location(name, path)
    assert spec is not None and spec.loader is not None, path
    module = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(module)
    return module


def describe(xs: list[float]) -> str:
    return f"median {statistics.median(xs):.2f} ms, p99 {p99(xs):.2f} ms (n={len(xs)})"
