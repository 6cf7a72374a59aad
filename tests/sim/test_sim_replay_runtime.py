"""How replays run: one embedded service per process shared by every policy, and the same figures whatever runs the
days."""

from __future__ import annotations

import json
from pathlib import Path

import pytest
from typer.testing import CliRunner

from app.api.stream import stored_message
from app.db import service_repo as repo
from app.db.results import ResultsStore
from app.domain.params import BASELINE
from app.domain.warehouse import Warehouse
from app.policies.base import EpochState
from sim_client.arrivals import OrderGenerator
from sim_client.cli import app
from sim_client.fleet import generate_fleet
from sim_client.replay import close_dispatchers, run_replay
from sim_client.spec import ReplaySpec
from sim_client.transports import EmbeddedService

SHORT = BASELINE.replace(name="short", horizon_minutes=60.0)
TIMING = ("wall_s", "decide_ms_median", "decide_ms_p99")
runner = CliRunner()


def _figures(spec: ReplaySpec, **kw: object) -> dict[tuple[str, int], dict]:
    try:
        out = {(p, i): {k: v for k, v in r.to_dict().items() if k not in TIMING} for p, i, r in run_replay(spec, **kw)}  # type: ignore[arg-type]
    finally:
        close_dispatchers()
    return out


def test_one_embedded_service_serves_every_policy_with_the_direct_figures() -> None:
    """Two policies over two days on one shared embedded service give the direct transport's figures, one warehouse live
    at a time per policy."""
    from sim_client.policies import process_context

    spec = ReplaySpec(scenario=SHORT, policies=["hf-20", "myopic-ilp"], days=2, seed=4, transport="embedded")
    direct = _figures(ReplaySpec(scenario=SHORT, policies=["hf-20", "myopic-ilp"], days=2, seed=4, transport="direct"))
    seen_services: list[object] = []
    live_counts: list[int] = []
    results = {}
    try:
        for p, i, r in run_replay(spec):
            svc = process_context().embedded
            seen_services.append(svc)
            engines = svc.client.app.state.service.engines  # the embedded app's served warehouses
            live_counts.append(len(engines))
            results[(p, i)] = {k: v for k, v in r.to_dict().items() if k not in TIMING}
    finally:
        close_dispatchers()
    assert results == direct
    assert all(r["seen"] > 0 for r in results.values())
    assert len({id(s) for s in seen_services}) == 1  # one service for both policies and both days
    # each policy's previous day is deleted when its next day starts: never more than one day per policy
    assert max(live_counts) <= 2
    assert process_context().embedded is None  # closed with the dispatchers


def _short_file(tmp_path: Path) -> Path:
    p = tmp_path / "short.toml"
    p.write_text('preset = "baseline"\nname = "short"\nhorizon_minutes = 60.0\n')
    return p


def _per_day(payload: dict) -> dict[str, list[dict]]:
    return {
        p: [{k: v for k, v in d.items() if k not in TIMING} for d in s["per_day"]]
        for p, s in payload["policies"].items()
    }


def test_replay_on_a_local_ray_runtime_gives_the_serial_figures(tmp_path: Path) -> None:
    """`replay --ray` (a local Ray runtime, two day workers, embedded service) gives the serial replay's figures and
    records the runs."""
    import ray

    url = f"sqlite:///{tmp_path / 'results.db'}"
    args = [
        "replay",
        "--days",
        "2",
        "--policy",
        "hf-20,myopic-ilp",
        "--scenario",
        str(_short_file(tmp_path)),
        "--format",
        "json",
        "--seed",
        "2",
    ]
    serial = runner.invoke(app, [*args, "--no-db"])
    assert serial.exit_code == 0, serial.output
    on_ray = runner.invoke(app, [*args, "--ray", "--jobs", "2", "--db", url])
    assert on_ray.exit_code == 0, on_ray.output
    assert not ray.is_initialized()  # the runtime the command started is shut down
    a, b = json.loads(serial.stdout), json.loads(on_ray.stdout)
    assert _per_day(a) == _per_day(b)
    assert all(d["seen"] > 0 for days in _per_day(b).values() for d in days)
    runs = ResultsStore(url).list_runs()
    assert len(runs) == 2 and all(r["status"] == "finished" for r in runs)
    stored = ResultsStore(url).get_run(b["run_ids"]["hf-20"])
    assert stored is not None and stored["params"]["ray"] == "local"
    assert sorted(d["filled"] for d in stored["day_results"]) == sorted(
        d["filled"] for d in b["policies"]["hf-20"]["per_day"]
    )


