"""Train -> replay as a user runs it: a model written outside models/ replays with every transport."""

from __future__ import annotations

import json
import os
from pathlib import Path

import pytest
from typer.testing import CliRunner

from app.launch import ServerProcess
from sim_client.cli import app

runner = CliRunner()
ROOT = Path(__file__).resolve().parents[2]


@pytest.fixture(scope="module")
def trained(tmp_path_factory: pytest.TempPathFactory) -> tuple[Path, Path]:
    """A one-hour scenario on the docs' own layout file and a model `sim_client train` wrote for it outside models/."""
    d = tmp_path_factory.mktemp("user")
    sc = d / "tiny.toml"
    layout = ROOT / "docs" / "examples" / "my-warehouse-layout.json"
    sc.write_text(
        f'preset = "baseline"\nname = "tiny"\nlayout = "{layout}"\nhumans = 2\nagvs = 1\nhorizon_minutes = 90.0\n'
    )
    res = runner.invoke(
        app,
        [
            "train",
            "--scenario",
            str(sc),
            "--days",
            "1",
            "--eval-days",
            "1",
            "--out",
            str(d / "out" / "tiny-model"),
            "--no-db",
        ],
    )
    assert res.exit_code == 0, res.output
    return sc, d / "out" / "tiny-model.pt"


def _replay(sc: Path, model: Path, *extra: str) -> dict:
    res = runner.invoke(
        app,
        [
            "replay",
            "--scenario",
            str(sc),
            "--policy",
            "neuradp",
            "--days",
            "1",
            "--model",
            str(model),
            "--no-db",
            "--format",
            "json",
            *extra,
        ],
    )
    assert res.exit_code == 0, res.output
    payload = json.loads(res.stdout[res.stdout.index("{") :])
    assert payload["status"] == "finished"
    return payload["policies"]["neuradp"]


def test_replay_embedded_and_direct_use_a_model_path_outside_models(trained: tuple[Path, Path]) -> None:
    """`replay --model PATH` works with the default embedded transport (the layout sent inline) and direct, with
    identical days."""
    sc, model = trained
    embedded = _replay(sc, model)
    direct = _replay(sc, model, "--transport", "direct")
    assert embedded["days"] == 1 and embedded["filled_mean"] > 0
    assert embedded["filled_mean"] == direct["filled_mean"]


def test_replay_http_uses_the_model_from_the_servers_model_folder(
    trained: tuple[Path, Path], tmp_path: Path, monkeypatch: pytest.MonkeyPatch
) -> None:
    """Over HTTP `--model PATH` names the file in the server's model folder, and the day equals the direct one."""
    sc, model = trained
    env = {
        **os.environ,
        "DISPATCH_DATABASE_URL": f"sqlite:///{tmp_path / 's.db'}",
        "DISPATCH_API_KEY": "k",
        "DISPATCH_LOG_LEVEL": "warning",
        "DISPATCH_MODEL_PATH": str(model.parent),
    }
    with ServerProcess(env, cwd=ROOT) as srv:
        monkeypatch.setenv("DISPATCH_API_KEY", "k")  # restored afterwards, whatever it was
        over_http = _replay(sc, model, "--url", srv.url)
    assert over_http["filled_mean"] == _replay(sc, model, "--transport", "direct")["filled_mean"]


def test_two_replays_in_one_process_use_their_own_model_files(trained: tuple[Path, Path], tmp_path: Path) -> None:
    """Two direct replays in one process with different --model files each decide with their own model, not the first
    one loaded."""
    import shutil

    from app.domain.params import Scenario
    from sim_client.replay import dispatcher, run_replay
    from sim_client.spec import ReplaySpec

    sc_file, model = trained
    other = tmp_path / "other-model.pt"
    shutil.copy(model, other)
    shutil.copy(model.with_suffix(".json"), other.with_suffix(".json"))
    sc = Scenario.from_file(sc_file)
    paths = []
    for m in (model, other):
        spec = ReplaySpec(scenario=sc, policies=["neuradp"], days=1, policy_kwargs={"neuradp": {"model_path": str(m)}})
        assert len(list(run_replay(spec, jobs=1))) == 1
        paths.append(Path(dispatcher(spec, "neuradp").meta["path"]).resolve())  # type: ignore[attr-defined]
    assert paths == [model.resolve(), other.resolve()]
