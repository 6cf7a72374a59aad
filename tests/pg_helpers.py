"""A throw-away PostgreSQL server for the tests: the distribution's binaries, a data folder in /tmp, TCP on loopback.

``PgServer.start()`` runs ``initdb`` + ``pg_ctl start`` (as the ``postgres`` user when the tests run
as root: PostgreSQL refuses to run as root), trust authentication on 127.0.0.1 only, a free port;
``url(name)`` creates a fresh database and returns its ``postgresql+psycopg://`` URL; ``stop()``
shuts the server down and removes its folder. ``find_bindir()`` says where the binaries are, or
why there are none (the tests skip with that reason).
"""

from __future__ import annotations

import glob
import os
import pwd
import shutil
import signal
import socket
import subprocess
import tempfile
import time
from pathlib import Path

PG_BIN_ENV = "DISPATCH_TEST_PG_BIN"  # read by the tests only: a folder holding initdb and pg_ctl


def find_bindir() -> tuple[Path | None, str]:
    """The folder with ``initdb`` and ``pg_ctl`` (``$DISPATCH_TEST_PG_BIN``, PATH, /usr/lib/postgresql/*/bin), or a
    reason."""
    candidates: list[Path] = []
    if os.environ.get(PG_BIN_ENV):
        candidates.append(Path(os.environ[PG_BIN_ENV]))
    on_path = shutil.which("initdb")
    if on_path:
        candidates.append(Path(on_path).resolve().parent)
    candidates += [Path(p) for p in sorted(glob.glob("/usr/lib/postgresql/*/bin"), reverse=True)]
    for d in candidates:
        if (d / "initdb").is_file() and (d / "pg_ctl").is_file():
            return d, ""
    return None, "no PostgreSQL server binaries (initdb, pg_ctl) found: install the distribution's postgresql package"


def _alive(pid: int) -> bool:
    """Whether the process runs (a zombie waiting for its parent to reap it counts as gone)."""
    try:
        os.kill(pid, 0)
    except ProcessLookupError:
        return False
    try:
        state = Path(f"/proc/{pid}/stat").read_text().rsplit(")", 1)[1].split()[0]
    except (OSError, IndexError):
        return True
    return state not in ("Z", "X")


def _free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return int(s.getsockname()[1])


class PgServer:
    """One PostgreSQL cluster for a test session."""

    def __init__(self, bindir: Path) -> None:
        self.bindir = bindir
        self.port = _free_port()
        self.root = Path(tempfile.mkdtemp(prefix="dispatch-pg-"))
        self.data = self.root / "data"
        self.log = self.root / "server.log"
        self._user: str | None = None
        self._count = 0

    def _run(self, *args: str, timeout: float = 60.0) -> subprocess.CompletedProcess[str]:
        cmd = [str(a) for a in args]
        if self._user is not None:
            cmd = ["runuser", "-u", self._user, "--", *cmd]
        return subprocess.run(cmd, capture_output=True, text=True, timeout=timeout, check=False)

    def start(self) -> PgServer:
        """initdb + start; raises RuntimeError with the server's own words when it cannot start."""
        if os.geteuid() == 0:
            try:
                pw = pwd.getpwnam("postgres")
            except KeyError:
                raise RuntimeError("running as root and there is no 'postgres' user to run the server as") from None
            if shutil.which("runuser") is None:
                raise RuntimeError("running as root and runuser is missing")
            self._user = "postgres"
            os.chown(self.root, pw.pw_uid, pw.pw_gid)
        r = self._run(
            self.bindir / "initdb", "-D", str(self.data), "-U", "postgres", "--auth=trust", "-E", "UTF8", "--no-sync"
        )
        if r.returncode != 0:
            raise RuntimeError(f"initdb failed: {(r.stderr or r.stdout).strip().splitlines()[-1:]}")
        opts = f"-c listen_addresses=127.0.0.1 -p {self.port} -c unix_socket_directories={self.root}"
        opts += " -c fsync=off -c max_connections=200"
        # a throw-away cluster: no durability, little WAL (each test creates a database)
        opts += " -c synchronous_commit=off -c full_page_writes=off -c wal_level=minimal -c max_wal_senders=0"
        r = self._run(
            self.bindir / "pg_ctl", "-D", str(self.data), "-l", str(self.log), "-o", opts, "-w", "-t", "60", "start"
        )
        if r.returncode != 0:
            tail = self.log.read_text().strip().splitlines()[-3:] if self.log.exists() else []
            raise RuntimeError(f"pg_ctl start failed: {r.stderr.strip() or r.stdout.strip()} {tail}")
        deadline = time.monotonic() + 30
        while time.monotonic() < deadline:
            try:
                with socket.create_connection(("127.0.0.1", self.port), timeout=1):
                    return self
            except OSError:
                time.sleep(0.1)
        raise RuntimeError("PostgreSQL did not open its port")

    def admin_url(self, database: str = "postgres") -> str:
        return f"postgresql+psycopg://postgres@127.0.0.1:{self.port}/{database}"

    def url(self, prefix: str = "t") -> str:
        """A new, empty database on this server; its SQLAlchemy URL."""
        import psycopg

        self._count += 1
        name = f"{prefix}_{os.getpid()}_{self._count}"
        with psycopg.connect(f"host=127.0.0.1 port={self.port} user=postgres dbname=postgres", autocommit=True) as conn:
            conn.execute(f'CREATE DATABASE "{name}" STRATEGY FILE_COPY')
        return self.admin_url(name)

    def stop(self) -> None:
        """Immediate shutdown (SIGQUIT to the postmaster: nothing is kept); the folder is removed in the
        background (hundreds of MB of test databases: seconds of I/O nobody needs to wait for)."""
        pidfile = self.data / "postmaster.pid"
        try:
            pid = int(pidfile.read_text().split()[0])
        except (OSError, ValueError, IndexError):
            pid = None
        if pid is not None:
            try:
                os.kill(pid, signal.SIGQUIT)
                deadline = time.monotonic() + 30
                while time.monotonic() < deadline and _alive(pid):
                    time.sleep(0.05)
            except ProcessLookupError:
                pass
        if shutil.which("rm"):
            subprocess.Popen(
                ["rm", "-rf", str(self.root)],
                start_new_session=True,
                stdout=subprocess.DEVNULL,
                stderr=subprocess.DEVNULL,
            )
        else:
            shutil.rmtree(self.root, ignore_errors=True)