@pytest.mark.parametrize(
    ("extra", "message"),
    [
        (["--ray", "--ray-address", "127.0.0.1:1"], "cannot reach Ray at 127.0.0.1:1"),
        (["--ray", "--ray-address", "nowhere"], "expected HOST:PORT"),
        (["--ray-address", "127.0.0.1:1"], "--ray-address needs --ray"),
    ],
)
def test_bad_ray_options_are_one_line_errors_and_record_nothing(tmp_path: Path, extra: list[str], message: str) -> None:
    """An unreachable or malformed Ray address is a one-line error with exit code 2, before any run is recorded."""
    url = f"sqlite:///{tmp_path / 'results.db'}"
    res = runner.invoke(app, ["replay", "--days", "1", "--policy", "hf-20", "--db", url, *extra])
    assert res.exit_code == 2, res.output
    assert message in res.output and "Traceback" not in res.output
    assert len(res.output.strip().splitlines()) == 1
    assert not (tmp_path / "results.db").exists() or ResultsStore(url).list_runs() == []


def test_every_epoch_stores_its_stream_message_and_only_a_subscriber_gets_it_queued() -> None:
    """Each epoch stores its stream summary whether anyone listens or not; a subscriber's queue gets the epoch's
    message, equal to the stored one."""
    with EmbeddedService() as svc:
        disp = svc.dispatcher("greedy")
        state = svc.client.app.state
        hub = state.hub
        wh = Warehouse.from_scenario(SHORT)
        epochs = OrderGenerator(SHORT, 1).day(0)
        fleet = generate_fleet(wh, 1, 0)
        disp.decide(EpochState(wh, 0, 0.0, tuple(fleet), tuple(epochs[0])))
        disp.decide(EpochState(wh, 1, 5.0, tuple(fleet), ()))
        sub = hub.subscribe(disp.warehouse_id)
        disp.decide(EpochState(wh, 2, 10.0, tuple(fleet), ()))
        msg = sub.queue.get_nowait()
        assert sub.queue.empty() and msg["type"] == "epoch" and msg["epoch"] == 2
        with state.service.sessions() as s:
            rows = repo.stream_epochs(s, warehouse_id=disp.warehouse_id, after=None, limit=10)
        assert [r.epoch for r in rows] == [0, 1, 2]
        assert all(len(r.summary["workers"]) == len(fleet) and "open_orders" in r.summary for r in rows)
        assert json.loads(json.dumps(msg)) == stored_message(rows[2])


def test_replay_command_collects_garbage_less_often_with_the_same_figures(monkeypatch: pytest.MonkeyPatch) -> None:
    """``sim_client replay`` runs the days with the replay's garbage-collector thresholds, and the figures equal a
    replay under Python's defaults."""
    import gc

    import sim_client.replay as replay

    spec = ReplaySpec(scenario=SHORT, policies=["hf-20"], days=1, seed=4, transport="direct")
    before = gc.get_threshold()
    seen: list[tuple[int, int, int]] = []
    orig = replay.run_replay

    def spy(*a: object, **kw: object):  # type: ignore[no-untyped-def]
        seen.append(gc.get_threshold())
        yield from orig(*a, **kw)  # type: ignore[arg-type]

    monkeypatch.setattr(replay, "run_replay", spy)  # the command imports it from sim_client.replay when it runs
    try:
        gc.set_threshold(700, 10, 10)
        default = _figures(spec)
        res = runner.invoke(
            app,
            [
                "replay",
                "--days",
                "1",
                "--seed",
                "4",
                "--policy",
                "hf-20",
                "--no-db",
                "--format",
                "json",
                "--transport",
                "direct",
            ],
        )
        assert res.exit_code == 0, res.output
        assert seen == [replay.REPLAY_GC_THRESHOLDS] and gc.get_threshold() == replay.REPLAY_GC_THRESHOLDS
        assert _figures(spec) == default
    finally:
        gc.set_threshold(*before)
