"""One stream across replicas: PostgreSQL LISTEN/NOTIFY, with the stored epochs as the log.

Every epoch's transaction notifies the channel ``service_repo.STREAM_CHANNEL`` with
``{"w": warehouse, "e": epoch}`` (:func:`app.db.service_repo.record_epoch`); PostgreSQL delivers a
notification when, and only if, its transaction commits, in commit order, to every listening
session. Each replica keeps one listening connection (:class:`PgStreamHub`) and, per warehouse
that has subscribers here, a *cursor*: the last epoch it queued for them. On a notification past
the cursor it reads the stored epochs after the cursor (``repo.stream_epochs``: every replica's
commits, in index order) and queues each message, moving the cursor. An epoch this replica
answered itself is queued at once, from memory, when it directly follows the cursor (the common
case with sticky routing); otherwise it is read back like the others. So the messages queued for a
warehouse's subscribers are every committed epoch after the cursor's start, in order, once: the
cursor only moves by queueing the next stored epoch. Fleet changes are a second log read the same
way (``service_fleet_events``, notified as ``{"w", "f": seq}`` by their transaction), merged with the
epochs in commit order: a change made after epoch k comes after it and before epoch k + 1.

A subscriber registers before it reads the warehouse, then calls :meth:`PgStreamHub.attach`: a
warehouse without a cursor gets one at the epoch that subscriber read, and a read of the store
right after catches whatever was notified meanwhile. A lost listening connection is opened again
(with a growing pause); once it listens again, every cursor catches up from the store, so what was
committed while nobody listened is queued then. Any other message is sent to the other replicas
in the notification itself (live only), and a warehouse deleted on one replica closes its streams
on all of them.
"""

from __future__ import annotations

import asyncio
import contextlib
import json
import logging
import uuid
from collections.abc import Callable
from typing import Any

from sqlalchemy.engine import make_url
from sqlalchemy.orm import Session

from app.api.hub import StreamHub
from app.api.stream import PAGE, stored_fleet_message, stored_message
from app.db import service_repo as repo

log = logging.getLogger("dispatch.stream")

#: pauses between attempts to open the listening connection again (seconds; the last one repeats)
RECONNECT_S = (0.2, 0.5, 1.0, 2.0, 5.0)
#: the largest notification payload PostgreSQL takes (bytes, less a margin)
MAX_PAYLOAD = 7900


def conninfo(url: str) -> str:
    """A libpq connection string (URI) for a SQLAlchemy ``postgresql[+driver]://`` URL."""
    return make_url(url).set(drivername="postgresql").render_as_string(hide_password=False)


def _after(epoch: int, cursor: int | None) -> bool:
    return cursor is None or epoch > cursor


