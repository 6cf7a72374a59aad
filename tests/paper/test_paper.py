"""`sim_client paper`: resumable runs into a real SQLite results file, the tables, the figures, bad input."""

from __future__ import annotations

from pathlib import Path

import pytest
from typer.testing import CliRunner

from app.db.results import ResultsStore
from app.domain.params import PRESETS
from app.domain.warehouse import Warehouse
from app.policies.registry import make_policy
from sim_client.arrivals import OrderGenerator
from sim_client.cli import app
from sim_client.fleet import generate_fleet
from sim_client.paper import BEGIN, END, PaperConfig, Task, render, run_paper, scenario_table, write_section
from sim_client.simulator import simulate_day

runner = CliRunner()


def _cfg(tmp_path: Path, name: str, **kw: object) -> PaperConfig:
    base = {
        "days": 2,
        "scenarios": ["baseline", "delay-10"],
        "policies": ["hf-20", "rf-20"],
        "db": f"sqlite:///{tmp_path / name}",
        "out": tmp_path / "results.md",
        "figures": None,
        "bound": False,
        "models_dir": tmp_path / "no-models",
    }
    base.update(kw)
    return PaperConfig(**base)  # type: ignore[arg-type]


class Stop:
    """Raises KeyboardInterrupt (as Ctrl-C does) once ``after`` days have finished."""

    def __init__(self, after: int) -> None:
        self.after = after
        self.seen: list[Task] = []

    def __call__(self, task: Task, _res: dict) -> None:
        self.seen.append(task)
        if len(self.seen) == self.after:
            raise KeyboardInterrupt


def _tables(res: object, cfg: PaperConfig) -> list[list[str]]:
    return [scenario_table(res, s) for s in cfg.scenarios]  # type: ignore[arg-type]


def test_an_interrupted_run_goes_on_without_simulating_a_day_twice(tmp_path: Path) -> None:
    """2 scenarios x 2 policies x 2 days cut off after 3 days: the rerun simulates the other 5 only, and its tables
    equal an uninterrupted run's."""
    cfg = _cfg(tmp_path, "resumed.db")
    stop = Stop(after=3)
    first = run_paper(cfg, on_result=stop, progress=False)
    assert first.status == "interrupted" and len(first.simulated) == 3
    second = run_paper(cfg, progress=False)
    assert second.status == "finished"
    done = [(t.scenario, t.policy, t.day) for t in first.simulated + second.simulated]
    assert len(done) == len(set(done)) == 8
    rows = []
    store = ResultsStore(cfg.db)
    for run in store.list_runs(limit=100):
        rows += [(run["scenario_name"], run["policy"], d["day"]) for d in store.get_run(run["id"])["day_results"]]
    assert sorted(rows) == sorted(done)  # one stored result per scenario, policy and day
    third = run_paper(cfg, progress=False)
    assert third.simulated == []  # everything is in the database now
    fresh_cfg = _cfg(tmp_path, "fresh.db")
    fresh = run_paper(fresh_cfg, progress=False)
    assert _tables(second, cfg) == _tables(fresh, fresh_cfg) == _tables(third, cfg)


def test_stored_days_match_a_direct_replay_and_a_longer_run_reuses_them(tmp_path: Path) -> None:
    """The stored day equals simulate_day's result for that day, and asking for more days simulates only the new
    ones."""
    cfg = _cfg(tmp_path, "r.db", days=1, scenarios=["baseline"], policies=["hf-20"])
    res = run_paper(cfg, progress=False)
    sc = PRESETS["baseline"]
    wh = Warehouse.from_scenario(sc)
    direct = simulate_day(wh, make_policy("hf-20"), OrderGenerator(sc, 0).day(0), generate_fleet(wh, 0, 0))
    stored = res.days[("baseline", "hf-20")][0]
    assert (stored["filled"], stored["seen"], stored["mean_agv_battery"]) == (
        direct.filled,
        direct.seen,
        direct.mean_agv_battery,
    )
    assert sum(stored["series"]["seen"]) == direct.seen
    assert direct.filled - direct.on_board_at_end <= sum(stored["series"]["filled"]) <= direct.filled
    more = run_paper(_cfg(tmp_path, "r.db", days=2, scenarios=["baseline"], policies=["hf-20"]), progress=False)
    assert [(t.policy, t.day) for t in more.simulated] == [("hf-20", 1)]


