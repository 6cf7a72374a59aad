"""Helpers of the service tests (their own module, so no test imports a conftest by name)."""

from __future__ import annotations

import contextlib
import os
from collections.abc import Iterator
from pathlib import Path
from typing import Any

import httpx
from api_helpers import ROOT, fleet, free_port

from app.launch import ServerProcess, wait_ready
from app.settings import Settings

API_KEY = "test-key"

__all__ = [
    "API_KEY",
    "ROOT",
    "Server",
    "free_port",
    "make_settings",
    "thread_mode_client",
    "wait_ready",
    "warehouse_body",
]


def warehouse_body(wid: str = "w1", policy: str = "myopic-ilp", **extra: Any) -> dict[str, Any]:
    return {"id": wid, "layout": "grid-10x10", "fleet": fleet(), "policy": {"name": policy}, **extra}


def make_settings(tmp_path: Path, database_url: str | None = None, **kw: Any) -> Settings:
    """Settings of a test app: a SQLite file in ``tmp_path`` unless ``database_url`` names another database."""
    url = database_url or f"sqlite:///{tmp_path / 'dispatch.db'}"
    return Settings(database_url=url, api_key=API_KEY, log_level="warning", **kw)


class Server(ServerProcess):
    """``uvicorn app.main:app`` in a subprocess on 127.0.0.1 (settings through DISPATCH_* variables)."""

    def __init__(self, db: Path | str, port: int | None = None, **env: str) -> None:
        self.db = db  # a SQLite file, or a database URL (PostgreSQL)
        url = db if isinstance(db, str) else f"sqlite:///{db}"
        base = {"DISPATCH_DATABASE_URL": url, "DISPATCH_API_KEY": API_KEY, "DISPATCH_LOG_LEVEL": "warning"}
        super().__init__({**os.environ, **base, **env}, port=port, cwd=ROOT)


@contextlib.contextmanager
def thread_mode_client(db: Path) -> Iterator[httpx.Client]:
    """A uvicorn server on ``db`` deciding in threads (files that check answers, not the decision processes: it
    starts in a third of the time), and an httpx client with the key, for a module's tests."""
    srv = Server(db, DISPATCH_DECISION_MODE="thread").start()
    try:
        with httpx.Client(base_url=srv.url, headers={"X-API-Key": API_KEY}, timeout=120) as c:
            yield c
    finally:
        srv.stop()
