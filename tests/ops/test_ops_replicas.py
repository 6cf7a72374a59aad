"""Two uvicorn replicas on one PostgreSQL database give exactly the answers of one process, even when one is killed."""

from __future__ import annotations

import threading
import time
from collections.abc import Iterator
from typing import Any

import httpx
import psycopg
import pytest
from ops_helpers import Replica, epoch_bodies, warehouse_body
from pg_helpers import PgServer
from prometheus_client.parser import text_string_to_metric_families
from sqlalchemy.engine import make_url

EPOCHS = 14


def _same(answer: dict[str, Any]) -> dict[str, Any]:
    """An answer without its timing (the only part that may differ between processes)."""
    return {**answer, "solve": {k: v for k, v in answer["solve"].items() if k != "solve_ms"}}


def _reloads(client: httpx.Client, warehouse_id: str) -> dict[str, float]:
    """A replica's catch-ups with the other's commits for one warehouse, by kind (its /metrics)."""
    out = {}
    for fam in text_string_to_metric_families(client.get("/metrics").text):
        if fam.name == "dispatch_state_reloads":
            out.update(
                {
                    s.labels["kind"]: s.value
                    for s in fam.samples
                    if s.labels.get("warehouse") == warehouse_id and s.name.endswith("_total")
                }
            )
    return out


def _conninfo(url: str) -> str:
    u = make_url(url)
    return f"host={u.host} port={u.port} user={u.username} dbname={u.database}"


@pytest.fixture(scope="module")
def replicas(
    pg_server: PgServer, tmp_path_factory: pytest.TempPathFactory
) -> Iterator[tuple[Replica, Replica, Replica, str]]:
    """Replicas A and B on one database, and R, a single process on another database (the reference).

    Shared by this module's tests (each uses its own warehouse); the kill test comes last."""
    tmp_path = tmp_path_factory.mktemp("replicas")
    shared, reference = pg_server.url("replicas"), pg_server.url("single")
    started = [
        Replica(url, log=tmp_path / f"{name}.log") for name, url in (("a", shared), ("b", shared), ("r", reference))
    ]
    try:
        for r in started:
            r.launch()
        for r in started:
            r.wait_ready()
        yield started[0], started[1], started[2], shared
    finally:
        for r in started:
            r.terminate()
        for r in started:
            r.stop()


def test_two_replicas_alternately_answer_as_one_process(replicas: tuple[Replica, Replica, Replica, str]) -> None:
    """Epochs alternated between two replicas give one process's answers; retries, races and deletes agree across
    them."""
    a, b, r, _ = replicas
    bodies = epoch_bodies(EPOCHS, 5)
    with a.client() as ca, b.client() as cb, r.client() as cr:
        body = warehouse_body("dc", "myopic-ilp", humans=5, agvs=5)
        assert ca.post("/v1/warehouses", json=body).status_code == 201
        assert cr.post("/v1/warehouses", json=body).status_code == 201
        assert cb.post("/v1/warehouses", json=body).status_code == 409  # created on A: B sees it in the database
        assert [w["id"] for w in cb.get("/v1/warehouses").json()["items"]] == ["dc"]
        for e, ep in enumerate(bodies[:-1]):
            replica = (ca, cb)[e % 2]
            got, want = replica.post("/v1/warehouses/dc/epoch", json=ep), cr.post("/v1/warehouses/dc/epoch", json=ep)
            assert got.status_code == want.status_code == 200, got.text
            assert got.headers["Idempotent-Replayed"] == "false"
            assert _same(got.json()) == _same(want.json()), f"epoch {e} differs from the single process"
        # each replica caught up with the other's epochs by reading only what changed (its decision worker too)
        for c in (ca, cb):
            reloads = _reloads(c, "dc")
            assert (
                reloads.get("delta", 0) >= (EPOCHS - 1) // 2 - 1
                and reloads.get("worker-delta", 0) >= (EPOCHS - 1) // 2 - 1
            ), reloads
            assert reloads.get("full", 0) <= 1 and reloads.get("worker", 0) <= 1, (
                reloads
            )  # B's copy of epoch None: whole
        last = bodies[-2]
        for c in (ca, cb):  # a retry of the last epoch on either replica gets the stored answer
            again = c.post("/v1/warehouses/dc/epoch", json=last)
            assert again.status_code == 200 and again.headers["Idempotent-Replayed"] == "true"
        assert cb.post("/v1/warehouses/dc/epoch", json={**last, "orders": []}).status_code == 409
        # the same new epoch sent to both replicas at once: one decides, the other replays its answer
        results: dict[str, httpx.Response] = {}
        threads = [
            threading.Thread(
                target=lambda n=n, c=c: results.update({n: c.post("/v1/warehouses/dc/epoch", json=bodies[-1])})
            )
            for n, c in (("a", ca), ("b", cb))
        ]
        for t in threads:
            t.start()
        for t in threads:
            t.join(60)
        want = cr.post("/v1/warehouses/dc/epoch", json=bodies[-1]).json()
        assert sorted(x.headers["Idempotent-Replayed"] for x in results.values()) == ["false", "true"]
        assert _same(results["a"].json()) == _same(results["b"].json()) == _same(want)
        state = cr.get("/v1/warehouses/dc/state").json()
        assert ca.get("/v1/warehouses/dc/state").json() == cb.get("/v1/warehouses/dc/state").json() == state
        epochs = cb.get("/v1/warehouses/dc/epochs", params={"limit": 100}).json()
        assert [x["epoch"] for x in epochs["items"]] == list(range(EPOCHS))
        assert cb.delete("/v1/warehouses/dc").status_code == 204
        assert ca.get("/v1/warehouses/dc/state").status_code == 404
        assert (
            ca.post("/v1/warehouses/dc/epoch", json={**bodies[-1], "epoch": EPOCHS, "time": 999.0}).status_code == 404
        )


