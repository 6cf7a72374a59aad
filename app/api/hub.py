"""The WebSocket hub: per-subscriber bounded queues, so a slow subscriber never delays an epoch.

``publish`` never waits: each subscriber has its own queue of ``maxsize`` messages; when it
is full the oldest message is dropped (and counted, the subscriber sees ``dropped`` in the
next message it gets). A subscriber's own task drains its queue into its socket; the epochs
among dropped messages are read again from the stored epochs (``app.api.stream``), so a
subscriber still gets every epoch.

This hub serves one process (SQLite: the service is one process, so every epoch is published
here, in commit order). Several replicas on PostgreSQL use :class:`app.api.pg_stream.PgStreamHub`,
which adds the epochs the other replicas commit.
"""

from __future__ import annotations

import asyncio
from dataclasses import dataclass, field
from typing import Any


@dataclass(eq=False)
class Subscriber:
    warehouse_id: str
    queue: asyncio.Queue[dict[str, Any] | None]
    dropped: int = 0
    delivered: int = field(default=0)


class StreamHub:
    """Fan-out of epoch messages to the subscribers of each warehouse."""

    def __init__(self, maxsize: int = 64) -> None:
        self.maxsize = maxsize
        self._subs: dict[str, set[Subscriber]] = {}

    async def start(self) -> None:
        """Start what the hub needs (nothing for one process)."""

    async def stop(self) -> None:
        """Stop it (nothing for one process)."""

    def subscribe(self, warehouse_id: str) -> Subscriber:
        sub = Subscriber(warehouse_id, asyncio.Queue(maxsize=self.maxsize))
        self._subs.setdefault(warehouse_id, set()).add(sub)
        return sub

    async def attach(self, warehouse_id: str, last_epoch: int | None, fleet_seq: int = 0) -> None:
        """A subscriber of ``warehouse_id`` has subscribed and then read the warehouse at ``last_epoch`` and fleet
        change ``fleet_seq``: from here on its queue gets every epoch and fleet change after those (one process:
        every one is published here after its commit, in commit order)."""

    def unsubscribe(self, sub: Subscriber) -> None:
        subs = self._subs.get(sub.warehouse_id)
        if subs is not None:
            subs.discard(sub)
            if not subs:
                self._subs.pop(sub.warehouse_id, None)

    def subscribers(self, warehouse_id: str) -> int:
        return len(self._subs.get(warehouse_id, ()))

    def publish(
        self, warehouse_id: str, message: dict[str, Any], previous: int | None = None, fleet_seq: int | None = None
    ) -> None:
        """Queue ``message`` for every subscriber of the warehouse, dropping the oldest on overflow.

        ``previous`` and ``fleet_seq``: for an epoch's message, the index of the epoch it follows (None: the
        first) and the last fleet change before it, which a hub shared by replicas uses to keep the order;
        one process publishes in commit order anyway."""
        self.deliver(warehouse_id, message)

    def deliver(self, warehouse_id: str, message: dict[str, Any]) -> None:
        """Queue ``message`` for every local subscriber of the warehouse."""
        for sub in list(self._subs.get(warehouse_id, ())):
            self._put(sub, message)

    def close(self, warehouse_id: str) -> None:
        """Tell every subscriber of the warehouse that the stream ended (the warehouse was deleted)."""
        for sub in list(self._subs.get(warehouse_id, ())):
            self._put(sub, None)

    @staticmethod
    def _put(sub: Subscriber, message: dict[str, Any] | None) -> None:
        while True:
            try:
                sub.queue.put_nowait(message)
                return
            except asyncio.QueueFull:
                try:
                    sub.queue.get_nowait()
                    sub.dropped += 1
                except asyncio.QueueEmpty:  # pragma: no cover - another consumer emptied it
                    pass
