"""One stream across replicas: a subscriber on any replica gets every epoch once, in order, and resumes with
``from_epoch``."""

from __future__ import annotations

import json
from collections.abc import Iterator
from contextlib import ExitStack
from pathlib import Path
from typing import Any

import httpx
import pytest
from ops_helpers import API_KEY, Replica, epoch_bodies, warehouse_body
from pg_helpers import PgServer
from websockets.exceptions import ConnectionClosed
from websockets.sync.client import ClientConnection, connect

from app.engine import limits as L


def _open(
    stack: ExitStack, replica: Replica, wid: str, from_epoch: int | str | None = None
) -> tuple[ClientConnection, dict[str, Any]]:
    """A WebSocket client on the replica's stream of ``wid`` (closed with ``stack``) and the hello it got."""
    query = f"api_key={API_KEY}" + ("" if from_epoch is None else f"&from_epoch={from_epoch}")
    ws = stack.enter_context(
        connect(f"ws://127.0.0.1:{replica.port}/v1/warehouses/{wid}/stream?{query}", open_timeout=30)
    )
    hello = json.loads(ws.recv(timeout=30))
    assert hello["type"] == "hello", hello
    return ws, hello


def _epochs(ws: ClientConnection, n: int) -> list[dict[str, Any]]:
    """The next ``n`` messages, each an epoch's."""
    out = [json.loads(ws.recv(timeout=30)) for _ in range(n)]
    assert all(m["type"] == "epoch" for m in out), out
    return out


def _quiet(ws: ClientConnection, seconds: float = 1.0) -> None:
    """Nothing more arrives within ``seconds`` (no repeat, no stray message)."""
    with pytest.raises(TimeoutError):
        ws.recv(timeout=seconds)


def _answer(msg: dict[str, Any]) -> dict[str, Any]:
    """A stream message without its stream-only parts: the epoch's answer."""
    return {k: v for k, v in msg.items() if k not in ("type", "summary")}


@pytest.fixture(scope="module")
def pg_replicas(pg_server: PgServer, tmp_path_factory: pytest.TempPathFactory) -> Iterator[tuple[Replica, Replica]]:
    """Replicas A and B (uvicorn) on one PostgreSQL database (deciding in threads: the stream is the serving
    process's)."""
    tmp = tmp_path_factory.mktemp("stream")
    url = pg_server.url("stream")
    started = [Replica(url, log=tmp / f"{name}.log", DISPATCH_DECISION_MODE="thread") for name in ("a", "b")]
    try:
        for r in started:
            r.launch()
        for r in started:
            r.wait_ready()
        yield started[0], started[1]
    finally:
        for r in started:
            r.stop()


@pytest.fixture(scope="module")
def sqlite_replica(tmp_path_factory: pytest.TempPathFactory) -> Iterator[Replica]:
    """One uvicorn process on a SQLite file (deciding in threads)."""
    tmp = tmp_path_factory.mktemp("stream-sqlite")
    r = Replica(f"sqlite:///{tmp / 'dispatch.db'}", log=tmp / "server.log", DISPATCH_DECISION_MODE="thread").start()
    try:
        yield r
    finally:
        r.stop()


def test_a_subscriber_on_one_replica_gets_the_other_replicas_epochs_and_resumes_without_gaps(
    pg_replicas: tuple[Replica, Replica],
) -> None:
    """Epochs alternated between replicas A and B reach subscribers on both, in order, once; a reconnect with from_epoch
    gets the rest, no gap, no repeat."""
    a, b = pg_replicas
    bodies = epoch_bodies(18, 7)
    with a.client() as ca, b.client() as cb, ExitStack() as stack:
        assert ca.post("/v1/warehouses", json=warehouse_body("alt", "myopic-ilp", humans=3, agvs=3)).status_code == 201
        on_a, hello_a = _open(stack, a, "alt")
        on_b, hello_b = _open(stack, b, "alt")  # B never saw the warehouse: it reads it from the database
        assert hello_a["last_epoch"] is None and hello_b["last_epoch"] is None
        answers: list[dict[str, Any]] = []

        def post(e: int) -> None:
            r = (ca, cb)[e % 2].post("/v1/warehouses/alt/epoch", json=bodies[e])
            assert r.status_code == 200, r.text
            answers.append(r.json())

        for e in range(10):
            post(e)
        got_a, got_b = _epochs(on_a, 10), _epochs(on_b, 10)
        assert [m["epoch"] for m in got_b] == list(range(10))
        assert got_a == got_b  # the same messages on both replicas, whichever answered
        assert [_answer(m) for m in got_b] == answers
        assert all(len(m["summary"]["workers"]) == 6 for m in got_b)
        on_b.close()  # the subscriber on B goes away after epoch 9 ...
        for e in range(10, 15):  # ... while both replicas answer five more
            post(e)
        assert [m["epoch"] for m in _epochs(on_a, 5)] == list(range(10, 15))
        again, hello = _open(stack, b, "alt", from_epoch=10)  # ... and comes back asking for what it missed
        assert hello["from_epoch"] == 10 and hello["last_epoch"] == 14
        missed = _epochs(again, 5)
        assert [m["epoch"] for m in missed] == list(range(10, 15))
        assert [_answer(m) for m in missed] == answers[10:15]
        for e in range(15, 18):  # then the live epochs follow the stored ones
            post(e)
        live = _epochs(again, 3)
        assert [m["epoch"] for m in live] == [15, 16, 17]
        assert [m["epoch"] for m in _epochs(on_a, 3)] == [15, 16, 17]
        _quiet(again)
        _quiet(on_a, 0.2)
        whole, _ = _open(stack, a, "alt", from_epoch=0)  # the whole day from the store, equal to what was sent live
        assert _epochs(whole, 18) == got_b + missed + live
        _quiet(whole, 0.5)
        assert cb.delete("/v1/warehouses/alt").status_code == 204  # deleted on B: the stream on A ends too
        with pytest.raises(ConnectionClosed) as closed:
            on_a.recv(timeout=10)
        assert closed.value.rcvd is not None and closed.value.rcvd.code == 1001