def test_semantics_are_part_of_the_key(tmp_path: Path) -> None:
    """Days played under the authors' semantics are stored apart: the project semantics do not reuse them."""
    cfg = _cfg(tmp_path, "sem.db", days=1, scenarios=["baseline"], policies=["hf-20"], semantics="authors")
    a = run_paper(cfg, progress=False)
    assert a.days[("baseline", "hf-20")][0]["seen"] > 0
    p = run_paper(_cfg(tmp_path, "sem.db", days=1, scenarios=["baseline"], policies=["hf-20"]), progress=False)
    assert [(t.policy, t.day) for t in p.simulated] == [("hf-20", 0)]


def test_a_scenario_without_a_model_reads_no_model(tmp_path: Path) -> None:
    """NeurADP is not simulated where models/neuradp-<scenario>.pt is missing; its cells say so, not a number."""
    cfg = _cfg(tmp_path, "m.db", days=1, scenarios=["delay-10"], policies=["neuradp", "hf-20"])
    res = run_paper(cfg, progress=False)
    assert res.no_model == {"delay-10"}
    assert all(t.policy != "neuradp" for t in res.simulated)
    row = next(line for line in scenario_table(res, "delay-10") if line.startswith("| neuradp"))
    assert row.count("no model") >= 4 and "1,846.62" in row  # the paper's figure stays beside it


def test_section_is_replaced_and_the_rest_of_the_file_kept(tmp_path: Path) -> None:
    """The command rewrites only the marked section: text before and after it survives two runs."""
    out = tmp_path / "results.md"
    out.write_text("# hand-written head\n\nintro\n")
    write_section(out, f"{BEGIN}\nfirst\n{END}\n")
    out.write_text(out.read_text() + "\n## hand-written tail\n")
    write_section(out, f"{BEGIN}\nsecond\n{END}\n")
    text = out.read_text()
    assert text.startswith("# hand-written head\n\nintro\n")
    assert text.count(BEGIN) == 1 and "second" in text and "first" not in text
    assert text.rstrip().endswith("## hand-written tail")


def test_paper_command_writes_tables_bound_and_figures(tmp_path: Path) -> None:
    """`sim_client paper` for one scenario-day writes the marked tables with a bound column and PNG figures."""
    out = tmp_path / "results.md"
    figs = tmp_path / "figs"
    res = runner.invoke(
        app,
        [
            "paper",
            "--days",
            "1",
            "--scenarios",
            "delay-10",
            "--policies",
            "hf-20,rf-20",
            "--db",
            f"sqlite:///{tmp_path / 'c.db'}",
            "--out",
            str(out),
            "--figures",
            str(figs),
        ],
    )
    assert res.exit_code == 0, res.output
    text = out.read_text()
    assert BEGIN in text and END in text and "gap to bound %" in text
    row = next(line for line in text.splitlines() if line.startswith("| hf-20"))
    gap = float(row.rstrip(" |").rsplit("|", 1)[1])
    assert 0.0 <= gap < 100.0
    for name in ("orders_filled.png", "day_profile.png"):
        assert (figs / name).read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"
    assert "figs/orders_filled.png" in text


