"""Start the service in a subprocess on a free loopback port and wait until it is ready (tests and benchmarks).

``ServerProcess`` runs ``uvicorn app.main:app`` (or another command that serves the app) in the environment
the caller gives (its ``DISPATCH_*`` variables are the server's settings), writes the server's stdout and
stderr to a log file, waits until ``/readyz`` answers 200 and stops the process with SIGTERM (SIGKILL after
a grace period). When the server exits or does not become ready in time, ``LaunchError`` says so with the
tail of its log.
"""

from __future__ import annotations

import os
import socket
import subprocess
import sys
import tempfile
import time
from collections.abc import Mapping, Sequence
from pathlib import Path
from types import TracebackType
from typing import IO, Self

import httpx

HOST = "127.0.0.1"
READY_TIMEOUT_S = 120.0  # a loaded machine imports torch and migrates the database slowly
STOP_GRACE_S = 10.0
TAIL_CHARS = 2000


class LaunchError(RuntimeError):
    """The server exited before it was ready, or did not become ready in time."""


def free_port(host: str = HOST) -> int:
    """A TCP port on ``host`` that was free a moment ago."""
    with socket.socket() as s:
        s.bind((host, 0))
        return int(s.getsockname()[1])


def uvicorn_argv(port: int, host: str = HOST, log_level: str = "warning") -> list[str]:
    """The command that serves ``app.main:app`` with uvicorn on ``host:port``."""
    return [
        sys.executable,
        "-m",
        "uvicorn",
        "app.main:app",
        "--host",
        host,
        "--port",
        str(port),
        "--log-level",
        log_level,
    ]


def _tail(log: Path | None) -> str:
    if log is None or not log.exists():
        return ""
    return log.read_text(errors="replace")[-TAIL_CHARS:]


def wait_ready(
    url: str, proc: subprocess.Popen[bytes], timeout: float = READY_TIMEOUT_S, log: Path | None = None
) -> None:
    """Wait until ``url/readyz`` answers 200; ``LaunchError`` (with the tail of ``log``) when ``proc`` exits
    first or ``timeout`` seconds pass."""
    deadline = time.monotonic() + timeout
    while time.monotonic() < deadline:
        if proc.poll() is not None:
            raise LaunchError(f"the server at {url} exited with code {proc.returncode}: {_tail(log)}")
        try:
            if httpx.get(f"{url}/readyz", timeout=1.0).status_code == 200:
                return
        except httpx.HTTPError:
            pass
        time.sleep(0.1)
    raise LaunchError(f"the server did not become ready at {url} in {timeout:.0f} s: {_tail(log)}")


class ServerProcess:
    """One server process on ``127.0.0.1:port``: ``start()`` launches it and waits for ``/readyz``; ``stop()`` ends it.

    ``env`` is the server's whole environment (``None``: this process's). Callers add ``DISPATCH_*`` variables
    to a copy of ``os.environ``: in the package only app/settings.py reads the environment. ``argv`` replaces
    the uvicorn command (it must serve on ``port``). ``log`` is where stdout and stderr go (a temporary file,
    removed on ``stop()``, when none is named).
    """

    def __init__(
        self,
        env: Mapping[str, str] | None = None,
        *,
        port: int | None = None,
        cwd: Path | str | None = None,
        log: Path | None = None,
        argv: Sequence[str] | None = None,
    ) -> None:
        self.port = port or free_port()
        self.env: dict[str, str] | None = dict(env) if env is not None else None
        self.cwd = cwd
        self.argv = list(argv) if argv is not None else uvicorn_argv(self.port)
        self.log = log
        self._own_log = log is None
        self._out: IO[bytes] | None = None
        self.proc: subprocess.Popen[bytes] | None = None

    @property
    def url(self) -> str:
        return f"http://{HOST}:{self.port}"

    def launch(self) -> Self:
        """Start the process without waiting (several servers start side by side)."""
        if self.log is None:
            fd, name = tempfile.mkstemp(prefix="dispatch-server-", suffix=".log")
            os.close(fd)
            self.log = Path(name)
        self._out = open(self.log, "wb")  # noqa: SIM115 (closed in stop())
        self.proc = subprocess.Popen(self.argv, cwd=self.cwd, env=self.env, stdout=self._out, stderr=subprocess.STDOUT)
        return self

    def wait_ready(self, timeout: float = READY_TIMEOUT_S) -> Self:
        """Wait until ``/readyz`` answers 200 (see :func:`wait_ready`)."""
        assert self.proc is not None, "launch() first"
        try:
            wait_ready(self.url, self.proc, timeout, self.log)
        except LaunchError:
            self.stop(remove_log=False)
            raise
        return self

    def start(self, timeout: float = READY_TIMEOUT_S) -> Self:
        """Launch and wait until ready."""
        return self.launch().wait_ready(timeout)

    def log_text(self) -> str:
        """Everything the server printed so far."""
        return self.log.read_text(errors="replace") if self.log is not None and self.log.exists() else ""

    def kill(self) -> None:
        """SIGKILL: no shutdown handler runs, an open transaction is cut off."""
        if self.proc is not None and self.proc.poll() is None:
            self.proc.kill()
            self.proc.wait(timeout=STOP_GRACE_S)

    def terminate(self) -> None:
        """SIGTERM without waiting (``stop()`` then waits)."""
        if self.proc is not None and self.proc.poll() is None:
            self.proc.terminate()

    def stop(self, remove_log: bool = True) -> None:
        """SIGTERM, then SIGKILL after ``STOP_GRACE_S``; closes the log (and removes it when it is temporary)."""
        if self.proc is not None and self.proc.poll() is None:
            self.proc.terminate()
            try:
                self.proc.wait(timeout=STOP_GRACE_S)
            except subprocess.TimeoutExpired:
                self.proc.kill()
                self.proc.wait()
        if self._out is not None:
            self._out.close()
            self._out = None
        if remove_log and self._own_log and self.log is not None:
            self.log.unlink(missing_ok=True)
            self.log = None

    def __enter__(self) -> Self:
        return self.start() if self.proc is None else self

    def __exit__(self, *exc: type[BaseException] | BaseException | TracebackType | None) -> None:
        self.stop()
