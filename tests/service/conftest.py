"""Fixtures of the service tests: the real app on a SQLite file in tmp_path and on a PostgreSQL database
(``db_url`` is parametrized over both backends) and a uvicorn subprocess; ``app`` and ``client`` come from
tests/conftest.py."""

from __future__ import annotations

from collections.abc import Iterator
from pathlib import Path

import pytest
from service_helpers import Server, make_settings

from app.settings import Settings


@pytest.fixture
def settings(tmp_path: Path, db_url: str) -> Settings:
    """The service tests' settings (their API key) on the test's database."""
    return make_settings(tmp_path, database_url=db_url)


@pytest.fixture(scope="module", params=["sqlite", "postgresql"])
def server(request: pytest.FixtureRequest, tmp_path_factory: pytest.TempPathFactory) -> Iterator[Server]:
    """``uvicorn app.main:app`` in a subprocess on a SQLite file and on a PostgreSQL database, one server per
    backend shared by a module's tests (each test uses warehouse ids of its own)."""
    if request.param == "sqlite":
        db: Path | str = tmp_path_factory.mktemp("server") / "dispatch.db"
    else:
        db = request.getfixturevalue("pg_server").url(request.path.parent.name)
    srv = Server(db).start()
    try:
        yield srv
    finally:
        srv.stop()
