"""Decisions in worker processes (``DISPATCH_DECISION_MODE=process``): real uvicorn, real HTTP, real signals."""

from __future__ import annotations

import os
import signal
import threading
import time
from pathlib import Path
from typing import Any

import httpx
import pytest
from service_helpers import API_KEY, Server, warehouse_body

from app.engine.config import build_config
from app.engine.core import EpochInput, OrderIn, PolicyBox, WarehouseEngine
from app.engine.workers import DecisionWorkers
from app.policies.registry import make_policy
from app.settings import Settings


def _stat(pid: int) -> tuple[int, str]:
    """(parent pid, command line) of a live process."""
    with open(f"/proc/{pid}/stat") as f:
        ppid = int(f.read().rsplit(")", 1)[1].split()[1])
    with open(f"/proc/{pid}/cmdline", "rb") as f:
        return ppid, f.read().replace(b"\0", b" ").decode(errors="replace")


def alive(pid: int) -> bool:
    """Whether ``pid`` is a live process (not gone, not a zombie awaiting its parent)."""
    try:
        with open(f"/proc/{pid}/stat") as f:
            return f.read().rsplit(")", 1)[1].split()[0] != "Z"
    except OSError:
        return False


def worker_pids(server_pid: int) -> list[int]:
    """The decision workers of a server: the processes its forkserver forked (grandchildren of the server)."""
    procs: dict[int, tuple[int, str]] = {}
    for d in os.listdir("/proc"):
        if d.isdigit():
            try:
                procs[int(d)] = _stat(int(d))
            except OSError:
                continue
    forkservers = {p for p, (pp, cmd) in procs.items() if pp == server_pid and "forkserver" in cmd}
    return sorted(p for p, (pp, _) in procs.items() if pp in forkservers)


def wait_for(cond: Any, timeout: float = 60.0) -> Any:
    deadline = time.monotonic() + timeout
    while time.monotonic() < deadline:
        got = cond()
        if got:
            return got
        time.sleep(0.1)
    raise AssertionError("condition not met in time")


def epoch_body(e: int) -> dict[str, Any]:
    return {"epoch": e, "time": 5.0 * e, "orders": [{"id": f"o{e}-{k}", "node": 33 + 11 * k} for k in range(3)]}


def decisions(answer: dict[str, Any]) -> list[dict[str, Any]]:
    return answer["decisions"]


@pytest.fixture
def proc_server(tmp_path: Path) -> Any:
    srv = Server(tmp_path / "dispatch.db", DISPATCH_DECISION_MODE="process", DISPATCH_DECISION_PROCESSES="1").start()
    try:
        yield srv
    finally:
        srv.stop()


def test_healthz_answers_while_a_decision_is_stopped_in_its_worker_and_epochs_stay_in_order(
    proc_server: Server,
) -> None:
    """With the only decision worker stopped (SIGSTOP) mid-epoch, /healthz and reads answer, the warehouse's next
    epoch waits its turn, after SIGCONT both epochs are answered in order, and the worker ends with the service
    (SIGTERM)."""
    assert proc_server.proc is not None
    with httpx.Client(base_url=proc_server.url, headers={"X-API-Key": API_KEY}, timeout=60) as c:
        assert c.post("/v1/warehouses", json=warehouse_body(policy="greedy")).status_code == 201
        assert c.post("/v1/warehouses/w1/epoch", json=epoch_body(0)).status_code == 200
        (worker,) = wait_for(lambda: worker_pids(proc_server.proc.pid))
        answers: dict[int, httpx.Response] = {}

        def post(e: int) -> None:
            with httpx.Client(base_url=proc_server.url, headers={"X-API-Key": API_KEY}, timeout=60) as own:
                answers[e] = own.post("/v1/warehouses/w1/epoch", json=epoch_body(e))

        os.kill(worker, signal.SIGSTOP)
        try:
            first = threading.Thread(target=post, args=(1,))
            first.start()
            time.sleep(0.5)  # epoch 1 reaches the worker first
            second = threading.Thread(target=post, args=(2,))
            second.start()
            for _ in range(5):
                assert c.get("/healthz", timeout=5).json() == {"status": "ok"}
            assert c.get("/v1/warehouses/w1", timeout=5).json()["last_epoch"] == 0
            assert first.is_alive() and second.is_alive() and not answers  # both wait for the stopped worker
        finally:
            os.kill(worker, signal.SIGCONT)
        first.join(60)
        second.join(60)
        assert answers[1].status_code == 200 and answers[2].status_code == 200, (answers[1].text, answers[2].text)
        page = c.get("/v1/warehouses/w1/epochs").json()
        assert [e["epoch"] for e in page["items"]] == [0, 1, 2]
    proc_server.stop()  # SIGTERM: the service shuts its worker down with it
    wait_for(lambda: not alive(worker), timeout=30)


