"""Fixtures shared by every test folder: a PostgreSQL server started by the tests themselves, ``db_url`` over
both backends (tests/db overrides it with a results database of its own), and the app with an AsyncClient
(on the ``settings`` fixture of the folder that uses them), and ``tiny``, a one-hour warehouse built once."""

from __future__ import annotations

from collections.abc import AsyncIterator, Iterator
from pathlib import Path
from typing import TYPE_CHECKING

import pytest
from pg_helpers import PgServer, find_bindir

if TYPE_CHECKING:
    import httpx
    from fastapi import FastAPI

    from app.domain.warehouse import Warehouse
    from app.settings import Settings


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


@pytest.fixture(scope="session")
def tiny() -> Warehouse:
    """The baseline scenario cut to one hour with one human and one AGV (the NeurADP and training tests read it)."""
    from app.domain.params import BASELINE
    from app.domain.warehouse import Warehouse

    return Warehouse.from_scenario(BASELINE.replace(name="tiny", humans=1, agvs=1, horizon_minutes=60.0))


@pytest.fixture(params=["sqlite", "postgresql"])
def db_url(request: pytest.FixtureRequest, tmp_path: Path) -> str:
    """The test's database: a SQLite file in tmp_path, or a fresh database on the session's PostgreSQL server."""
    if request.param == "sqlite":
        return f"sqlite:///{tmp_path / 'dispatch.db'}"
    return request.getfixturevalue("pg_server").url(request.path.parent.name)


@pytest.fixture
async def app(settings: Settings) -> AsyncIterator[FastAPI]:
    """The real app on the folder's ``settings``, its start-up and shutdown run around the test."""
    from app.main import create_app

    application = create_app(settings)
    async with application.router.lifespan_context(application):
        yield application


@pytest.fixture
async def client(app: FastAPI) -> AsyncIterator[httpx.AsyncClient]:
    """An AsyncClient on ``app`` (in-process ASGI) that sends the app's API key."""
    import httpx

    transport = httpx.ASGITransport(app=app)
    headers = {"X-API-Key": app.state.settings.api_key}
    async with httpx.AsyncClient(transport=transport, base_url="http://test", headers=headers) as c:
        yield c