def test_a_replica_killed_mid_epoch_leaves_nothing_and_the_other_answers(
    replicas: tuple[Replica, Replica, Replica, str],
) -> None:
    """SIGKILL of a replica inside its epoch's transaction writes nothing; the other replica answers it as one process
    would."""
    a, b, r, shared = replicas
    bodies = epoch_bodies(8, 5)
    k = 5
    with a.client() as ca, b.client() as cb, r.client() as cr:
        body = warehouse_body("k", "myopic-ilp", humans=5, agvs=5)
        assert (
            ca.post("/v1/warehouses", json=body).status_code == 201
            and cr.post("/v1/warehouses", json=body).status_code == 201
        )
        for e in range(k):
            assert (ca, cb)[e % 2].post("/v1/warehouses/k/epoch", json=bodies[e]).status_code == 200
            assert cr.post("/v1/warehouses/k/epoch", json=bodies[e]).status_code == 200
        with psycopg.connect(_conninfo(shared)) as blocker:
            # An uncommitted row with epoch k's key: A's insert of epoch k waits on it, after A has locked
            # the warehouse and decided, inside its transaction.
            blocker.execute(
                "INSERT INTO service_epochs (warehouse_id, epoch, time, request_hash, request, response, new_orders,"
                " assigned_orders, agvs_charging, solve_ms, fallback, created_at)"
                " VALUES ('k', %s, 0, 'x', '{}', '{}', 0, 0, 0, 0, false, now())",
                (k,),
            )
            outcome: dict[str, Any] = {}

            def post_to_a() -> None:
                try:
                    outcome["a"] = ca.post("/v1/warehouses/k/epoch", json=bodies[k], timeout=30)
                except httpx.HTTPError as exc:
                    outcome["a"] = exc

            t = threading.Thread(target=post_to_a)
            t.start()
            deadline = time.monotonic() + 30
            with psycopg.connect(_conninfo(shared), autocommit=True) as watcher:
                while time.monotonic() < deadline:
                    waiting = watcher.execute(
                        "SELECT count(*) FROM pg_stat_activity WHERE datname = current_database()"
                        " AND wait_event_type = 'Lock' AND query ILIKE 'INSERT INTO service_epochs%%'"
                    ).fetchone()
                    if waiting and waiting[0] >= 1:
                        break
                    time.sleep(0.05)
                else:
                    pytest.fail("replica A never reached its epoch's insert")
            a.kill()
            blocker.rollback()
        t.join(30)
        assert isinstance(outcome["a"], httpx.HTTPError)  # A died without answering
        with psycopg.connect(_conninfo(shared), autocommit=True) as check:
            for _ in range(100):  # A's backend notices its dead client and rolls back
                held = check.execute(
                    "SELECT count(*) FROM pg_stat_activity WHERE datname = current_database() AND state LIKE 'idle in "
                    "transaction%%'"
                ).fetchone()
                if held and held[0] == 0:
                    break
                time.sleep(0.1)
            assert check.execute("SELECT count(*) FROM service_epochs WHERE warehouse_id = 'k'").fetchone() == (k,)
            assert check.execute("SELECT last_epoch FROM service_warehouses WHERE id = 'k'").fetchone() == (k - 1,)
        for e in range(k, len(bodies)):  # B takes over: the retry of epoch k and the rest of the day
            got, want = (
                cb.post("/v1/warehouses/k/epoch", json=bodies[e]),
                cr.post("/v1/warehouses/k/epoch", json=bodies[e]),
            )
            assert got.status_code == 200 and got.headers["Idempotent-Replayed"] == "false", got.text
            assert _same(got.json()) == _same(want.json()), f"epoch {e} differs from the single process"
        assert cb.get("/v1/warehouses/k/state").json() == cr.get("/v1/warehouses/k/state").json()
