"""Helpers of the operations tests: settings, a warehouse, uvicorn replicas on a given database URL."""

from __future__ import annotations

import os
import signal
import subprocess
import sys
import time
from pathlib import Path
from typing import Any

import httpx
from api_helpers import ROOT, fleet, free_port

from app.domain.params import BASELINE
from app.settings import Settings
from sim_client.arrivals import OrderGenerator

API_KEY = "ops-test-key"


def warehouse_body(wid: str = "w1", policy: str = "greedy", humans: int = 2, agvs: int = 2) -> dict[str, Any]:
    return {"id": wid, "layout": "grid-10x10", "fleet": fleet(humans, agvs), "policy": {"name": policy}}


def settings(url: str, **kw: Any) -> Settings:
    return Settings(database_url=url, api_key=API_KEY, log_level="warning", **kw)


class Replica:
    """``uvicorn app.main:app`` in a subprocess on 127.0.0.1, on the database ``url``."""

    def __init__(self, url: str, log: Path | None = None, **env: str) -> None:
        self.port = free_port()
        self.log = log
        self.env = {**os.environ, "DISPATCH_DATABASE_URL": url, "DISPATCH_API_KEY": API_KEY, "DISPATCH_LOG_LEVEL": "warning", **env}
        self.proc: subprocess.Popen[bytes] | None = None
        self._out: Any = None

    @property
    def url(self) -> str:
        return f"http://127.0.0.1:{self.port}"

    def start(self, timeout: float = 90.0) -> Replica:
        return self.launch().wait_ready(timeout)

    def launch(self) -> Replica:
        """Start the process without waiting (several replicas start side by side)."""
        self._out = open(self.log, "wb") if self.log is not None else subprocess.DEVNULL  # noqa: SIM115
        self.proc = subprocess.Popen(
            [sys.executable, "-m", "uvicorn", "app.main:app", "--host", "127.0.0.1", "--port", str(self.port), "--log-level", "warning"],
            cwd=ROOT,
            env=self.env,
            stdout=subprocess.DEVNULL,
            stderr=self._out,
        )
        return self

    def wait_ready(self, timeout: float = 90.0) -> Replica:
        """Wait until /readyz answers 200; RuntimeError (with the log's tail) if the process exits first."""
        assert self.proc is not None
        deadline = time.monotonic() + timeout
        while time.monotonic() < deadline:
            if self.proc.poll() is not None:
                raise RuntimeError(f"uvicorn exited with {self.proc.returncode}" + (f": {self.log.read_text()[-2000:]}" if self.log else ""))
            try:
                if httpx.get(f"{self.url}/readyz", timeout=1.0).status_code == 200:
                    return self
            except httpx.HTTPError:
                pass
            time.sleep(0.1)
        raise RuntimeError("uvicorn did not become ready")

    def client(self) -> httpx.Client:
        return httpx.Client(base_url=self.url, headers={"X-API-Key": API_KEY}, timeout=60.0)

    def kill(self) -> None:
        """SIGKILL: no shutdown handler runs, an open transaction is cut off."""
        if self.proc is not None and self.proc.poll() is None:
            self.proc.send_signal(signal.SIGKILL)
            self.proc.wait(timeout=10)

    def terminate(self) -> None:
        """SIGTERM without waiting (``stop`` then waits)."""
        if self.proc is not None and self.proc.poll() is None:
            self.proc.terminate()

    def stop(self) -> None:
        if self.proc is not None and self.proc.poll() is None:
            self.proc.terminate()
            try:
                self.proc.wait(timeout=10)
            except subprocess.TimeoutExpired:
                self.proc.kill()
                self.proc.wait()
        if self._out not in (None, subprocess.DEVNULL):
            self._out.close()


def epoch_bodies(n: int, seed: int) -> list[dict[str, Any]]:
    """The first ``n`` epochs of a simulated baseline day (orders only: workers follow their plans)."""
    day = OrderGenerator(BASELINE, seed).day(0)[:n]
    return [
        {
            "epoch": e,
            "time": e * BASELINE.epoch_minutes,
            "orders": [{"id": o.id, "node": o.node, "arrival": o.arrival, "deadline": o.deadline, "human_only": o.human_only} for o in batch],
        }
        for e, batch in enumerate(day)
    ]
