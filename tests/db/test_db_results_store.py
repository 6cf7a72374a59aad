"""ResultsStore: runs, day results and training evaluations on real SQLite files and PostgreSQL databases."""

from __future__ import annotations

import math
import subprocess
import sys
import textwrap
from typing import Any

import numpy as np
import pytest

from app.db.results import ResultsStore, RunNotFound, RunStateError, percent_increase, summarize


def _start(store: ResultsStore, **overrides: Any) -> int:
    kwargs: dict[str, Any] = {
        "kind": "replay",
        "policy": "myopic-ilp",
        "scenario_name": "baseline",
        "scenario": {"humans": 8, "agvs": 8, "edge_minutes": (1.0, 0.5)},
        "seed": 7,
        "days": [0, 1, 2],
        "model_version": None,
        "code_version": "0.1.0+abc",
        "orders_source": None,
        "fleet_source": None,
        "params": {"time_limit_s": 1.0},
    }
    kwargs.update(overrides)
    return store.start_run(**kwargs)


def _day(day: int, filled: int = 90, seen: int = 100, **extra: Any) -> dict[str, Any]:
    return {
        "day": day,
        "seen": seen,
        "filled": filled,
        "accepted": filled + 2,
        "mean_delivery_minutes": 20.0 + day,
        "mean_agv_battery": 60.0,
        "late": 1,
        **extra,
    }


def test_round_trip_start_add_finish_get(db_url: str) -> None:
    """A run's metadata and every day's metrics come back from get_run as they were written, days sorted."""
    store = ResultsStore(db_url)
    run_id = _start(store)
    store.add_day(run_id, _day(2, filled=92))
    store.add_day(run_id, _day(0, filled=90))
    store.add_day(run_id, _day(1, filled=94))
    store.finish_run(run_id)
    run = store.get_run(run_id)
    assert run is not None
    assert run["policy"] == "myopic-ilp" and run["scenario_name"] == "baseline" and run["seed"] == 7
    assert run["scenario"]["edge_minutes"] == [1.0, 0.5]
    assert run["days"] == [0, 1, 2] and run["code_version"] == "0.1.0+abc"
    assert run["status"] == "finished" and run["finished_at"] is not None and run["started_at"].endswith("+00:00")
    assert [d["day"] for d in run["day_results"]] == [0, 1, 2]
    assert [d["filled"] for d in run["day_results"]] == [90, 94, 92]
    assert run["day_results"][0]["metrics"]["late"] == 1
    assert run["summary"]["filled_mean"] == pytest.approx(92.0)
    assert run["summary"]["filled_stdev"] == pytest.approx(2.0)
    assert store.url.endswith("results.db") or store.url.startswith("postgresql")


def test_a_dead_replay_keeps_its_finished_days(db_url: str) -> None:
    """A process killed mid-run leaves its committed days readable and its run marked running."""
    url = db_url
    script = textwrap.dedent(
        f"""
        import os
        from app.db.results import ResultsStore
        store = ResultsStore({url!r})
        run = store.start_run(kind="replay", policy="hf-20", scenario_name="baseline", scenario={{}}, seed=1,
                              days=[0, 1, 2, 3], model_version=None, code_version="v", orders_source=None,
                              fleet_source=None, params={{}})
        for day in (0, 1):
            store.add_day(run, dict(day=day, seen=10, filled=9, accepted=9, mean_delivery_minutes=5.0,
                                    mean_agv_battery=50.0))
        os._exit(9)  # dies without finish_run, as a killed replay would
        """
    )
    done = subprocess.run([sys.executable, "-c", script], capture_output=True, text=True, timeout=60)
    assert done.returncode == 9, done.stderr
    runs = ResultsStore(url).list_runs()
    assert len(runs) == 1 and runs[0]["status"] == "running" and runs[0]["days_done"] == 2
    store = ResultsStore(url)
    store.finish_run(runs[0]["id"], "interrupted")
    run = store.get_run(runs[0]["id"])
    assert run is not None and run["status"] == "interrupted" and [d["day"] for d in run["day_results"]] == [0, 1]


def test_interrupted_run_refuses_more_days(db_url: str) -> None:
    """After finish_run a run takes no more days, and a second different final status is refused."""
    store = ResultsStore(db_url)
    run_id = _start(store)
    store.add_day(run_id, _day(0))
    store.finish_run(run_id, "interrupted")
    store.finish_run(run_id, "interrupted")  # same status again: no-op
    with pytest.raises(RunStateError, match="interrupted"):
        store.add_day(run_id, _day(1))
    with pytest.raises(RunStateError, match="already interrupted"):
        store.finish_run(run_id, "finished")


def test_unknown_run_raises_run_not_found(db_url: str) -> None:
    """Writes to a missing run raise RunNotFound (a KeyError) with a readable message; get_run returns None."""
    store = ResultsStore(db_url)
    with pytest.raises(RunNotFound) as info:
        store.add_day(404, _day(0))
    assert isinstance(info.value, KeyError) and str(info.value) == "no run with id 404"
    with pytest.raises(RunNotFound):
        store.finish_run(404)
    with pytest.raises(RunNotFound):
        store.add_training_eval(404, training_day=1, eval_filled_mean=1.0, loss=0.1)
    assert store.get_run(404) is None


