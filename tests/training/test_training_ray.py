"""`sim_client train --ray`: Ray workers simulate the days, the driver learns; deterministic for a seed and --jobs."""

from __future__ import annotations

import json
from pathlib import Path

import pytest
import torch
from typer.testing import CliRunner

from sim_client.cli import app

runner = CliRunner()

TINY = 'preset = "baseline"\nname = "tiny"\nhumans = 1\nagvs = 1\nhorizon_minutes = 60.0\n'
CONFIG = "learn_start = 4\nbatch_experiences = 4\ntarget_sync = 8\n"


def _files(tmp_path: Path) -> tuple[Path, Path]:
    sc, cfg = tmp_path / "tiny.toml", tmp_path / "train.toml"
    sc.write_text(TINY)
    cfg.write_text(CONFIG)
    return sc, cfg


def _train(sc: Path, cfg: Path, out: Path, *extra: str) -> None:
    res = runner.invoke(
        app,
        [
            "train",
            "--scenario",
            str(sc),
            "--config",
            str(cfg),
            "--days",
            "3",
            "--eval-every",
            "3",
            "--eval-days",
            "1",
            "--out",
            str(out),
            "--no-db",
            *extra,
        ],
    )
    assert res.exit_code == 0, res.output


def test_train_on_a_local_ray_runtime_learns_and_is_deterministic(tmp_path: Path) -> None:
    """Two `train --ray --jobs 2` runs with the same seeds on a local Ray runtime write the same weights, learnt from
    collected days."""
    ray = pytest.importorskip("ray")
    sc, cfg = _files(tmp_path)
    ray.init(address="local", num_cpus=2, include_dashboard=False, logging_level="WARNING", log_to_driver=False)
    try:
        _train(sc, cfg, tmp_path / "a" / "m", "--ray", "--jobs", "2")
        _train(sc, cfg, tmp_path / "b" / "m", "--ray", "--jobs", "2")
        assert ray.is_initialized()  # a runtime the command did not start is left running
    finally:
        ray.shutdown()
    meta = json.loads((tmp_path / "a" / "m.json").read_text())
    assert meta["ray"] == {"collectors": 2, "address": "local"}
    assert meta["training_days"] == 3 and meta["updates"] > 0  # the driver took gradient steps on the collected days
    assert len(meta["eval_history"]) == 1 and meta["myopic_eval_filled"]  # the evaluation ran on the workers
    a = torch.load(tmp_path / "a" / "m.pt", map_location="cpu", weights_only=False)
    b = torch.load(tmp_path / "b" / "m.pt", map_location="cpu", weights_only=False)
    sa, sb = a["state_dict"], b["state_dict"]
    assert sa.keys() == sb.keys() and all(torch.equal(sa[k], sb[k]) for k in sa)
    assert (tmp_path / "a" / "m.ckpt.ray.pt").exists()  # the in-flight days' weights, for --resume


@pytest.mark.parametrize(
    ("extra", "message"),
    [
        (["--jobs", "2"], "--jobs needs --ray"),
        (["--ray-address", "auto"], "--ray-address needs --ray"),
        (["--ray", "--ray-address", "127.0.0.1:1"], "cannot reach Ray at 127.0.0.1:1"),
    ],
)
def test_train_ray_options_misused_or_unreachable_are_one_line_errors(
    tmp_path: Path, extra: list[str], message: str
) -> None:
    """A Ray option without --ray, or an unreachable cluster, is a one-line error with exit code 2 and writes
    nothing."""
    sc, cfg = _files(tmp_path)
    out = tmp_path / "out" / "m"
    res = runner.invoke(
        app, ["train", "--scenario", str(sc), "--config", str(cfg), "--days", "1", "--out", str(out), "--no-db", *extra]
    )
    assert res.exit_code == 2, res.output
    assert message in res.output and "Traceback" not in res.output
    assert not out.parent.exists()
