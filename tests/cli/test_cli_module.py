"""`python -m sim_client` and `python -m sim_client.cli` run the same commands as the console script."""

from __future__ import annotations

import subprocess
import sys
from pathlib import Path

import pytest


def test_python_dash_m_runs_the_commands() -> None:
    """`-m sim_client --help` lists the commands (replay among them) and exits 0; `-m sim_client.cli` with an
    unknown command exits 2, so neither form is a silent no-op."""
    ok = subprocess.run([sys.executable, "-m", "sim_client", "--help"], capture_output=True, text=True, timeout=60)
    assert ok.returncode == 0 and "replay" in ok.stdout
    bad = subprocess.run(
        [sys.executable, "-m", "sim_client.cli", "no-such-command"], capture_output=True, text=True, timeout=60
    )
    assert bad.returncode == 2 and "no-such-command" in bad.stderr


def test_train_writes_by_default_where_the_service_looks(monkeypatch: pytest.MonkeyPatch, tmp_path: Path) -> None:
    """`train`'s default model folder is the project's models/ (found from the package) if it exists, else ./models."""
    import sim_client.train_cli as train_cli
    from app.settings import shipped_models_dir

    assert train_cli.default_models_dir() == shipped_models_dir()
    monkeypatch.setattr(train_cli, "shipped_models_dir", lambda: tmp_path / "absent")
    assert str(train_cli.default_models_dir()) == "models"