@pytest.mark.parametrize(
    ("overrides", "message"),
    [
        ({"kind": "benchmark"}, "kind must be one of"),
        ({"policy": ""}, "policy must be a non-empty string"),
        ({"days": [0, 0]}, "must not repeat"),
        ({"days": [-1]}, r"days\[0\] must be >= 0"),
        ({"seed": "seven"}, "seed must be an integer"),
        ({"params": {"f": object()}}, "not JSON-serialisable"),
        ({"scenario": [1, 2]}, "scenario must be a dict"),
        ({"code_version": None}, "code_version must be a non-empty string"),
    ],
)
def test_start_run_validates_its_arguments(db_url: str, overrides: dict[str, Any], message: str) -> None:
    """start_run refuses bad arguments with a ValueError naming the field, and writes nothing."""
    store = ResultsStore(db_url)
    with pytest.raises(ValueError, match=message):
        _start(store, **overrides)
    assert store.list_runs() == []


@pytest.mark.parametrize(
    ("result", "message"),
    [
        ({"day": 0, "seen": 1}, "lacks filled, accepted, mean_delivery_minutes, mean_agv_battery"),
        (_day(0, filled=101, seen=100), r"filled \(101\) exceeds seen \(100\)"),
        (_day(5), "day 5 is not one of run"),
        (_day(0, seen=-1, filled=0), "seen must be >= 0"),
        ({**_day(0), "mean_delivery_minutes": "slow"}, "mean_delivery_minutes must be a number"),
        ({**_day(0), "filled": 3.5}, "filled must be an integer"),
    ],
)
def test_add_day_validates_the_result(db_url: str, result: dict[str, Any], message: str) -> None:
    """add_day refuses incomplete or inconsistent metrics with a ValueError and stores nothing."""
    store = ResultsStore(db_url)
    run_id = _start(store)
    with pytest.raises(ValueError, match=message):
        store.add_day(run_id, result)
    run = store.get_run(run_id)
    assert run is not None and run["day_results"] == []


def test_add_day_refuses_a_repeated_day(db_url: str) -> None:
    """The same day cannot be recorded twice for one run."""
    store = ResultsStore(db_url)
    run_id = _start(store)
    store.add_day(run_id, _day(0))
    with pytest.raises(ValueError, match="already has a result for day 0"):
        store.add_day(run_id, _day(0))


def test_numpy_and_non_finite_metrics_are_stored_as_json(db_url: str) -> None:
    """numpy scalars become plain numbers and NaN/inf become null, so the metrics stay valid JSON."""
    store = ResultsStore(db_url)
    run_id = _start(store)
    store.add_day(
        run_id,
        _day(0, seen=np.int64(100), filled=np.int32(80), mean_agv_battery=float("nan"), spread=np.float64(1.5)),
    )
    run = store.get_run(run_id)
    assert run is not None
    day = run["day_results"][0]
    assert day["seen"] == 100 and day["mean_agv_battery"] is None
    assert day["metrics"]["spread"] == 1.5 and day["metrics"]["mean_agv_battery"] is None


def test_list_runs_latest_first_with_limit_and_kind(db_url: str) -> None:
    """list_runs returns the latest runs first, honours limit and kind, and summarises each run's days."""
    store = ResultsStore(db_url)
    first = _start(store, policy="hf-20")
    store.add_day(first, _day(0, filled=80))
    second = _start(store, policy="rf-20")
    train = _start(store, kind="train", policy="neuradp", days=[])
    runs = store.list_runs()
    assert [r["id"] for r in runs] == [train, second, first]
    assert runs[2]["days_done"] == 1 and runs[2]["summary"]["filled_mean"] == 80.0
    assert runs[1]["summary"]["filled_mean"] is None
    assert [r["id"] for r in store.list_runs(limit=1)] == [train]
    assert [r["id"] for r in store.list_runs(kind="replay")] == [second, first]
    with pytest.raises(ValueError, match="kind"):
        store.list_runs(kind="other")


def test_training_evaluations_round_trip(db_url: str) -> None:
    """Training evaluations are stored for train runs only and come back in order with their extras."""
    store = ResultsStore(db_url)
    train = _start(store, kind="train", policy="neuradp", days=list(range(10)), model_version="m1")
    store.add_training_eval(train, training_day=5, eval_filled_mean=1900.5, loss=0.25, extra={"lr": 1e-3})
    store.add_training_eval(train, training_day=10, eval_filled_mean=None, loss=math.nan)
    run = store.get_run(train)
    assert run is not None
    assert [(e["training_day"], e["eval_filled_mean"], e["loss"]) for e in run["training_evals"]] == [
        (5, 1900.5, 0.25),
        (10, None, None),
    ]
    assert run["training_evals"][0]["extra"] == {"lr": 1e-3}
    replay = _start(store)
    with pytest.raises(ValueError, match="not a training run"):
        store.add_training_eval(replay, training_day=1, eval_filled_mean=1.0, loss=1.0)


def test_summary_and_percent_increase_follow_the_paper() -> None:
    """summarize gives mean ± sample stdev and % of seen; percent_increase is (filled A − filled B) / seen × 100."""
    days = [_day(0, filled=90, seen=100), _day(1, filled=94, seen=100)]
    s = summarize(days)
    assert s["days"] == 2 and s["seen_mean"] == 100.0 and s["filled_mean"] == 92.0
    assert s["filled_stdev"] == pytest.approx(math.sqrt(8.0))
    assert s["filled_pct_of_seen"] == pytest.approx(92.0)
    assert s["mean_delivery_minutes"] == pytest.approx(20.5)
    base = summarize([_day(0, filled=88, seen=100), _day(1, filled=88, seen=100)])
    assert percent_increase(s, base) == pytest.approx(4.0)
    assert percent_increase(s, summarize([])) is None