def test_resume_from_an_epoch_index_on_sqlite(sqlite_replica: Replica) -> None:
    """One process on SQLite: a subscriber that reconnects with from_epoch gets the stored epochs it missed, then the
    live ones, each once."""
    bodies = epoch_bodies(9, 8)
    with sqlite_replica.client() as c, ExitStack() as stack:
        assert c.post("/v1/warehouses", json=warehouse_body("one", "myopic-ilp")).status_code == 201
        ws, _ = _open(stack, sqlite_replica, "one")
        answers = []
        for e in range(9):
            if e == 4:
                assert [m["epoch"] for m in _epochs(ws, 4)] == [0, 1, 2, 3]
                ws.close()
            if e == 7:
                ws, hello = _open(stack, sqlite_replica, "one", from_epoch=4)
                assert hello["last_epoch"] == 6
            r = c.post("/v1/warehouses/one/epoch", json=bodies[e])
            assert r.status_code == 200, r.text
            answers.append(r.json())
        got = _epochs(ws, 5)
        assert [m["epoch"] for m in got] == [4, 5, 6, 7, 8]
        assert [_answer(m) for m in got] == answers[4:]
        _quiet(ws)
        beyond, _ = _open(
            stack, sqlite_replica, "one", from_epoch=50
        )  # an index not reached yet: only epochs from there on
        _quiet(beyond, 0.5)


@pytest.mark.parametrize("value", ["abc", "-1", "1.5", "", str(L.MAX_EPOCH + 1)])
def test_a_bad_from_epoch_closes_the_stream_with_4422(sqlite_replica: Replica, value: str) -> None:
    """A from_epoch that is not an epoch index closes the socket with code 4422 and a reason naming from_epoch."""
    with sqlite_replica.client() as c:
        c.post("/v1/warehouses", json=warehouse_body("bad", "greedy"))
    url = f"ws://127.0.0.1:{sqlite_replica.port}/v1/warehouses/bad/stream?api_key={API_KEY}&from_epoch={value}"
    with connect(url, open_timeout=30) as ws, pytest.raises(ConnectionClosed) as closed:
        ws.recv(timeout=10)
    assert closed.value.rcvd is not None and closed.value.rcvd.code == 4422
    assert "from_epoch" in closed.value.rcvd.reason
    assert httpx.get(f"{sqlite_replica.url}/healthz").status_code == 200


def test_the_stream_log_survives_a_restart(sqlite_replica: Replica, tmp_path: Path) -> None:
    """A restarted process serves the epochs answered before the restart from the store, equal to what was sent live."""
    url = sqlite_replica.env["DISPATCH_DATABASE_URL"].replace("dispatch.db", "restart.db")
    r = Replica(url, log=tmp_path / "r.log", DISPATCH_DECISION_MODE="thread").start()
    try:
        with r.client() as c, ExitStack() as stack:
            assert c.post("/v1/warehouses", json=warehouse_body("rs", "greedy")).status_code == 201
            ws, _ = _open(stack, r, "rs")
            for body in epoch_bodies(3, 9):
                assert c.post("/v1/warehouses/rs/epoch", json=body).status_code == 200
            live = _epochs(ws, 3)
            ws.close()
        r.stop()
        r.start()
        with ExitStack() as stack:
            again, hello = _open(stack, r, "rs", from_epoch=0)
            assert hello["last_epoch"] == 2
            assert _epochs(again, 3) == live
    finally:
        r.stop()


def test_a_fleet_change_on_one_replica_reaches_the_other_replicas_stream_and_epochs(
    pg_replicas: tuple[Replica, Replica],
) -> None:
    """A worker added on replica A reaches a subscriber on B as the same fleet message as on A, in order with the
    epochs, and B decides with it."""
    a, b = pg_replicas
    bodies = epoch_bodies(4, 12)
    with a.client() as ca, b.client() as cb, ExitStack() as stack:
        assert ca.post("/v1/warehouses", json=warehouse_body("fl", "myopic-ilp")).status_code == 201
        on_b, _ = _open(stack, b, "fl")
        on_a, _ = _open(stack, a, "fl")
        assert cb.post("/v1/warehouses/fl/epoch", json=bodies[0]).status_code == 200
        assert ca.post("/v1/warehouses/fl/epoch", json=bodies[1]).status_code == 200
        r = ca.put("/v1/warehouses/fl/workers/a9", json={"kind": "agv", "node": 45, "capacity": 2, "battery": 80.0})
        assert r.status_code == 201, r.text
        answers = [cb.post("/v1/warehouses/fl/epoch", json=body).json() for body in bodies[2:]]  # B read the new fleet
        assert all("a9" in {d["worker_id"] for d in ans["decisions"]} for ans in answers)
        got = [json.loads(on_b.recv(timeout=30)) for _ in range(5)]
        assert [m["type"] for m in got] == ["epoch", "epoch", "fleet", "epoch", "epoch"]
        assert [m["epoch"] for m in got if m["type"] == "epoch"] == [0, 1, 2, 3]
        assert got[2]["worker_id"] == "a9" and "a9" in {w["id"] for w in got[2]["fleet"]}
        assert [_answer(m) for m in got[3:]] == answers
        assert [
            json.loads(on_a.recv(timeout=30)) for _ in range(5)
        ] == got  # the change sent live on A, read back on B: the same
        _quiet(on_b, 0.5)
