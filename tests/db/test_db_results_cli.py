"""``sim_client results list|show|compare`` through Typer's CliRunner on real SQLite files."""

from __future__ import annotations

import json
from pathlib import Path

import pytest
from typer.testing import CliRunner

from app.db.results import ResultsStore
from sim_client.results_cli import results_app

runner = CliRunner()
WIDE = {"COLUMNS": "200"}


@pytest.fixture(scope="module")
def db(tmp_path_factory: pytest.TempPathFactory) -> tuple[str, dict[str, int]]:
    """A results database (shared by these read-only tests) with two finished runs and an empty running one."""
    url = f"sqlite:///{tmp_path_factory.mktemp('cli') / 'cli.db'}"
    store = ResultsStore(url)
    ids: dict[str, int] = {}
    for policy, filled in (("myopic-ilp", [1960, 1970]), ("hf-20", [1940, 1946])):
        run_id = store.start_run(
            kind="replay",
            policy=policy,
            scenario_name="baseline",
            scenario={"humans": 8},
            seed=0,
            days=[0, 1],
            model_version=None,
            code_version="0.1.0+abc",
            orders_source=None,
            fleet_source=None,
            params={"jobs": 1},
        )
        for day, f in enumerate(filled):
            store.add_day(
                run_id,
                {
                    "day": day,
                    "seen": 2000,
                    "filled": f,
                    "accepted": f + 3,
                    "mean_delivery_minutes": 21.5,
                    "mean_agv_battery": 71.0,
                },
            )
        store.finish_run(run_id)
        ids[policy] = run_id
    ids["empty"] = store.start_run(
        kind="train",
        policy="neuradp",
        scenario_name="baseline",
        scenario={},
        seed=1_000_000,
        days=[1_000_000],
        model_version="m1",
        code_version="v",
        orders_source=None,
        fleet_source=None,
        params={},
    )
    return url, ids


def test_list_table_shows_every_run(db: tuple[str, dict[str, int]]) -> None:
    """`results list` prints one row per run with policy, days done, filled mean ± sd and status."""
    url, _ = db
    result = runner.invoke(results_app, ["list", "--db", url], env=WIDE)
    assert result.exit_code == 0, result.output
    assert "myopic-ilp" in result.stdout and "hf-20" in result.stdout and "neuradp" in result.stdout
    assert "1,965.00 ± 7.07" in result.stdout and "2/2" in result.stdout and "0/1" in result.stdout
    assert "running" in result.stdout and "finished" in result.stdout


def test_list_json_is_machine_readable(db: tuple[str, dict[str, int]]) -> None:
    """`results list --format json` prints a JSON list of runs (latest first) with their summaries."""
    url, ids = db
    result = runner.invoke(results_app, ["list", "--db", url, "--format", "json", "--kind", "replay"])
    assert result.exit_code == 0, result.output
    runs = json.loads(result.stdout)
    assert [r["id"] for r in runs] == [ids["hf-20"], ids["myopic-ilp"]]
    assert runs[0]["summary"]["filled_mean"] == 1943.0


def test_show_prints_metadata_days_and_summary(db: tuple[str, dict[str, int]]) -> None:
    """`results show RUN` prints the run's parameters, each day's row and the paper-style summary."""
    url, ids = db
    result = runner.invoke(results_app, ["show", str(ids["myopic-ilp"]), "--db", url], env=WIDE)
    assert result.exit_code == 0, result.output
    out = result.stdout
    assert "0.1.0+abc" in out and "myopic-ilp" in out and "generated" in out
    assert "1960" in out and "1970" in out
    assert "1,965.00 ± 7.07" in out and "98.25 %" in out and "21.50 min" in out and "71.00" in out


def test_show_json_includes_day_results(db: tuple[str, dict[str, int]]) -> None:
    """`results show RUN --format json` returns the run with its day results sorted by day."""
    url, ids = db
    result = runner.invoke(results_app, ["show", str(ids["hf-20"]), "--db", url, "--format", "json"])
    assert result.exit_code == 0, result.output
    run = json.loads(result.stdout)
    assert [d["day"] for d in run["day_results"]] == [0, 1] and run["summary"]["filled_mean"] == 1943.0


def test_compare_reports_the_papers_percent_increase(db: tuple[str, dict[str, int]]) -> None:
    """`results compare A B` puts the runs side by side with (filled B − filled A) / seen × 100 relative to A."""
    url, ids = db
    args = ["compare", str(ids["myopic-ilp"]), str(ids["hf-20"]), "--db", url]
    table = runner.invoke(results_app, args, env=WIDE)
    assert table.exit_code == 0, table.output
    assert "-1.10 %" in table.stdout and "myopic-ilp" in table.stdout and "hf-20" in table.stdout
    as_json = runner.invoke(results_app, [*args, "--format", "json"])
    data = json.loads(as_json.stdout)
    assert data["baseline_run"] == ids["myopic-ilp"] and data["same_days"] is True
    assert data["runs"][1]["percent_increase"] == pytest.approx(-1.1)


def test_unknown_run_is_a_one_line_error(db: tuple[str, dict[str, int]]) -> None:
    """An unknown run id exits 1 with one line on stderr and no traceback, for show and compare."""
    url, ids = db
    for args in (["show", "999"], ["compare", str(ids["hf-20"]), "999"]):
        result = runner.invoke(results_app, [*args, "--db", url])
        assert result.exit_code == 1
        assert result.stderr.strip().splitlines() == [f"error: no run with id 999 in {url}"]
        assert result.exception is None or isinstance(result.exception, SystemExit)


@pytest.mark.parametrize("kind", ["missing-file", "garbage-file", "bad-url"])
def test_unreadable_database_is_a_one_line_error(tmp_path: Path, kind: str) -> None:
    """A missing SQLite file, a file that is no database or a malformed URL exits 2 with one stderr line."""
    if kind == "garbage-file":
        (tmp_path / "junk.db").write_bytes(b"definitely not sqlite" * 64)
        url = f"sqlite:///{tmp_path / 'junk.db'}"
    elif kind == "missing-file":
        url = f"sqlite:///{tmp_path / 'absent.db'}"
    else:
        url = "::::"
    result = runner.invoke(results_app, ["list", "--db", url])
    assert result.exit_code == 2
    lines = result.stderr.strip().splitlines()
    assert len(lines) == 1 and lines[0].startswith("error: ")
    assert "Traceback" not in result.output
    assert kind != "missing-file" or not (tmp_path / "absent.db").exists()


def test_compare_needs_two_runs(db: tuple[str, dict[str, int]]) -> None:
    """`results compare` with a single run id is refused with exit code 2."""
    url, ids = db
    result = runner.invoke(results_app, ["compare", str(ids["hf-20"]), "--db", url])
    assert result.exit_code == 2 and "at least two" in result.stderr


def test_results_is_a_sim_client_subcommand(db: tuple[str, dict[str, int]]) -> None:
    """The main `sim_client` app exposes the results commands as `sim_client results ...`."""
    from sim_client.cli import app

    url, ids = db
    result = runner.invoke(app, ["results", "show", str(ids["hf-20"]), "--db", url, "--format", "json"])
    assert result.exit_code == 0, result.output
    assert json.loads(result.stdout)["policy"] == "hf-20"
