"""Fixtures shared by every test folder: a PostgreSQL server started by the tests themselves."""

from __future__ import annotations

from collections.abc import Iterator

import pytest
from pg_helpers import PgServer, find_bindir


@pytest.fixture(scope="session")
def pg_server() -> Iterator[PgServer]:
    """One PostgreSQL server for the session (the distribution's binaries); skips, saying why, when none can start."""
    bindir, reason = find_bindir()
    if bindir is None:
        pytest.skip(reason)
    try:
        import psycopg  # noqa: F401
    except ImportError:
        pytest.skip("the psycopg driver is not installed (pip install 'psycopg[binary]')")
    server = PgServer(bindir)
    try:
        server.start()
    except (RuntimeError, OSError) as exc:
        server.stop()
        pytest.skip(f"PostgreSQL could not be started: {exc}")
    try:
        yield server
    finally:
        from app.db.session import dispose_engines

        dispose_engines()
        server.stop()