def test_a_killed_worker_loses_no_epoch_and_answers_as_threads_do(proc_server: Server, tmp_path: Path) -> None:
    """A worker SIGKILLed while it decides an epoch loses nothing: the epoch is redone in a fresh worker and every
    answer (before and after the crash) equals the threaded service's, with no fallback."""
    assert proc_server.proc is not None
    reference = Server(tmp_path / "threads.db", DISPATCH_DECISION_MODE="thread").start()
    try:
        with (
            httpx.Client(base_url=proc_server.url, headers={"X-API-Key": API_KEY}, timeout=60) as c,
            httpx.Client(base_url=reference.url, headers={"X-API-Key": API_KEY}, timeout=60) as ref,
        ):
            for cl in (c, ref):
                assert cl.post("/v1/warehouses", json=warehouse_body(policy="myopic-ilp")).status_code == 201
            got, want = [], []
            for e in range(4):
                if e == 2:  # stop the worker, send the epoch, kill the worker while it holds it
                    (worker,) = wait_for(lambda: worker_pids(proc_server.proc.pid))
                    os.kill(worker, signal.SIGSTOP)
                    out: dict[str, httpx.Response] = {}

                    def post(out: dict[str, httpx.Response] = out) -> None:
                        out["r"] = c.post("/v1/warehouses/w1/epoch", json=epoch_body(2))

                    t = threading.Thread(target=post)
                    t.start()
                    time.sleep(0.5)
                    os.kill(worker, signal.SIGKILL)
                    t.join(60)
                    r = out["r"]
                else:
                    r = c.post("/v1/warehouses/w1/epoch", json=epoch_body(e))
                assert r.status_code == 200, r.text
                got.append(r.json())
                want.append(ref.post("/v1/warehouses/w1/epoch", json=epoch_body(e)).json())
            assert [decisions(a) for a in got] == [decisions(a) for a in want]
            assert not any(a["solve"]["fallback"] for a in got)
            assert worker not in worker_pids(proc_server.proc.pid)
    finally:
        reference.stop()


def test_workers_exit_when_the_service_is_killed(tmp_path: Path) -> None:
    """A SIGKILLed service (no shutdown runs) leaves no decision worker behind: both exit on their own."""
    srv = Server(tmp_path / "dispatch.db", DISPATCH_DECISION_MODE="process", DISPATCH_DECISION_PROCESSES="2").start()
    assert srv.proc is not None
    try:
        pids = worker_pids(srv.proc.pid)
        assert len(pids) == 2  # started before /readyz said ready
        srv.kill()
        wait_for(lambda: not any(alive(p) for p in pids), timeout=30)
    finally:
        srv.stop()


def _start_worker_then_wait(service: int) -> None:
    """A decision worker's start for ``service``, then waiting for work as a pool worker would."""
    from app.engine import workers

    workers._init(Settings(api_key=API_KEY), 0, service)
    time.sleep(60)


