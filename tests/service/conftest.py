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


@pytest.fixture
def server(db_url: str) -> Iterator[Server]:
    """``uvicorn app.main:app`` in a subprocess on the test's database, stopped afterwards."""
    srv = Server(Path(db_url.removeprefix("sqlite:///")) if db_url.startswith("sqlite") else db_url).start()
    try:
        yield srv
    finally:
        srv.stop()
