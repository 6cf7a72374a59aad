"""The training configuration: every field settable from TOML, flags override, bad input refused."""

from __future__ import annotations

import dataclasses
import json
from pathlib import Path

import pytest
from typer.testing import CliRunner

from sim_client.cli import app
from sim_client.training.config import TrainConfig, TrainConfigError, config_fields, load_config

runner = CliRunner()


def _changed_values() -> dict[str, object]:
    """A value different from the default for every field (still valid)."""
    out: dict[str, object] = {}
    for f in dataclasses.fields(TrainConfig):
        v = getattr(TrainConfig(), f.name)
        if isinstance(v, bool):
            out[f.name] = not v
        elif isinstance(v, int):
            out[f.name] = v + 1
        elif isinstance(v, float):
            out[f.name] = (0.9 if v != 0.9 else 0.8) if f.name == "gamma" else v / 2 if v else 0.5
        elif f.name == "target_update":
            out[f.name] = "soft" if v == "hard" else "hard"
        elif f.name == "loss":
            out[f.name] = "mse" if v == "huber" else "huber"
        elif f.name == "features":
            out[f.name] = "pds-v2" if v == "pds-v1" else "pds-v1"
        else:  # pragma: no cover - a new string field needs a value here
            raise AssertionError(f"no test value for {f.name}")
    return out


def _toml(values: dict[str, object]) -> str:
    def lit(v: object) -> str:
        if isinstance(v, bool):
            return "true" if v else "false"
        if isinstance(v, str):
            return json.dumps(v)
        return repr(v)

    return "".join(f"{k} = {lit(v)}\n" for k, v in values.items())


def test_every_field_is_read_from_toml(tmp_path: Path) -> None:
    """A TOML file that sets every TrainConfig field to a non-default value yields exactly those values."""
    values = _changed_values()
    assert set(values) == set(config_fields())
    p = tmp_path / "train.toml"
    p.write_text(_toml(values))
    cfg = load_config(p)
    assert dataclasses.asdict(cfg) == values
    assert cfg != TrainConfig()


@pytest.mark.parametrize(
    ("text", "message"),
    [
        ("dayz = 3\n", "unknown key(s) dayz"),
        ("days = 'three'\n", "days must be an integer"),
        ("days = 0\n", "days must be at least 1"),
        ("target_update = 'sometimes'\n", "target_update must be 'hard' or 'soft'"),
        ("[trainer]\ndays = 3\n", "expected a flat table"),
        ("days = \n", "cannot be parsed"),
    ],
)
def test_bad_config_is_refused_with_the_field_named(tmp_path: Path, text: str, message: str) -> None:
    """A bad key, type, value or syntax raises TrainConfigError naming the problem."""
    p = tmp_path / "train.toml"
    p.write_text(text)
    with pytest.raises(TrainConfigError, match=message.replace("(", r"\(").replace(")", r"\)")):
        load_config(p)


def test_cli_unknown_key_is_one_line_error_exit_2(tmp_path: Path) -> None:
    """`sim_client train --config` with an unknown key exits 2 with a one-line message and writes no model."""
    p = tmp_path / "train.toml"
    p.write_text("days = 1\nlearning_rate = 0.1\n")
    res = runner.invoke(app, ["train", "--config", str(p), "--out", str(tmp_path / "m"), "--no-db"])
    assert res.exit_code == 2
    lines = [ln for ln in res.output.splitlines() if ln.strip()]
    assert len(lines) == 1 and "unknown key(s) learning_rate" in lines[0], res.output
    assert "Traceback" not in res.output and not list(tmp_path.glob("m*"))


def test_cli_config_file_and_flags_reach_the_trainer(tmp_path: Path) -> None:
    """A short CLI run uses the file's fields, with the flags overriding the file, and records them in the model."""
    sc = tmp_path / "tiny.toml"
    sc.write_text('preset = "baseline"\nname = "tiny"\nhumans = 1\nagvs = 1\nhorizon_minutes = 60.0\n')
    cfg = tmp_path / "train.toml"
    cfg.write_text("days = 5\neval_days = 3\nbatch_experiences = 4\nlearn_start = 4\nhidden = 16\ntarget_sync = 7\n")
    out = tmp_path / "m"
    res = runner.invoke(
        app,
        [
            "train",
            "--scenario",
            str(sc),
            "--config",
            str(cfg),
            "--days",
            "1",
            "--eval-days",
            "1",
            "--out",
            str(out),
            "--no-db",
        ],
    )
    assert res.exit_code == 0, res.output
    meta = json.loads((tmp_path / "m.json").read_text())
    tc = meta["train_config"]
    assert (tc["days"], tc["eval_days"]) == (1, 1)  # flags win over the file
    assert (tc["batch_experiences"], tc["learn_start"], tc["hidden"], tc["target_sync"]) == (4, 4, 16, 7)
    assert meta["config"]["hidden"] == 16 and meta["training_days"] == 1


