"""A replica catching up with what other replicas committed, and what that costs.

Several replicas share one PostgreSQL database; each keeps an in-memory copy of every
warehouse (its engine and state) and the version of that copy, ``(created_at, last_epoch,
fleet_version)``.
When another replica answered epochs since (a load balancer that does not keep a warehouse on
one replica), the copy is stale and catches up under the epoch's row lock:

* **delta** (the copy is at epoch ``k`` of the same warehouse, the database at ``m > k``): only the
  order rows written by epochs after ``k`` (``service_orders.updated_epoch > k``: every epoch's
  write sets it; a row without it is read too) and the worker rows (a few per warehouse) are read
  and merged into the copy, an order keeping its place. The merged state is the committed one:
  the copy was the committed state of epoch ``k``, and every row written since is read again;
* **full** (a copy of no epoch yet, or a fleet change since: anything else than epochs moved on):
  every order and worker row is read, as at start-up; **load**: the first copy a replica builds of
  a warehouse.

The decision worker process deciding the warehouse catches up the same way: it is sent the
:class:`Delta` with the epoch (it holds the copy's epoch ``k`` from its own last step), else the
whole state (``worker``; ``worker-load``: its first copy, with the configuration).

:class:`ReloadStats` counts the catch-ups and their seconds per warehouse and kind, exposed on
``/metrics`` as ``dispatch_state_reloads_total`` and ``dispatch_state_reload_seconds_total``
(``benchmarks/replicas.py`` reads them: the reload's share of an epoch's round trip).
"""

from __future__ import annotations

import threading
from collections.abc import Callable
from dataclasses import dataclass
from typing import Any

from sqlalchemy.orm import Session

from app.db import service_repo as repo
from app.engine.core import EngineState, OrderRecord, WarehouseEngine, restore_state

Version = tuple[Any, ...]  # (created_at, last_epoch, fleet_version)


@dataclass(frozen=True)
class Delta:
    """What changed from the committed state of epoch ``since`` to that of epoch ``epoch``: the order records
    written in between and every worker as the engine holds them (plans included)."""

    since: int
    epoch: int
    time: float | None
    orders: tuple[OrderRecord, ...]
    workers: tuple[Any, ...]

    def apply(self, base: EngineState) -> EngineState:
        """``base`` (the state of epoch ``since``) brought to epoch ``epoch``; an order keeps its place."""
        if base.last_epoch != self.since:
            raise ValueError(f"a delta from epoch {self.since} applied to the state of epoch {base.last_epoch}")
        orders = dict(base.orders)
        for r in self.orders:
            orders[r.order.id] = r
        return EngineState(self.workers, orders, self.epoch, self.time)


def delta_applies(known: Version | None, current: Version, eng: WarehouseEngine) -> bool:
    """Whether a copy of version ``known`` (held by ``eng``) catches up with ``current`` by a delta: the same
    warehouse, the copy at an epoch, the database at a later one, and nothing else changed (the fleet)."""
    if known is None or len(known) != len(current) or known[0] != current[0] or tuple(known[2:]) != tuple(current[2:]):
        return False
    k, m = known[1], current[1]
    return k is not None and m is not None and m > k and eng.state.last_epoch == k


def delta_state(
    s: Session, eng: WarehouseEngine, head: Any, record: Callable[[Any], OrderRecord]
) -> tuple[EngineState, Delta]:
    """The committed state of ``head`` (a warehouse row: id, last epoch and time) from the copy ``eng.state``
    (an older epoch of the same warehouse): the order rows written since, merged, and the worker rows."""
    since = eng.state.last_epoch
    assert since is not None
    changed = tuple(record(o) for o in repo.changed_orders(s, warehouse_id=head.id, since_epoch=since))
    orders = dict(eng.state.orders)
    for r in changed:
        orders[r.order.id] = r
    rows = repo.worker_rows(s, warehouse_id=head.id)
    planned = [
        orders[i] for r in rows for i in (*r["pending"], *r["onboard"])
    ]  # the plans' orders: all restore_state reads
    workers = restore_state(eng.config.fleet, rows, planned, head.last_epoch, head.last_time).workers
    state = EngineState(workers, orders, head.last_epoch, head.last_time)
    return state, Delta(since, int(head.last_epoch), head.last_time, changed, workers)


class ReloadStats:
    """Catch-ups per (warehouse, kind) and their seconds (thread-safe; read by the metrics collector)."""

    def __init__(self) -> None:
        self._lock = threading.Lock()
        self._counts: dict[tuple[str, str], int] = {}
        self._seconds: dict[tuple[str, str], float] = {}

    def add(self, warehouse_id: str, kind: str, seconds: float) -> None:
        key = (warehouse_id, kind)
        with self._lock:
            self._counts[key] = self._counts.get(key, 0) + 1
            self._seconds[key] = self._seconds.get(key, 0.0) + seconds

    def forget(self, warehouse_id: str) -> None:
        with self._lock:
            for key in [k for k in self._counts if k[0] == warehouse_id]:
                self._counts.pop(key, None)
                self._seconds.pop(key, None)

    def snapshot(self) -> list[tuple[str, str, int, float]]:
        """(warehouse, kind, count, seconds) for every series."""
        with self._lock:
            return [(w, k, n, self._seconds[(w, k)]) for (w, k), n in sorted(self._counts.items())]
