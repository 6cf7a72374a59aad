"""The service as deployed: uvicorn in a subprocess, a real WebSocket client, transports, SIGKILL + restart."""

from __future__ import annotations

import asyncio
import json
import threading
import time
from dataclasses import dataclass

import httpx
import pytest
import typer
import websockets
from service_helpers import API_KEY, Server, warehouse_body
from typer.testing import CliRunner
from websockets.exceptions import InvalidStatus

from app.api.hub import StreamHub
from app.domain.params import BASELINE
from app.domain.warehouse import Warehouse
from app.policies.base import Decision, EpochState
from app.policies.registry import make_policy
from sim_client.arrivals import OrderGenerator
from sim_client.fleet import generate_fleet
from sim_client.simulator import simulate_day
from sim_client.transports import make_dispatcher
from sim_client.watch_cli import watch

SHORT = BASELINE.replace(name="short", horizon_minutes=60.0)
TIMING = ("wall_s", "decide_ms_median", "decide_ms_p99")


def day_figures(policy, day: int = 0, seed: int = 3) -> dict:
    wh = Warehouse.from_scenario(SHORT)
    res = simulate_day(
        wh, policy, OrderGenerator(SHORT, seed).day(day), generate_fleet(wh, seed, day), day=day
    ).to_dict()
    return {k: v for k, v in res.items() if k not in TIMING}


def test_uvicorn_serves_http_and_the_websocket_stream(server: Server) -> None:
    """Under uvicorn, a real WebSocket client receives each epoch's decisions; a missing or wrong key is refused."""
    with httpx.Client(base_url=server.url, headers={"X-API-Key": API_KEY}) as c:
        assert c.post("/v1/warehouses", json=warehouse_body(policy="greedy")).status_code == 201

        async def listen() -> list[dict]:
            uri = f"ws://127.0.0.1:{server.port}/v1/warehouses/w1/stream"
            for headers in ({}, {"X-API-Key": "wrong"}):
                with pytest.raises(InvalidStatus):
                    async with websockets.connect(uri, additional_headers=headers):
                        pass
            got = []
            async with websockets.connect(f"{uri}?api_key={API_KEY}") as ws:
                got.append(json.loads(await ws.recv()))
                for e in range(3):
                    await asyncio.to_thread(
                        c.post,
                        "/v1/warehouses/w1/epoch",
                        json={"epoch": e, "time": 5.0 * e, "orders": [{"id": f"o{e}", "node": 33}]},
                    )
                    got.append(json.loads(await asyncio.wait_for(ws.recv(), 10)))
            return got

        msgs = asyncio.run(listen())
    assert msgs[0]["type"] == "hello"
    assert [m["epoch"] for m in msgs[1:]] == [0, 1, 2]
    assert all(len(m["decisions"]) == 4 and "summary" in m for m in msgs[1:])


def test_watch_prints_the_stream(server: Server) -> None:
    """`sim_client watch URL` prints one line per epoch of the live stream."""
    cli = typer.Typer()
    cli.command()(watch)
    with httpx.Client(base_url=server.url, headers={"X-API-Key": API_KEY}) as c:
        c.post("/v1/warehouses", json=warehouse_body("watched", policy="greedy"))
        result = {}
        url = f"{server.url}/v1/warehouses/watched/stream"
        t = threading.Thread(
            target=lambda: result.update(r=CliRunner().invoke(cli, [url, "--api-key", API_KEY, "--count", "1"]))
        )
        t.start()
        time.sleep(1.0)
        c.post("/v1/warehouses/watched/epoch", json={"epoch": 0, "time": 0, "orders": [{"id": "o", "node": 33}]})
        t.join(20)
    out = result["r"].output
    assert result["r"].exit_code == 0, out
    assert "connected to watched" in out and "epoch    0" in out and "assigned   1" in out


async def test_a_slow_subscriber_never_blocks_publishing() -> None:
    """A subscriber that never reads gets a bounded queue whose oldest messages are dropped; publishing never waits."""
    hub = StreamHub(maxsize=4)
    stuck = hub.subscribe("w")
    live = hub.subscribe("w")
    # publish is synchronous: were it to wait for the stuck reader, this loop would never end
    for i in range(1000):
        hub.publish("w", {"epoch": i})
        if i % 10 == 0:
            while not live.queue.empty():
                live.queue.get_nowait()
    assert stuck.queue.qsize() == 4 and stuck.dropped == 996
    assert [stuck.queue.get_nowait()["epoch"] for _ in range(4)] == [996, 997, 998, 999]


def test_embedded_and_http_give_the_direct_policys_figures(server: Server) -> None:
    """The same seeded short day gives identical figures with the policy called directly, embedded and over HTTP."""
    direct = day_figures(make_policy("myopic-ilp"))
    with make_dispatcher("myopic-ilp", "embedded") as emb:
        embedded = day_figures(emb)
    with make_dispatcher("myopic-ilp", "http", server.url, api_key=API_KEY) as http:
        over_http = day_figures(http)
        assert len(http.latencies_ms) == SHORT.epochs
    assert direct["seen"] > 0 and direct["filled"] > 0
    assert direct == embedded == over_http


@dataclass
class KillAt:
    """A dispatcher wrapper that SIGKILLs the server between two epochs and restarts it on the same database."""

    inner: object
    server: Server
    at: int
    name: str = "kill"
    replayed: bool | None = None

    def decide(self, state: EpochState) -> Decision:
        if state.epoch == self.at:
            last_body = self.inner.last_body  # type: ignore[attr-defined]
            self.server.kill()
            self.server.start()
            # a retry of the last answered epoch after the restart gets the stored answer
            r = self.inner.client.post(f"/v1/warehouses/{self.inner.warehouse_id}/epoch", json=last_body)  # type: ignore[attr-defined]
            self.replayed = r.headers.get("Idempotent-Replayed") == "true" and r.status_code == 200
        d = self.inner.decide(state)  # type: ignore[attr-defined]
        self.inner.last_body = self.inner.epoch_body_sent  # type: ignore[attr-defined]
        return d


def test_sigkill_between_epochs_then_restart_continues_the_day(tmp_path) -> None:
    """SIGKILL between two epochs, restart on the same database: the day goes on with the same figures, no order lost or
    assigned twice."""
    direct = day_figures(make_policy("hf-20"))
    srv = Server(tmp_path / "restart.db").start()
    try:
        disp = make_dispatcher("hf-20", "http", srv.url, api_key=API_KEY)
        original = disp.epoch_body

        def remember(state: EpochState) -> dict:
            body = original(state)
            disp.epoch_body_sent = body  # type: ignore[attr-defined]
            return body

        disp.epoch_body = remember  # type: ignore[method-assign]
        killer = KillAt(disp, srv, at=6)
        after = day_figures(killer)
        with httpx.Client(base_url=srv.url, headers={"X-API-Key": API_KEY}) as c:
            m = c.get(f"/v1/warehouses/{disp.warehouse_id}/metrics").json()
            epochs = c.get(f"/v1/warehouses/{disp.warehouse_id}/epochs", params={"limit": 500}).json()
        disp.close()
    finally:
        srv.stop()
    assert killer.replayed is True
    assert after == direct
    assert epochs["total"] == SHORT.epochs
    assert m["orders_seen"] == direct["seen"] and m["orders_assigned"] == direct["accepted"]
