"""Fixtures of the service tests: the real app on a SQLite file in tmp_path and on a PostgreSQL database
(``db_url`` is parametrized over both backends), an AsyncClient, a uvicorn subprocess."""

from __future__ import annotations

from collections.abc import AsyncIterator, Iterator
from pathlib import Path

import httpx
import pytest
from fastapi import FastAPI
from service_helpers import API_KEY, Server, make_settings

from app.main import create_app
from app.settings import Settings


@pytest.fixture
def settings(tmp_path: Path, db_url: str) -> Settings:
    return make_settings(tmp_path, database_url=db_url)


@pytest.fixture
async def app(settings: Settings) -> AsyncIterator[FastAPI]:
    application = create_app(settings)
    async with application.router.lifespan_context(application):
        yield application


@pytest.fixture
async def client(app: FastAPI) -> AsyncIterator[httpx.AsyncClient]:
    async with httpx.AsyncClient(transport=httpx.ASGITransport(app=app), base_url="http://test", headers={"X-API-Key": API_KEY}) as c:
        yield c


@pytest.fixture
def server(db_url: str) -> Iterator[Server]:
    srv = Server(Path(db_url.removeprefix("sqlite:///")) if db_url.startswith("sqlite") else db_url).start()
    try:
        yield srv
    finally:
        srv.stop()
