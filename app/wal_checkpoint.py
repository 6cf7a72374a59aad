"""SQLite's WAL checkpoints in a background thread, never in an epoch's commit.

In WAL mode SQLite appends each commit to the ``-wal`` file and, by default, the commit that
takes that file past 1,000 pages also copies them back into the database file and syncs it (an
*automatic checkpoint*). That commit is the one an epoch waits for: measured from a WMS client
(``benchmarks/client_tail.py``, the service's phases timed), the commit took 0.2 ms at the median
and 10-40 ms on the few epochs that checkpointed, about one in 60, which made the p99 and the
largest round trips of every policy.

:class:`WalCheckpointer` runs ``PRAGMA wal_checkpoint(PASSIVE)`` on its own connection every
``interval_s`` seconds: a passive checkpoint copies what no reader still needs without waiting
for readers or writers, and commits go on meanwhile (they only append to the WAL). Done often
enough, the WAL never reaches the automatic threshold, so no commit checkpoints; SQLite's own
automatic checkpoint stays on as the safety net of a burst larger than that. Durability is
unchanged (a committed frame in the WAL survives a crash as before). Nothing runs for other
databases (PostgreSQL, in-memory SQLite).
"""

from __future__ import annotations

import logging
import threading

from sqlalchemy import Engine
from sqlalchemy.exc import SQLAlchemyError

from app.db.session import sqlite_file_path

log = logging.getLogger("dispatch.wal")

#: seconds between two checkpoints: at the paper's size an epoch writes ~10 pages, so the WAL stays far below 1,000
INTERVAL_S = 0.5


class WalCheckpointer:
    """A daemon thread checkpointing a SQLite file database's WAL every ``interval_s`` seconds until :meth:`stop`."""

    def __init__(self, engine: Engine, interval_s: float = INTERVAL_S) -> None:
        self.engine = engine
        self.interval_s = interval_s
        self.runs = 0
        #: the last checkpoint's (busy, frames in the WAL, frames checkpointed); None before the first
        self.last: tuple[int, int, int] | None = None
        self._stop = threading.Event()
        self._thread = threading.Thread(target=self._run, name="dispatch-wal-checkpoint", daemon=True)

    def start(self) -> WalCheckpointer:
        self._thread.start()
        return self

    def checkpoint(self) -> tuple[int, int, int]:
        """One passive checkpoint now: (busy, frames in the WAL, frames checkpointed), as SQLite reports them."""
        with self.engine.connect() as conn:
            row = conn.exec_driver_sql("PRAGMA wal_checkpoint(PASSIVE)").one()
        result = (int(row[0]), int(row[1]), int(row[2]))
        self.runs += 1
        self.last = result
        return result

    def _run(self) -> None:
        while not self._stop.wait(self.interval_s):
            try:
                self.checkpoint()
            except SQLAlchemyError as exc:  # a locked or unreachable file: the next round tries again
                log.debug("WAL checkpoint skipped: %s", exc)

    def stop(self) -> None:
        """End the thread (after the checkpoint in progress, if any)."""
        self._stop.set()
        if self._thread.is_alive():
            self._thread.join(timeout=10)

    @property
    def alive(self) -> bool:
        return self._thread.is_alive()


def start_checkpointer(engine: Engine, interval_s: float = INTERVAL_S) -> WalCheckpointer | None:
    """A running :class:`WalCheckpointer` for a SQLite file database in WAL mode; None for any other database."""
    if engine.dialect.name != "sqlite" or sqlite_file_path(engine.url) is None:
        return None
    return WalCheckpointer(engine, interval_s).start()