def test_a_worker_starting_after_the_service_died_exits_at_once() -> None:
    """A worker whose service is already gone when it starts (killed during start-up, before any watch) exits instead of
    lingering."""
    import multiprocessing

    ctx = multiprocessing.get_context("fork")
    gone = ctx.Process(target=time.sleep, args=(0,))
    gone.start()
    gone.join()
    assert gone.pid is not None and not alive(gone.pid)
    child = ctx.Process(target=_start_worker_then_wait, args=(gone.pid,))
    child.start()
    try:
        child.join(timeout=20)
        assert child.exitcode == 0, "the worker did not exit on its own"
    finally:
        child.kill()
        child.join()


def _engine(policy: str = "myopic-ilp") -> WarehouseEngine:
    cfg = build_config(warehouse_body(policy=policy))
    return WarehouseEngine(cfg, PolicyBox(make_policy(policy)))


def _inp(e: int) -> EpochInput:
    return EpochInput(e, 5.0 * e, tuple(OrderIn(f"o{e}-{k}", 33 + 11 * k) for k in range(3)))


def _plain(result: Any) -> Any:
    answer = {k: v for k, v in result.response.items() if k != "solve"}
    return answer, result.state.workers, dict(result.state.orders), result.new_orders, result.changed_orders


def test_a_worker_steps_as_the_engine_does_from_whichever_committed_state_it_is_given(tmp_path: Path) -> None:
    """A worker's step equals the in-process engine's (answer, workers, orders), after a commit, after a commit that
    failed (the same epoch again from the old state) and from a state it never saw (another replica's)."""
    settings = Settings(database_url=f"sqlite:///{tmp_path / 'x.db'}", api_key=API_KEY)
    workers = DecisionWorkers(settings, 1)
    try:
        local, remote = _engine(), _engine()
        for e in range(3):
            want = local.step(_inp(e))
            got, encoded = workers.step(remote, ("t0", remote.state.last_epoch), _inp(e), False)
            assert _plain(got) == _plain(want)
            assert encoded.startswith(b'{"warehouse_id":"w1"')
            again, _ = workers.step(remote, ("t0", remote.state.last_epoch), _inp(e), False)  # the commit failed: redo
            assert _plain(again) == _plain(want)
            local.state = want.state
            remote.state = got.state  # committed
        # a state the worker never computed (another replica answered epochs 3 and 4)
        for e in (3, 4):
            local.state = local.step(_inp(e)).state
        remote.state = local.state
        got, _ = workers.step(remote, ("t0", 4), _inp(5), False)
        assert _plain(got) == _plain(local.step(_inp(5)))
        # the same id created anew (another created_at): the worker rebuilds the warehouse
        fresh_local, fresh_remote = _engine(), _engine()
        got, _ = workers.step(fresh_remote, ("t1", None), _inp(0), False)
        assert _plain(got) == _plain(fresh_local.step(_inp(0)))
        pids = workers.pids()
        assert len(pids) == 1
    finally:
        workers.close()
    assert not alive(pids[0])


def test_auto_mode_decides_in_processes_when_served_and_in_threads_when_embedded() -> None:
    """DISPATCH_DECISION_MODE=auto is process mode under uvicorn and thread mode in-process; an explicit mode wins, and
    the worker count defaults to the cores, at most the decision threads."""
    base = Settings(api_key=API_KEY)
    assert base.resolved_decision_mode(served=True) == "process"
    assert base.resolved_decision_mode(served=False) == "thread"
    assert Settings(api_key=API_KEY, decision_mode="thread").resolved_decision_mode(served=True) == "thread"
    assert Settings(api_key=API_KEY, decision_mode="process").resolved_decision_mode(served=False) == "process"
    assert Settings(api_key=API_KEY, decision_threads=1).resolved_decision_processes() == 1
    assert Settings(api_key=API_KEY, decision_processes=3, decision_threads=1).resolved_decision_processes() == 3
    assert 1 <= base.resolved_decision_processes() <= min(os.cpu_count() or 1, base.decision_threads)
