"""The shared launcher (app/launch.py): a server that cannot start is a LaunchError carrying its own words."""

from __future__ import annotations

import os
import sys
from pathlib import Path

import pytest
from api_helpers import ROOT

from app.launch import LaunchError, ServerProcess
from app.stats import percentile


def test_a_server_that_exits_before_ready_raises_with_its_output(tmp_path: Path) -> None:
    """Without DISPATCH_API_KEY the server exits 2; start() raises LaunchError naming the exit code and quoting its
    stderr."""
    env = {k: v for k, v in os.environ.items() if k != "DISPATCH_API_KEY"}
    env["DISPATCH_DATABASE_URL"] = f"sqlite:///{tmp_path / 'nokey.db'}"
    srv = ServerProcess(env, cwd=ROOT, log=tmp_path / "server.log")
    with pytest.raises(LaunchError, match=r"exited with code 2: .*error: DISPATCH_API_KEY"):
        srv.start(timeout=60)
    assert srv.proc is not None and srv.proc.returncode == 2
    assert "DISPATCH_API_KEY" in srv.log_text()


def test_a_server_that_never_answers_times_out_with_its_output(tmp_path: Path) -> None:
    """A process that never serves /readyz is stopped after the timeout; the error says so and quotes what it
    printed."""
    argv = [sys.executable, "-c", "import time; print('still starting', flush=True); time.sleep(60)"]
    srv = ServerProcess(argv=argv, log=tmp_path / "server.log")
    with pytest.raises(LaunchError, match=r"did not become ready .* in 2 s: still starting"):
        srv.start(timeout=2)
    assert srv.proc is not None and srv.proc.poll() is not None  # stopped, not left running


def test_percentile_is_the_nearest_rank_sample() -> None:
    """percentile() returns the sample at rank round(q * (n - 1)) of the sorted samples, and ``empty`` for none."""
    xs = [5.0, 1.0, 4.0, 2.0, 3.0]
    assert [percentile(xs, q) for q in (0.0, 0.5, 0.99, 1.0)] == [1.0, 3.0, 5.0, 5.0]
    assert percentile(range(100), 0.99) == 98  # round(0.99 * 99) = 98: no interpolation
    assert percentile([], 0.5, empty=0.0) == 0.0
    assert percentile([], 0.5) != percentile([], 0.5)  # NaN by default