@pytest.mark.parametrize(
    ("args", "needle"),
    [
        (["--scenarios", "nowhere"], "unknown name 'nowhere'"),
        (["--policies", "hf-30"], "unknown name 'hf-30'"),
        (["--out", "/nonexistent-folder/results.md"], "does not exist"),
        (["--db", "nosuchdialect://x"], "error"),
        (["--semantics", "nope"], "unknown semantics 'nope'"),
    ],
)
def test_bad_input_is_one_line_and_exit_2(tmp_path: Path, args: list[str], needle: str) -> None:
    """Unknown scenario or policy, a missing output folder or an unusable database: one error line, exit 2, nothing
    written."""
    out = tmp_path / "results.md"
    base = ["paper", "--days", "1", "--out", str(out), "--figures", str(tmp_path / "f")]
    if "--db" not in args:
        base += ["--db", f"sqlite:///{tmp_path / 'x.db'}"]
    res = runner.invoke(app, [*base, *args])
    assert res.exit_code == 2, res.output
    lines = [line for line in res.output.splitlines() if line.strip()]
    assert len(lines) == 1 and needle in lines[0] and "Traceback" not in res.output
    assert not out.exists()


def test_render_states_the_days_and_the_code(tmp_path: Path) -> None:
    """The written section names the command, the test days and the code version it came from."""
    cfg = _cfg(tmp_path, "s.db", days=1, scenarios=["baseline"], policies=["hf-20"])
    res = run_paper(cfg, progress=False)
    text = render(res, [], "sim_client paper --days 1")
    assert "`sim_client paper --days 1`" in text and "test days 0–0" in text and "code " in text


def test_bound_days_bound_only_the_first_days_and_gaps_use_those_days(tmp_path: Path) -> None:
    """With --bound-days 1 of 2 days the bound is computed for day 0 only, and the gap compares it with the policy's
    day 0, not its 2-day mean."""
    cfg = _cfg(tmp_path, "bd.db", days=2, scenarios=["delay-10"], policies=["hf-20"], bound=True, bound_days=1)
    res = run_paper(cfg, progress=False)
    assert sorted(res.days[("delay-10", "bound")]) == [0]
    assert sorted(res.days[("delay-10", "hf-20")]) == [0, 1]
    bound = res.days[("delay-10", "bound")][0]["filled"]
    day0 = res.days[("delay-10", "hf-20")][0]["filled"]
    row = next(line for line in scenario_table(res, "delay-10") if line.startswith("| hf-20"))
    gap = float(row.rstrip(" |").rsplit("|", 1)[1])
    assert gap == pytest.approx(round(100.0 * (bound - day0) / bound, 2))
    text = render(res, [], "sim_client paper --days 2 --bound-days 1")
    assert "on test days 0–0" in text and "`--bound-days 1`" in text and "| upper bound on test days 0–0 |" in text
    again = run_paper(cfg, progress=False)
    assert again.simulated == []  # the bound's day 0 and both policy days are reused


def test_training_curve_points_come_from_the_log_or_from_the_means() -> None:
    """An evaluation's points over Myopic-ILP are the trainer's logged figure, else (filled − Myopic-ILP) / mean seen
    × 100, else unknown."""
    from sim_client.paper.figures import _points_over_myopic

    meta = {"eval_seen": [2000, 3000], "myopic_eval_filled_mean": 1900.0}
    assert _points_over_myopic({"points_over_myopic": 1.25, "eval_filled_mean": 0.0}, meta) == 1.25
    assert _points_over_myopic({"eval_filled_mean": 1950.0}, meta) == pytest.approx(2.0)
    assert _points_over_myopic({"eval_filled_mean": 1950.0, "myopic_mean": 1925.0}, meta) == pytest.approx(1.0)
    assert _points_over_myopic({"eval_filled_mean": 1950.0}, {}) is None


def test_the_command_written_into_the_docs_names_no_machine_path() -> None:
    """Absolute paths in the paper command line are written relative to the repository, or as their file name outside
    it."""
    from sim_client.paper import REPO_ROOT, portable_command

    args = [
        "--db",
        "sqlite:////work/paperdb/paper-r12.db",
        "--out",
        str(REPO_ROOT / "docs" / "results.md"),
        "--jobs",
        "2",
    ]
    assert portable_command(args) == "sim_client paper --db sqlite:///paper-r12.db --out docs/results.md --jobs 2"
    assert portable_command([]) == "sim_client paper"
