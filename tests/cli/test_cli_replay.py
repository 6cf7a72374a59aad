"""The sim_client orders / replay commands end to end (real SQLite results file, real solver)."""

from __future__ import annotations

import json
from pathlib import Path

import pytest
from typer.testing import CliRunner

from app.db.results import ResultsStore
from sim_client.cli import app

runner = CliRunner()


@pytest.fixture
def short_scenario(tmp_path: Path) -> Path:
    p = tmp_path / "short.toml"
    p.write_text('preset = "baseline"\nname = "short"\nhorizon_minutes = 60.0\n')
    return p


def _db(tmp_path: Path) -> str:
    return f"sqlite:///{tmp_path / 'results.db'}"


def _runs(url: str) -> list[dict]:
    return ResultsStore(url).list_runs()


def test_orders_command_writes_days_and_prints_the_summary(tmp_path: Path) -> None:
    """`sim_client orders` writes a readable CSV and prints orders per day within the paper's range."""
    out = tmp_path / "orders.csv"
    res = runner.invoke(app, ["orders", "--days", "3", "--seed", "0", "--out", str(out)])
    assert res.exit_code == 0, res.output
    assert "orders per day: mean" in res.output
    mean = float(res.output.split("mean ")[1].split()[0])
    assert 2560 <= mean <= 2680
    assert out.read_text().splitlines()[0] == "day,epoch,minute,order_id,pickup_node,human_only,deadline"


def test_replay_json_is_stored_and_jobs_do_not_change_figures(tmp_path: Path, short_scenario: Path) -> None:
    """A replay prints JSON per policy and per day, stores every day, and --jobs 2 gives the serial figures."""
    url = _db(tmp_path)
    args = [
        "replay",
        "--days",
        "2",
        "--policy",
        "hf-20,myopic-ilp",
        "--scenario",
        str(short_scenario),
        "--format",
        "json",
    ]
    serial = runner.invoke(app, [*args, "--db", url])
    assert serial.exit_code == 0, serial.output
    data = json.loads(serial.stdout)
    assert set(data["policies"]) == {"hf-20", "myopic-ilp"}
    assert len(data["policies"]["hf-20"]["per_day"]) == 2
    parallel = runner.invoke(app, [*args, "--jobs", "2", "--no-db"])
    assert parallel.exit_code == 0, parallel.output
    pdata = json.loads(parallel.stdout)
    for pol in ("hf-20", "myopic-ilp"):
        a = [(d["day"], d["filled"], d["seen"], d["mean_delivery_minutes"]) for d in data["policies"][pol]["per_day"]]
        b = [(d["day"], d["filled"], d["seen"], d["mean_delivery_minutes"]) for d in pdata["policies"][pol]["per_day"]]
        assert a == b
    runs = _runs(url)
    assert len(runs) == 2
    assert all(r["status"] == "finished" for r in runs)
    stored = ResultsStore(url).get_run(data["run_ids"]["hf-20"])
    assert stored is not None
    assert [d["filled"] for d in stored["day_results"]] == [d["filled"] for d in data["policies"]["hf-20"]["per_day"]]


def test_replay_reads_recorded_orders_with_wms_column_names(tmp_path: Path, short_scenario: Path) -> None:
    """Recorded orders in the authors' WMS-style columns replay, with the fleet from a JSON file."""
    csv = tmp_path / "wms.csv"
    csv.write_text(
        "day,order_id,epoch_index,arrival_minute,pickup_node,human_only\n0,0,0,0,10,0\n0,1,1,5,38,0\n0,2,2,10,55,0\n"
    )
    fleet = tmp_path / "fleet.json"
    fleet.write_text(
        json.dumps(
            {
                "days": [
                    {
                        "day": 0,
                        "workers": [
                            {"id": 0, "type": "human", "start_node": 53, "capacity": 2, "battery": 100},
                            {"id": 5, "type": "robot", "start_node": 26, "capacity": 2, "battery": 88.0},
                        ],
                    }
                ]
            }
        )
    )
    res = runner.invoke(
        app,
        [
            "replay",
            "--days",
            "1",
            "--policy",
            "hf-20",
            "--scenario",
            str(short_scenario),
            "--orders",
            str(csv),
            "--fleet",
            str(fleet),
            "--format",
            "json",
            "--no-db",
        ],
    )
    assert res.exit_code == 0, res.output
    day = json.loads(res.stdout)["policies"]["hf-20"]["per_day"][0]
    assert day["seen"] == 3
    assert day["filled"] == 3


@pytest.mark.parametrize(
    ("extra", "message"),
    [
        (["--policy", "nope"], "unknown policy"),
        (["--scenario", "nope"], "unknown scenario"),
        (["--orders", "MISSING_COL"], "missing column"),
        (["--orders", "UNKNOWN_NODE"], "unknown node"),
        (["--orders", "NEGATIVE_MINUTE"], "column minute"),
        (["--orders", "/nonexistent/orders.csv"], "cannot be read"),
        (["--first-day", "499999", "--days", "2"], "test days are day indices below 500,000"),
    ],
)
def test_bad_replay_input_is_one_line_error_and_writes_nothing(tmp_path: Path, extra: list[str], message: str) -> None:
    """Bad policy, scenario, orders CSV or test days reaching training's evaluation days: exit 2, a one-line message
    naming it, no run stored."""
    files = {
        "MISSING_COL": "day,order_id,minute\n0,a,0\n",
        "UNKNOWN_NODE": "day,order_id,minute,pickup_node\n0,a,0,500\n",
        "NEGATIVE_MINUTE": "day,order_id,minute,pickup_node\n0,a,-5,11\n",
    }
    args = list(extra)
    if args[0] == "--orders" and args[1] in files:
        p = tmp_path / f"{args[1]}.csv"
        p.write_text(files[args[1]])
        args[1] = str(p)
    url = _db(tmp_path)
    ResultsStore(url)  # the database exists and is empty before the call
    res = runner.invoke(
        app,
        ["replay", "--days", "1", "--policy", "hf-20", *args, "--db", url]
        if "--policy" not in args
        else ["replay", "--days", "1", *args, "--db", url],
    )
    assert res.exit_code == 2
    lines = [ln for ln in res.output.strip().splitlines() if ln.strip()]
    assert len(lines) == 1, res.output
    assert message in lines[0]
    assert "Traceback" not in res.output
    assert _runs(url) == []
