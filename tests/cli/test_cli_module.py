"""`python -m sim_client` and `python -m sim_client.cli` run the same commands as the console script."""

from __future__ import annotations

import subprocess
import sys

import pytest


@pytest.mark.parametrize("module", ["sim_client", "sim_client.cli"])
def test_python_dash_m_runs_the_commands(module: str) -> None:
    """Both module forms print the command list (with replay) and exit 0, and an unknown command exits 2."""
    ok = subprocess.run([sys.executable, "-m", module, "--help"], capture_output=True, text=True, timeout=60)
    assert ok.returncode == 0 and "replay" in ok.stdout
    bad = subprocess.run([sys.executable, "-m", module, "no-such-command"], capture_output=True, text=True, timeout=60)
    assert bad.returncode == 2
