"""SIGTERM (``kill``, ``docker stop``) stops the long jobs as Ctrl-C does: real processes, a real SQLite results
file."""

from __future__ import annotations

import signal
import sqlite3
import subprocess
import sys
import time
from collections.abc import Callable
from pathlib import Path

import pytest

pytestmark = pytest.mark.skipif(sys.platform == "win32", reason="POSIX signals")


def _cli(*args: str) -> list[str]:
    script = Path(sys.executable).with_name("sim_client")
    if script.exists():
        return [str(script), *args]
    return [
        sys.executable,
        "-c",
        "import sys; from sim_client.cli import app; sys.argv[0] = 'sim_client'; app()",
        *args,
    ]


def _count(db: Path, sql: str) -> int:
    if not db.exists():
        return 0
    con = sqlite3.connect(db)
    try:
        return int(con.execute(sql).fetchone()[0])
    except sqlite3.OperationalError:  # the schema is not there yet
        return 0
    finally:
        con.close()


def _term_when(cmd: list[str], ready: Callable[[], bool], what: str, cwd: Path) -> tuple[int, str]:
    """Start ``cmd``, send SIGTERM once ``ready()`` holds, return its exit code and stderr."""
    proc = subprocess.Popen(cmd, cwd=cwd, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
    deadline = time.monotonic() + 180
    while not ready():
        assert proc.poll() is None, f"the job ended before {what}: {proc.communicate()[1][-2000:]}"
        assert time.monotonic() < deadline, f"no {what} within 180 s"
        time.sleep(0.05)
    proc.send_signal(signal.SIGTERM)
    _out, err = proc.communicate(timeout=120)
    return proc.returncode, err


def _term_after_first_day(cmd: list[str], db: Path, cwd: Path) -> tuple[int, str]:
    """Start ``cmd``, send SIGTERM once a day is stored, return its exit code and stderr."""
    return _term_when(cmd, lambda: _count(db, "select count(*) from day_results") >= 1, "a stored day", cwd)


def _runs(db: Path) -> list[tuple[str, str]]:
    con = sqlite3.connect(db)
    try:
        return [(str(p), str(s)) for p, s in con.execute("select policy, status from runs order by id")]
    finally:
        con.close()


def test_sigterm_stops_paper_cleanly_and_the_same_command_goes_on(tmp_path: Path) -> None:
    """A SIGTERM to `sim_client paper --jobs 2` exits 130 without a traceback, marks its runs interrupted, keeps its
    days, and the rerun simulates only the rest."""
    db = tmp_path / "paper.db"
    days = 30
    cmd = _cli(
        "paper", "--days", str(days), "--scenarios", "baseline", "--policies", "hf-20", "--no-bound", "--jobs", "2",
        "--db", f"sqlite:///{db}", "--out", str(tmp_path / "results.md"), "--figures", str(tmp_path / "figures"),
    )  # fmt: skip
    code, err = _term_after_first_day(cmd, db, tmp_path)
    assert code == 130, err[-2000:]
    assert "Traceback" not in err and "interrupted" in err
    assert _runs(db) == [("hf-20", "interrupted")]
    kept = _count(db, "select count(*) from day_results")
    assert 1 <= kept < days
    again = subprocess.run(cmd, cwd=tmp_path, capture_output=True, text=True, timeout=600)
    assert again.returncode == 0, again.stderr[-2000:]
    assert _runs(db) == [("hf-20", "interrupted"), ("hf-20", "finished")]
    assert (
        _count(db, "select count(distinct day) from day_results")
        == _count(db, "select count(*) from day_results")
        == days
    )
    assert "hf-20" in (tmp_path / "results.md").read_text()


def test_sigterm_stops_replay_cleanly(tmp_path: Path) -> None:
    """A SIGTERM to `sim_client replay --jobs 2` exits 130 without a traceback, keeps the finished days and marks the
    run interrupted."""
    db = tmp_path / "replay.db"
    cmd = _cli("replay", "--days", "30", "--policy", "hf-20", "--jobs", "2", "--db", f"sqlite:///{db}")
    code, err = _term_after_first_day(cmd, db, tmp_path)
    assert code == 130, err[-2000:]
    assert "Traceback" not in err and "interrupted" in err
    assert _runs(db) == [("hf-20", "interrupted")]
    assert 1 <= _count(db, "select count(*) from day_results") < 30


def test_sigterm_stops_training_at_a_checkpoint_and_resume_goes_on(tmp_path: Path) -> None:
    """A SIGTERM to `sim_client train` exits 130 naming --resume, marks the training run interrupted, and `--resume`
    continues from the checkpoint to the end."""
    db = tmp_path / "train.db"
    cfg = tmp_path / "train.toml"
    cfg.write_text("days = 2\neval_days = 1\neval_every = 100\nlearn_start = 100000\nhidden = 16\nemb_dim = 8\n")
    out = tmp_path / "model"
    cmd = _cli("train", "--config", str(cfg), "--db", f"sqlite:///{db}", "--out", str(out))
    ckpt = tmp_path / "model.ckpt.pt"
    code, err = _term_when(cmd, ckpt.exists, "its first checkpoint", tmp_path)
    assert code == 130, err[-2000:]
    assert "Traceback" not in err and "--resume" in err
    assert [s for _p, s in _runs(db)] == ["interrupted"]
    again = subprocess.run([*cmd, "--resume"], cwd=tmp_path, capture_output=True, text=True, timeout=600)
    assert again.returncode == 0, again.stderr[-2000:]
    assert "resuming from" in again.stderr
    assert [s for _p, s in _runs(db)] == ["interrupted", "finished"]
    assert out.with_suffix(".pt").exists()