class PgStreamHub(StreamHub):
    """The stream hub of one replica among several on one PostgreSQL database."""

    def __init__(self, url: str, sessions: Callable[[], Session], maxsize: int = 64) -> None:
        super().__init__(maxsize)
        self._conninfo = conninfo(url)
        self._sessions = sessions
        self._origin = uuid.uuid4().hex  # this replica, in the notifications it sends
        self._cursor: dict[
            str, int | None
        ] = {}  # per warehouse with subscribers: the last epoch queued (None: none yet)
        self._fleet: dict[str, int] = {}  # ... and the last fleet change queued
        self._reading: dict[str, asyncio.Task[None]] = {}
        self._again: set[str] = set()
        self._listener: asyncio.Task[None] | None = None
        self._tasks: set[asyncio.Task[Any]] = set()
        #: set while the listening connection is open (tests and /readyz-style checks wait on it)
        self.listening = asyncio.Event()
        self._closing = False

    # ------------------------------------------------------------------ life cycle
    async def start(self) -> None:
        """Open the listening connection (in the background; the first attempt is waited for, a few seconds at most)."""
        self._listener = asyncio.create_task(self._listen(), name="dispatch-stream-listener")
        with contextlib.suppress(TimeoutError):
            await asyncio.wait_for(self.listening.wait(), 10.0)

    async def stop(self) -> None:
        self._closing = True
        tasks = [t for t in (self._listener, *self._reading.values(), *self._tasks) if t is not None]
        for t in tasks:
            t.cancel()
        for t in tasks:
            with contextlib.suppress(asyncio.CancelledError, Exception):
                await t

    async def _listen(self) -> None:
        import psycopg

        attempt = 0
        while not self._closing:
            try:
                conn = await psycopg.AsyncConnection.connect(self._conninfo, autocommit=True)
                async with conn:
                    await conn.execute(f"LISTEN {repo.STREAM_CHANNEL}")
                    self.listening.set()
                    if attempt:
                        log.info("stream listener connected again")
                    attempt = 0
                    for wid in list(self._cursor):  # whatever was committed while nobody listened
                        self._read_soon(wid)
                    async for note in conn.notifies():
                        self._on_notify(note.payload)
            except asyncio.CancelledError:
                raise
            except Exception as exc:
                if self._closing:
                    return
                log.warning("stream listener lost its connection (%s: %s); connecting again", type(exc).__name__, exc)
            self.listening.clear()
            await asyncio.sleep(RECONNECT_S[min(attempt, len(RECONNECT_S) - 1)])
            attempt += 1

    # ------------------------------------------------------------------ subscribers
    async def attach(self, warehouse_id: str, last_epoch: int | None, fleet_seq: int = 0) -> None:
        if warehouse_id not in self._cursor:
            self._cursor[warehouse_id] = last_epoch
            self._fleet[warehouse_id] = fleet_seq
            self._read_soon(warehouse_id)  # what was notified while the subscriber read the warehouse

    def unsubscribe(self, sub: Any) -> None:
        super().unsubscribe(sub)
        if not self.subscribers(sub.warehouse_id):
            self._cursor.pop(sub.warehouse_id, None)
            self._fleet.pop(sub.warehouse_id, None)

    # ------------------------------------------------------------------ publishing
    def publish(
        self, warehouse_id: str, message: dict[str, Any], previous: int | None = None, fleet_seq: int | None = None
    ) -> None:
        """An epoch or fleet change this replica committed: queued now when it directly follows what was queued,
        else read back from the store in order. Any other message: queued here and sent to the other replicas."""
        kind = message.get("type")
        if kind not in ("epoch", "fleet") or (kind == "fleet" and not isinstance(message.get("seq"), int)):
            self.deliver(warehouse_id, message)
            self._notify({"w": warehouse_id, "m": message, "o": self._origin})
            return
        if warehouse_id not in self._cursor:
            # no subscriber here has attached yet: queued for any that is attaching (it reads the warehouse after,
            # and skips what it already has); the cursors start with the first attach
            self.deliver(warehouse_id, message)
            return
        cursor, fleet = self._cursor[warehouse_id], self._fleet[warehouse_id]
        if kind == "epoch":
            epoch = int(message["epoch"])
            if not _after(epoch, cursor):
                return
            follows = previous == cursor and (fleet_seq is None or fleet_seq == fleet)
        else:
            seq = int(message["seq"])
            if seq <= fleet:
                return
            follows = seq == fleet + 1 and message.get("after_epoch") == cursor
        if follows and warehouse_id not in self._reading:
            self.deliver(warehouse_id, message)
            if kind == "epoch":
                self._cursor[warehouse_id] = epoch
            else:
                self._fleet[warehouse_id] = seq
        else:
            self._read_soon(warehouse_id)

    def close(self, warehouse_id: str) -> None:
        super().close(warehouse_id)
        self._notify({"w": warehouse_id, "x": "deleted", "o": self._origin})

    def _on_notify(self, payload: str) -> None:
        try:
            note = json.loads(payload)
            wid = str(note["w"])
        except (ValueError, KeyError, TypeError):
            log.warning("stream listener: unreadable notification %r", payload[:200])
            return
        if note.get("o") == self._origin:
            return  # sent by this replica, already queued here
        if "e" in note:
            if wid in self._cursor and _after(int(note["e"]), self._cursor[wid]):
                self._read_soon(wid)
        elif "f" in note:
            if wid in self._fleet and int(note["f"]) > self._fleet[wid]:
                self._read_soon(wid)
        elif note.get("x") == "deleted":
            super().close(wid)
        elif isinstance(note.get("m"), dict):
            self.deliver(wid, note["m"])

    def _notify(self, payload: dict[str, Any]) -> None:
        text = json.dumps(payload, separators=(",", ":"))
        if len(text.encode()) > MAX_PAYLOAD:
            log.warning(
                "stream event for %s too large to send to the other replicas (%d bytes)", payload.get("w"), len(text)
            )
            return

        def send() -> None:
            with self._sessions() as s, s.begin():
                repo.notify(s, payload)

        task = asyncio.get_running_loop().create_task(asyncio.to_thread(send))
        self._tasks.add(task)
        task.add_done_callback(self._sent)

    def _sent(self, task: asyncio.Task[Any]) -> None:
        self._tasks.discard(task)
        if not task.cancelled() and task.exception() is not None:
            log.warning("stream event not sent to the other replicas: %s", task.exception())

    # ------------------------------------------------------------------ reading the log
    def _read_soon(self, warehouse_id: str) -> None:
        """Queue the stored epochs after the warehouse's cursor (one reader per warehouse; asked again while
        it reads, it reads once more)."""
        if self._closing:
            return
        if warehouse_id in self._reading:
            self._again.add(warehouse_id)
            return
        self._reading[warehouse_id] = asyncio.get_running_loop().create_task(self._read(warehouse_id))

    async def _read(self, warehouse_id: str) -> None:
        try:
            while warehouse_id in self._cursor:
                self._again.discard(warehouse_id)
                after, fleet_after = self._cursor[warehouse_id], self._fleet[warehouse_id]
                epochs, changes, full = await asyncio.to_thread(self._stored, warehouse_id, after, fleet_after)
                for kind, key, message in self._in_order(warehouse_id, epochs, changes):
                    if warehouse_id not in self._cursor:
                        return
                    if kind == "epoch" and _after(key, self._cursor[warehouse_id]):
                        self.deliver(warehouse_id, message)
                        self._cursor[warehouse_id] = key
                    elif kind == "fleet" and key > self._fleet[warehouse_id]:
                        self.deliver(warehouse_id, message)
                        self._fleet[warehouse_id] = key
                if not full and warehouse_id not in self._again:
                    return
        except asyncio.CancelledError:
            raise
        except Exception as exc:  # the next notification (or reconnect) reads again from the same cursors
            log.warning(
                "stream: reading the stored epochs of %s failed (%s: %s)", warehouse_id, type(exc).__name__, exc
            )
        finally:
            self._reading.pop(warehouse_id, None)

    @staticmethod
    def _in_order(
        warehouse_id: str, epochs: list[repo.StoredEpoch], changes: tuple[list[dict[str, Any]], list[dict[str, Any]]]
    ) -> list[tuple[str, int, dict[str, Any]]]:
        """The epochs and fleet changes read, in the order they were committed: a change made after epoch k
        comes after it and before epoch k + 1. Where a page was full, only what precedes its last item."""
        events, fleet = changes
        items: list[tuple[tuple[int, int, int], str, int, dict[str, Any]]] = [
            ((row.epoch, 0, 0), "epoch", row.epoch, stored_message(row)) for row in epochs
        ]
        for ev in events:
            at = -1 if ev["after_epoch"] is None else int(ev["after_epoch"])
            items.append(
                ((at, 1, int(ev["seq"])), "fleet", int(ev["seq"]), stored_fleet_message(warehouse_id, ev, fleet))
            )
        items.sort(key=lambda x: x[0])
        bound: tuple[int, int, int] | None = None
        if len(epochs) == PAGE:  # a fleet change after the last epoch read may come after epochs not read yet
            bound = (epochs[-1].epoch, 1, 1 << 62)
        if len(events) == PAGE:  # an epoch after the last change read may come after changes not read yet
            last = max(k for k, kind, _, _ in items if kind == "fleet")
            bound = last if bound is None else min(bound, last)
        return [(kind, key, msg) for k, kind, key, msg in items if bound is None or k <= bound]

    def _stored(
        self, warehouse_id: str, after: int | None, fleet_after: int
    ) -> tuple[list[repo.StoredEpoch], tuple[list[dict[str, Any]], list[dict[str, Any]]], bool]:
        """The stored epochs after ``after`` and fleet changes after ``fleet_after`` (with the workers now, when
        there are changes), and whether a page was full."""
        with self._sessions() as s:
            epochs = repo.stream_epochs(s, warehouse_id=warehouse_id, after=after, limit=PAGE)
            events = repo.stream_fleet_events(s, warehouse_id=warehouse_id, after_seq=fleet_after, limit=PAGE)
            fleet = repo.fleet_rows(s, warehouse_id=warehouse_id) if events else []
        return epochs, (events, fleet), len(epochs) == PAGE or len(events) == PAGE
