"""Helpers of the service tests (their own module, so no test imports a conftest by name)."""

from __future__ import annotations

import contextlib
import os
import subprocess
import sys
import time
from collections.abc import Iterator
from pathlib import Path
from typing import Any

import httpx
from api_helpers import ROOT, fleet, free_port

from app.settings import Settings

API_KEY = "test-key"


def warehouse_body(wid: str = "w1", policy: str = "myopic-ilp", **extra: Any) -> dict[str, Any]:
    return {"id": wid, "layout": "grid-10x10", "fleet": fleet(), "policy": {"name": policy}, **extra}


def make_settings(tmp_path: Path, database_url: str | None = None, **kw: Any) -> Settings:
    """Settings of a test app: a SQLite file in ``tmp_path`` unless ``database_url`` names another database."""
    url = database_url or f"sqlite:///{tmp_path / 'dispatch.db'}"
    return Settings(database_url=url, api_key=API_KEY, log_level="warning", **kw)


def wait_ready(url: str, proc: subprocess.Popen[bytes], timeout: float = 120.0) -> None:
    """Wait until ``url/readyz`` answers 200; RuntimeError if ``proc`` exits first or ``timeout`` s pass
    (generous: a loaded machine imports torch and migrates the database slowly)."""
    deadline = time.monotonic() + timeout
    while time.monotonic() < deadline:
        if proc.poll() is not None:
            err = proc.stderr.read().decode() if proc.stderr else ""
            raise RuntimeError(f"uvicorn exited with code {proc.returncode}: {err}")
        try:
            if httpx.get(f"{url}/readyz", timeout=1.0).status_code == 200:
                return
        except httpx.HTTPError:
            pass
        time.sleep(0.1)
    raise RuntimeError(f"uvicorn did not become ready at {url} in {timeout:.0f} s")


class Server:
    """``uvicorn app.main:app`` in a subprocess on 127.0.0.1 (settings through DISPATCH_* variables)."""

    def __init__(self, db: Path | str, port: int | None = None, **env: str) -> None:
        self.db = db  # a SQLite file, or a database URL (PostgreSQL)
        self.port = port or free_port()
        self.env = {
            **os.environ,
            "DISPATCH_DATABASE_URL": db if isinstance(db, str) else f"sqlite:///{db}",
            "DISPATCH_API_KEY": API_KEY,
            "DISPATCH_LOG_LEVEL": "warning",
            **env,
        }
        self.proc: subprocess.Popen[bytes] | None = None

    @property
    def url(self) -> str:
        return f"http://127.0.0.1:{self.port}"

    def start(self, timeout: float = 120.0) -> Server:
        self.proc = subprocess.Popen(
            [sys.executable, "-m", "uvicorn", "app.main:app", "--host", "127.0.0.1", "--port", str(self.port), "--log-level", "warning"],
            cwd=ROOT,
            env=self.env,
            stdout=subprocess.DEVNULL,
            stderr=subprocess.PIPE,
        )
        wait_ready(self.url, self.proc, timeout)
        return self

    def kill(self) -> None:
        """SIGKILL: no shutdown handlers run."""
        if self.proc is not None and self.proc.poll() is None:
            self.proc.kill()
            self.proc.wait(timeout=10)

    def stop(self) -> None:
        if self.proc is not None and self.proc.poll() is None:
            self.proc.terminate()
            try:
                self.proc.wait(timeout=10)
            except subprocess.TimeoutExpired:
                self.proc.kill()
                self.proc.wait()
        if self.proc is not None and self.proc.stderr is not None:
            self.proc.stderr.close()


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
