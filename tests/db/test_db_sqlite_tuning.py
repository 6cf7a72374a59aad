"""The SQLite file's pragmas: durable commits for a named database, no disk waits for the embedded service's scratch
file."""

from __future__ import annotations

import shutil
from pathlib import Path

from sqlalchemy import text

from app.db.session import make_engine, session_factory
from app.main import tune_sqlite
from sim_client.transports import embedded_client

NORMAL, OFF = 1, 0  # what PRAGMA synchronous answers


def _pragmas(sessions) -> tuple[str, int]:  # type: ignore[no-untyped-def]
    with sessions() as s:
        return s.execute(text("PRAGMA journal_mode")).scalar(), s.execute(text("PRAGMA synchronous")).scalar()


def test_tune_sqlite_is_durable_unless_the_file_is_scratch(tmp_path: Path) -> None:
    """``tune_sqlite`` gives WAL + synchronous=NORMAL, and WAL + synchronous=OFF once told the file is scratch."""
    engine = make_engine(f"sqlite:///{tmp_path / 'x.db'}")
    tune_sqlite(engine)
    assert _pragmas(session_factory(engine)) == ("wal", NORMAL)
    tune_sqlite(engine, scratch=True)
    assert _pragmas(session_factory(engine)) == ("wal", OFF)
    tune_sqlite(engine)
    assert _pragmas(session_factory(engine)) == ("wal", NORMAL)


def test_embedded_service_syncs_only_a_database_it_was_given(tmp_path: Path) -> None:
    """The embedded service's own temporary database commits without syncing; a named database stays durable."""
    client, tmp = embedded_client()
    try:
        assert tmp is not None and _pragmas(client.app.state.service.sessions) == ("wal", OFF)
    finally:
        client.close()
        shutil.rmtree(tmp, ignore_errors=True)
    client, tmp = embedded_client(database_url=f"sqlite:///{tmp_path / 'named.db'}")
    try:
        assert tmp is None and _pragmas(client.app.state.service.sessions) == ("wal", NORMAL)
    finally:
        client.close()
