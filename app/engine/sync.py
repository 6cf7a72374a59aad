"""What a replica pays to catch up with what other replicas committed.

Several replicas share one PostgreSQL database; each keeps an in-memory copy of every
warehouse (its engine and state) and the version of that copy, ``(created_at, last_epoch)``.
When another replica answered epochs since (a load balancer that does not keep a warehouse
on one replica), the copy is stale and is reloaded under the epoch's row lock, and the
decision worker process deciding the warehouse is brought up to date.

:class:`ReloadStats` counts those catch-ups and their seconds per warehouse and kind: ``full``
(a stale copy read again from the database), ``worker`` (a decision worker sent the state it
lacks), and the first copy a replica or a worker builds of a warehouse (``load``, ``worker-load``:
configuration and state, once per warehouse and process), exposed on ``/metrics`` as ``dispatch_state_reloads_total`` and
``dispatch_state_reload_seconds_total`` (``benchmarks/replicas.py`` reads them: the reload's share
of an epoch's round trip).
"""

from __future__ import annotations

import threading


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