def test_recorded_history_trains_and_holds_out_the_last_days(tmp_path: Path) -> None:
    """`train --orders history.csv` trains on the file's first days and evaluates only on its last eval_days days."""
    sc = tmp_path / "tiny.toml"
    sc.write_text('preset = "baseline"\nname = "tiny"\nhumans = 1\nagvs = 1\nhorizon_minutes = 60.0\n')
    history = tmp_path / "history.csv"
    res = runner.invoke(
        app, ["orders", "--scenario", str(sc), "--days", "4", "--first-day", "20", "--out", str(history)]
    )
    assert res.exit_code == 0, res.output
    res = runner.invoke(
        app,
        [
            "train",
            "--scenario",
            str(sc),
            "--orders",
            str(history),
            "--days",
            "3",
            "--eval-days",
            "2",
            "--out",
            str(tmp_path / "m"),
            "--no-db",
        ],
    )
    assert res.exit_code == 0, res.output
    meta = json.loads((tmp_path / "m.json").read_text())
    assert meta["days_source"].startswith("recorded:")
    assert meta["training_day_indices"] == [20, 21] and meta["eval_day_indices"] == [22, 23]
    from app.domain.params import scenario
    from app.domain.warehouse import Warehouse
    from sim_client.training import TrainingDays

    days = TrainingDays(Warehouse.from_scenario(scenario(str(sc))), seed=0, eval_days=2, orders_file=str(history))
    assert [days.train_id(d) for d in range(5)] == [20, 21, 20, 21, 20]  # training cycles, never an eval day


def test_recorded_history_too_short_is_refused(tmp_path: Path) -> None:
    """A history with no day left for training once the evaluation days are held out is a one-line error, exit 2."""
    history = tmp_path / "history.csv"
    history.write_text("day,epoch,order_id,pickup_node\n0,3,a,11\n1,4,b,12\n")
    res = runner.invoke(
        app, ["train", "--orders", str(history), "--eval-days", "2", "--out", str(tmp_path / "m"), "--no-db"]
    )
    assert res.exit_code == 2
    lines = [ln for ln in res.output.splitlines() if ln.strip()]
    assert len(lines) == 1 and "held out for evaluation" in lines[0], res.output


def test_orders_days_selects_a_range_of_the_history_and_keeps_each_days_fleet(tmp_path: Path) -> None:
    """`train --orders-days A-B` trains and evaluates only on the file's days numbered A to B, each day keeping the
    fleet of its position in the whole file."""
    sc = tmp_path / "tiny.toml"
    sc.write_text('preset = "baseline"\nname = "tiny"\nhumans = 1\nagvs = 1\nhorizon_minutes = 60.0\n')
    history = tmp_path / "history.csv"
    res = runner.invoke(
        app, ["orders", "--scenario", str(sc), "--days", "6", "--first-day", "10", "--out", str(history)]
    )
    assert res.exit_code == 0, res.output
    fleet = tmp_path / "fleet.json"
    fleet.write_text(
        json.dumps(
            {"days": [{"workers": [{"id": "h", "kind": "human", "node": 11 + i, "capacity": 2}]} for i in range(6)]}
        )
    )
    res = runner.invoke(
        app,
        [
            "train",
            "--scenario",
            str(sc),
            "--orders",
            str(history),
            "--orders-days",
            "12-14",
            "--fleet",
            str(fleet),
            "--days",
            "2",
            "--eval-days",
            "1",
            "--out",
            str(tmp_path / "m"),
            "--no-db",
        ],
    )
    assert res.exit_code == 0, res.output
    meta = json.loads((tmp_path / "m.json").read_text())
    assert meta["training_day_indices"] == [12, 13] and meta["eval_day_indices"] == [14]
    from app.domain.params import scenario
    from app.domain.warehouse import Warehouse
    from sim_client.training import TrainingDays

    days = TrainingDays(
        Warehouse.from_scenario(scenario(str(sc))),
        seed=0,
        eval_days=1,
        orders_file=str(history),
        fleet_file=str(fleet),
        day_range=(12, 14),
    )
    assert [days.get(d)[2][0].node for d in (12, 13, 14)] == [
        13,
        14,
        15,
    ]  # day 12 is the file's third day: fleet entry 2


@pytest.mark.parametrize(
    ("extra", "message"),
    [
        (["--orders-days", "50-99"], "--orders-days needs --orders"),
        (["--orders", "H", "--orders-days", "9-3"], "0 <= FIRST <= LAST"),
        (["--orders", "H", "--orders-days", "fifty"], "must be FIRST-LAST"),
        (["--orders", "H", "--orders-days", "5-9"], "0 day(s) within days 5-9"),
    ],
)
def test_orders_days_misused_is_a_one_line_error(tmp_path: Path, extra: list[str], message: str) -> None:
    """A day range without a history, a reversed or malformed range, or one that selects no day is a one-line error,
    exit 2, and writes nothing."""
    history = tmp_path / "history.csv"
    history.write_text("day,epoch,order_id,pickup_node\n0,3,a,11\n1,4,b,12\n2,4,c,13\n")
    args = [str(history) if a == "H" else a for a in extra]
    res = runner.invoke(app, ["train", *args, "--eval-days", "1", "--out", str(tmp_path / "m"), "--no-db"])
    assert res.exit_code == 2, res.output
    lines = [ln for ln in res.output.splitlines() if ln.strip()]
    assert len(lines) == 1 and message in lines[0], res.output
    assert "Traceback" not in res.output and not list(tmp_path.glob("m*"))


def test_the_shipped_input_norm_config_is_the_default_with_input_norm_on() -> None:
    """docs/examples/train-input-norm.toml, the config two shipped models were trained with, loads and differs from the
    default only in input_norm."""
    cfg = load_config(Path(__file__).resolve().parents[2] / "docs" / "examples" / "train-input-norm.toml")
    assert cfg == TrainConfig().replace(input_norm=True)
