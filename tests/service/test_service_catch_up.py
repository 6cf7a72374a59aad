"""A replica whose copy is stale catches up by reading only what changed since its epoch, to exactly the committed
state."""

from __future__ import annotations

from typing import Any

import httpx
from service_helpers import API_KEY, warehouse_body

from app.db import service_repo as repo
from app.domain.params import BASELINE
from app.engine.core import restore_state
from app.engine.service import DispatchService, _record
from app.main import create_app
from app.settings import Settings
from sim_client.arrivals import OrderGenerator


def _bodies(n: int) -> list[dict[str, Any]]:
    day = OrderGenerator(BASELINE, 11).day(0)[120 : 120 + n]
    shift = 120 * BASELINE.epoch_minutes
    return [
        {
            "epoch": e,
            "time": e * BASELINE.epoch_minutes,
            "orders": [{"id": o.id, "node": o.node, "deadline": o.deadline - shift} for o in batch],
        }
        for e, batch in enumerate(day)
    ]


def _committed(service: DispatchService, wid: str) -> tuple[Any, dict[str, Any]]:
    """The warehouse's state read whole from the database (what a full reload gives)."""
    eng = service.engines[wid]
    with service.sessions() as s:
        row = repo.get_warehouse(s, warehouse_id=wid)
        assert row is not None
        state = restore_state(
            eng.config.fleet,
            repo.load_workers(s, warehouse_id=wid),
            [_record(o) for o in repo.load_orders(s, warehouse_id=wid)],
            row.last_epoch,
            row.last_time,
        )
    return state.workers, dict(state.orders)


async def test_epochs_alternated_between_two_apps_catch_up_by_delta_to_the_committed_state(settings: Settings) -> None:
    """Two apps on one database answer epochs in turn; each catch-up reads only the rows changed since its copy and
    equals a full reload."""
    apps = [create_app(settings), create_app(settings)]
    async with apps[0].router.lifespan_context(apps[0]), apps[1].router.lifespan_context(apps[1]):
        clients = [
            httpx.AsyncClient(
                transport=httpx.ASGITransport(app=a), base_url="http://test", headers={"X-API-Key": API_KEY}
            )
            for a in apps
        ]
        try:
            assert (await clients[0].post("/v1/warehouses", json=warehouse_body("cu", "myopic-ilp"))).status_code == 201
            for e, body in enumerate(_bodies(12)):
                i = e % 2
                r = await clients[i].post("/v1/warehouses/cu/epoch", json=body)
                assert r.status_code == 200, r.text
                other = apps[1 - i].state.service
                eng = await other.fresh("cu")  # the other app catches up with this epoch
                assert eng.state.last_epoch == e
                workers, orders = _committed(other, "cu")
                assert eng.state.workers == workers and dict(eng.state.orders) == orders, f"epoch {e}"
            kinds: dict[str, int] = {}
            for a in apps:
                for _, kind, n, _ in a.state.service.reloads.snapshot():
                    kinds[kind] = kinds.get(kind, 0) + n
            assert kinds.get("delta", 0) >= 10 and kinds.get("full", 0) <= 1, kinds
        finally:
            for c in clients:
                await c.aclose()
