"""The HTTP API against the real app and a real SQLite file (httpx AsyncClient on ASGITransport)."""

from __future__ import annotations

import httpx
import pytest
from service_helpers import API_KEY, fleet, make_settings, warehouse_body
from sqlalchemy import func, select

from app.db.service_models import ServiceEpoch, ServiceOrder
from app.main import create_app

ORDERS0 = [{"id": "o1", "node": 33}, {"id": "o2", "node": 47}, {"id": "o3", "node": 12}]


async def create(client: httpx.AsyncClient, **kw) -> dict:
    r = await client.post("/v1/warehouses", json=warehouse_body(**kw))
    assert r.status_code == 201, r.text
    return r.json()


def loc_of(r: httpx.Response) -> list[list]:
    """Every error location of a 422, and each location's prefixes (a union member adds its name at the end)."""
    return [e["loc"][:n] for e in r.json()["detail"] for n in range(1, len(e["loc"]) + 1)]


async def test_health_and_readiness_need_no_key(client: httpx.AsyncClient) -> None:
    """/healthz and /readyz answer without an API key and report the database as reachable."""
    async with httpx.AsyncClient(transport=client._transport, base_url="http://test") as anon:
        assert (await anon.get("/healthz")).json() == {"status": "ok"}
        r = await anon.get("/readyz")
    assert r.status_code == 200 and r.json()["database"] == "ok"


async def test_missing_key_is_401_and_wrong_key_is_403(client: httpx.AsyncClient) -> None:
    """Every API endpoint refuses a missing key (401) or a wrong one (403, header or bearer) without details, and takes
    a bearer token."""
    async with httpx.AsyncClient(transport=client._transport, base_url="http://test") as anon:
        for method, path in (
            ("GET", "/v1/warehouses"),
            ("POST", "/v1/warehouses"),
            ("POST", "/epoch"),
            ("GET", "/v1/warehouses/w1/layout"),
        ):
            r = await anon.request(method, path, json={})
            assert r.status_code == 401 and r.json() == {"detail": "missing API key"}
            r = await anon.request(method, path, json={}, headers={"X-API-Key": "nope"})
            assert r.status_code == 403 and r.json() == {"detail": "invalid API key"}
            r = await anon.request(method, path, json={}, headers={"Authorization": "Bearer nope"})
            assert r.status_code == 403 and r.json() == {"detail": "invalid API key"}
        r = await anon.get("/v1/warehouses", headers={"Authorization": f"Bearer {API_KEY}"})
        assert r.status_code == 200 and r.json()["total"] == 0


async def test_a_key_in_the_query_string_is_refused_on_rest(client: httpx.AsyncClient) -> None:
    """A REST call with the right key in ``?api_key=`` is a 401 that says to use the header (the URL would be
    logged)."""
    async with httpx.AsyncClient(transport=client._transport, base_url="http://test") as anon:
        for method, path in (("GET", "/v1/warehouses"), ("POST", "/v1/warehouses"), ("POST", "/epoch")):
            r = await anon.request(method, path, params={"api_key": API_KEY}, json={})
            assert r.status_code == 401 and "X-API-Key header" in r.json()["detail"], path


async def test_openapi_and_docs_are_public_and_never_hold_the_key(client: httpx.AsyncClient) -> None:
    """The OpenAPI document (with the X-API-Key and bearer schemes on every /v1 route) and /docs load without a key;
    /docs never echoes one."""
    async with httpx.AsyncClient(transport=client._transport, base_url="http://test") as anon:
        spec = (await anon.get("/openapi.json")).json()
        page = await anon.get("/docs", params={"api_key": "SECRET-IN-URL"}, headers={"X-API-Key": "SECRET-IN-HEADER"})
    assert "/v1/warehouses/{warehouse_id}/epoch" in spec["paths"] and "/epoch" in spec["paths"]
    schemes = spec["components"]["securitySchemes"]
    assert {s["type"] for s in schemes.values()} == {"apiKey", "http"}
    assert all(
        op.get("security") for path, ops in spec["paths"].items() if path.startswith("/v1") for op in ops.values()
    )
    assert page.status_code == 200 and "SECRET" not in page.text and "api_key" not in page.text


async def test_warehouse_crud(client: httpx.AsyncClient) -> None:
    """A warehouse can be created (preset or inline layout), read, listed and deleted; afterwards it is 404."""
    body = await create(client, wid="w1")
    assert body["nodes"] == 100 and body["policy"] == "myopic-ilp" and len(body["fleet"]) == 4
    inline = {
        "nodes": [
            {"id": 0, "kind": "dropoff"},
            {"id": 1, "kind": "aisle"},
            {"id": 2, "kind": "shelf"},
            {"id": 3, "kind": "charger"},
        ],
        "edges": [[0, 1], [1, 2], [1, 3, 2.0]],
    }
    r = await client.post(
        "/v1/warehouses",
        json={
            "id": "tiny",
            "layout": inline,
            "fleet": [{"id": "a", "kind": "agv", "node": 2}],
            "policy": {"name": "greedy"},
            "parameters": {"max_delay": 10},
        },
    )
    assert r.status_code == 201, r.text
    assert r.json()["nodes"] == 4 and r.json()["parameters"]["max_delay"] == 10
    assert (await client.get("/v1/warehouses/w1")).json()["id"] == "w1"
    listing = (await client.get("/v1/warehouses", params={"limit": 1})).json()
    assert listing["total"] == 2 and len(listing["items"]) == 1
    assert (await client.post("/v1/warehouses", json=warehouse_body("w1"))).status_code == 409
    assert (await client.delete("/v1/warehouses/w1")).status_code == 204
    assert (await client.get("/v1/warehouses/w1")).status_code == 404
    assert (await client.delete("/v1/warehouses/w1")).status_code == 404


async def test_unknown_warehouse_is_404(client: httpx.AsyncClient) -> None:
    """Every per-warehouse endpoint answers 404 for an unknown id, and /epoch is 404 without a default warehouse."""
    for method, path in (
        ("GET", "/v1/warehouses/nope"),
        ("GET", "/v1/warehouses/nope/state"),
        ("GET", "/v1/warehouses/nope/epochs"),
        ("GET", "/v1/warehouses/nope/metrics"),
        ("DELETE", "/v1/warehouses/nope"),
    ):
        assert (await client.request(method, path)).status_code == 404, path
    assert (await client.post("/v1/warehouses/nope/epoch", json={"epoch": 0, "time": 0})).status_code == 404
    assert (await client.post("/epoch", json={"epoch": 0, "time": 0})).status_code == 404


@pytest.mark.parametrize(
    ("change", "loc"),
    [
        ({"fleet": [{"id": "h0", "kind": "human", "node": 999}]}, ["body", "fleet", 0, "node"]),
        (
            {"fleet": [{"id": "h0", "kind": "human", "node": 11}, {"id": "h0", "kind": "human", "node": 12}]},
            ["body", "fleet", 1, "id"],
        ),
        ({"fleet": [{"id": "a0", "kind": "agv", "node": 11, "battery": 140}]}, ["body", "fleet", 0, "battery"]),
        ({"fleet": [{"id": "a0", "kind": "agv", "node": 88, "battery": 0.5}]}, ["body", "fleet", 0, "battery"]),
        ({"fleet": []}, ["body", "fleet"]),
        ({"layout": "no-such-layout"}, ["body", "layout"]),
        ({"layout": "/etc/passwd.json"}, ["body", "layout"]),
        ({"policy": {"name": "astrology"}}, ["body", "policy", "name"]),
        ({"id": "."}, ["body", "id"]),
        ({"id": ".."}, ["body", "id"]),
        ({"id": "a/b"}, ["body", "id"]),
        ({"parameters": {"max_delay": -1}}, ["body", "parameters", "max_delay"]),
        ({"parameters": {"warp": 9}}, ["body", "parameters", "warp"]),
        (
            {
                "layout": {"nodes": [{"id": 0, "kind": "dropoff"}, {"id": 1, "kind": "shelf"}], "edges": [[0, 1]]},
                "fleet": [{"id": "a", "kind": "agv", "node": 1}],
            },
            ["body", "fleet"],
        ),
    ],
)
async def test_bad_warehouse_is_422_naming_the_field(client: httpx.AsyncClient, change: dict, loc: list) -> None:
    """A warehouse definition that cannot work is a 422 whose detail names the offending field, and nothing is
    stored."""
    r = await client.post("/v1/warehouses", json={**warehouse_body("bad"), **change})
    assert r.status_code == 422, r.text
    assert loc in loc_of(r), r.json()
    assert (await client.get("/v1/warehouses/bad")).status_code == 404


async def test_epoch_answers_every_worker(client: httpx.AsyncClient) -> None:
    """An epoch answer holds one decision per worker with its full route and ETAs, the unassigned orders and solve
    info."""
    await create(client)
    r = await client.post("/v1/warehouses/w1/epoch", json={"epoch": 0, "time": 0, "orders": ORDERS0})
    assert r.status_code == 200, r.text
    body = r.json()
    assert r.headers["Idempotent-Replayed"] == "false"
    assert {d["worker_id"] for d in body["decisions"]} == {"h0", "h1", "a0", "a1"}
    assigned = [i for d in body["decisions"] for i in d["new_order_ids"]]
    assert sorted(assigned + body["unassigned_order_ids"]) == ["o1", "o2", "o3"]
    assert len(assigned) == len(set(assigned))
    for d in body["decisions"]:
        if d["action"] == "assign":
            etas = [s["eta"] for s in d["route"]]
            assert etas == sorted(etas) and d["dropoff_eta"] >= etas[-1]
    assert (
        body["solve"]["policy"] == "myopic-ilp" and body["solve"]["fallback"] is False and body["solve"]["solve_ms"] > 0
    )


async def test_retry_returns_the_stored_answer_and_conflicts_are_409(client: httpx.AsyncClient) -> None:
    """The same epoch body again returns the stored answer; the same index with another body, an older index or a time
    going back is 409."""
    await create(client)
    req = {"epoch": 0, "time": 0, "orders": ORDERS0}
    first = await client.post("/v1/warehouses/w1/epoch", json=req)
    again = await client.post("/v1/warehouses/w1/epoch", json=req)
    assert again.status_code == 200 and again.json() == first.json() and again.headers["Idempotent-Replayed"] == "true"
    other = await client.post("/v1/warehouses/w1/epoch", json={"epoch": 0, "time": 0, "orders": ORDERS0[:1]})
    assert other.status_code == 409 and "different request body" in other.json()["detail"]
    assert (await client.post("/v1/warehouses/w1/epoch", json={"epoch": 1, "time": 5})).status_code == 200
    older = await client.post("/v1/warehouses/w1/epoch", json=req)
    assert older.status_code == 409 and "older than the last answered epoch 1" in older.json()["detail"]
    back = await client.post("/v1/warehouses/w1/epoch", json={"epoch": 2, "time": 4})
    assert back.status_code == 409 and "does not come after" in back.json()["detail"]
    assert (await client.get("/v1/warehouses/w1/epochs")).json()["total"] == 2


@pytest.mark.parametrize(
    ("req", "loc"),
    [
        ({"epoch": 0, "time": 0, "orders": [{"id": "x", "node": 500}]}, ["body", "orders", 0, "node"]),
        (
            {"epoch": 0, "time": 0, "orders": [{"id": "x", "node": 33}, {"id": "x", "node": 34}]},
            ["body", "orders", 1, "id"],
        ),
        ({"epoch": 0, "time": 0, "workers": [{"id": "ghost", "node": 3}]}, ["body", "workers", 0, "id"]),
        (
            {"epoch": 0, "time": 0, "workers": [{"id": "a0", "node": 21, "battery": 101}]},
            ["body", "workers", 0, "battery"],
        ),
        (
            {"epoch": 0, "time": 0, "workers": [{"id": "a0", "node": 21, "next_node": 55, "to_next": 0.2}]},
            ["body", "workers", 0, "next_node"],
        ),
        (
            {"epoch": 0, "time": 0, "workers": [{"id": "a0", "node": 21, "picked": ["zz"]}]},
            ["body", "workers", 0, "picked"],
        ),
        ({"epoch": -1, "time": 0}, ["body", "epoch"]),
        ({"epoch": 0}, ["body", "time"]),
        ({"epoch": 0, "time": 0, "extra": 1}, ["body", "extra"]),
    ],
)
async def test_bad_epoch_is_422_and_writes_nothing(client: httpx.AsyncClient, app, req: dict, loc: list) -> None:
    """A bad epoch (unknown node or worker, duplicate order id, battery out of range, …) is 422 naming the field and
    writes nothing."""
    await create(client)
    r = await client.post("/v1/warehouses/w1/epoch", json=req)
    assert r.status_code == 422, r.text
    assert loc in loc_of(r), r.json()
    with app.state.service.sessions() as s:
        assert s.scalar(select(func.count()).select_from(ServiceEpoch)) == 0
        assert s.scalar(select(func.count()).select_from(ServiceOrder)) == 0
    assert (await client.get("/v1/warehouses/w1")).json()["last_epoch"] is None


async def test_malformed_json_and_oversized_body(tmp_path) -> None:
    """Malformed JSON is a 422 naming the body, a body over the size limit is 413, neither a 500."""
    application = create_app(make_settings(tmp_path, max_body_bytes=2000))
    async with application.router.lifespan_context(application):
        transport = httpx.ASGITransport(app=application)
        async with httpx.AsyncClient(transport=transport, base_url="http://t", headers={"X-API-Key": API_KEY}) as c:
            await c.post("/v1/warehouses", json=warehouse_body())
            r = await c.post(
                "/v1/warehouses/w1/epoch",
                content=b'{"epoch": 0, "time": ',
                headers={"content-type": "application/json"},
            )
            assert r.status_code == 422 and r.json()["detail"][0]["loc"][0] == "body"
            big = {"epoch": 0, "time": 0, "orders": [{"id": f"o{i}", "node": 33} for i in range(200)]}
            r = await c.post("/v1/warehouses/w1/epoch", json=big)
            assert r.status_code == 413


async def test_reconciliation_closes_deliveries_and_reroutes(client: httpx.AsyncClient) -> None:
    """Reported picks and drops move orders on board and close them; a worker reported off plan is re-routed; metrics
    count it."""
    await client.post(
        "/v1/warehouses", json={**warehouse_body(policy="greedy"), "fleet": [{"id": "h0", "kind": "human", "node": 11}]}
    )
    r = (
        await client.post("/v1/warehouses/w1/epoch", json={"epoch": 0, "time": 0, "orders": [{"id": "o1", "node": 33}]})
    ).json()
    assert r["decisions"][0]["new_order_ids"] == ["o1"]
    # reported at node 33 having picked o1, then at the drop-off having delivered it
    r1 = await client.post(
        "/v1/warehouses/w1/epoch", json={"epoch": 1, "time": 5, "workers": [{"id": "h0", "node": 33, "picked": ["o1"]}]}
    )
    assert r1.status_code == 200
    state = (await client.get("/v1/warehouses/w1/state")).json()
    assert state["workers"][0]["onboard"] == ["o1"] and state["open_orders"][0]["status"] == "picked"
    r2 = await client.post(
        "/v1/warehouses/w1/epoch",
        json={"epoch": 2, "time": 10, "workers": [{"id": "h0", "node": 0, "delivered": [{"id": "o1", "at": 8.5}]}]},
    )
    assert r2.status_code == 200
    m = (await client.get("/v1/warehouses/w1/metrics")).json()
    assert m["orders_delivered"] == 1 and m["orders_on_time"] == 1 and m["delivery_minutes_mean"] == 8.5
    # two orders for one worker, then the worker turns up far from its route: the route is re-planned from there
    await client.post(
        "/v1/warehouses/w1/epoch",
        json={
            "epoch": 3,
            "time": 15,
            "orders": [{"id": "p", "node": 81, "deadline": 60}],
            "workers": [{"id": "h0", "node": 0}],
        },
    )
    await client.post(
        "/v1/warehouses/w1/epoch",
        json={
            "epoch": 4,
            "time": 20,
            "orders": [{"id": "q", "node": 18, "deadline": 60}],
            "workers": [{"id": "h0", "node": 0}],
        },
    )
    plan = (await client.get("/v1/warehouses/w1/state")).json()["workers"][0]["route"]
    assert [s["order_id"] for s in plan] == ["p", "q"]
    r5 = (
        await client.post(
            "/v1/warehouses/w1/epoch", json={"epoch": 5, "time": 25, "workers": [{"id": "h0", "node": 28}]}
        )
    ).json()
    assert r5["decisions"][0]["rerouted"] is True
    assert [s["order_id"] for s in r5["decisions"][0]["route"]] == ["q", "p"]


async def test_at_risk_orders_are_flagged_not_dropped(client: httpx.AsyncClient) -> None:
    """An order whose planned drop-off falls past its deadline after a delay is flagged at risk and stays open."""
    await client.post(
        "/v1/warehouses", json={**warehouse_body(policy="greedy"), "fleet": [{"id": "h0", "kind": "human", "node": 11}]}
    )
    await client.post(
        "/v1/warehouses/w1/epoch", json={"epoch": 0, "time": 0, "orders": [{"id": "o1", "node": 33, "deadline": 8}]}
    )
    # five minutes later the worker has not moved
    r = (
        await client.post(
            "/v1/warehouses/w1/epoch", json={"epoch": 1, "time": 5, "workers": [{"id": "h0", "node": 11}]}
        )
    ).json()
    assert r["at_risk_order_ids"] == ["o1"]
    state = (await client.get("/v1/warehouses/w1/state")).json()
    assert state["open_orders"][0]["at_risk"] is True and state["open_orders"][0]["status"] == "assigned"


async def test_epoch_history_is_paged_and_stores_request_and_answer(client: httpx.AsyncClient) -> None:
    """Epoch history pages in epoch order, and one epoch's stored record holds the request and the answer."""
    await create(client, policy="hf-20")
    answers = []
    for e in range(5):
        answers.append(
            (
                await client.post(
                    "/v1/warehouses/w1/epoch",
                    json={"epoch": e, "time": 5 * e, "orders": [{"id": f"o{e}", "node": 30 + e}]},
                )
            ).json()
        )
    page = (await client.get("/v1/warehouses/w1/epochs", params={"offset": 2, "limit": 2})).json()
    assert page["total"] == 5 and [i["epoch"] for i in page["items"]] == [2, 3]
    rec = (await client.get("/v1/warehouses/w1/epochs/3")).json()
    assert rec["request"]["orders"][0]["id"] == "o3" and rec["response"] == answers[3]
    assert (await client.get("/v1/warehouses/w1/epochs/9")).status_code == 404
    assert (await client.get("/v1/warehouses/w1/epochs", params={"limit": 0})).status_code == 422


async def test_default_warehouse_is_created_and_served_on_post_epoch(tmp_path) -> None:
    """With DISPATCH_DEFAULT_WAREHOUSE set, start-up creates it and POST /epoch serves it."""
    import json

    definition = {"layout": "grid-10x10", "fleet": fleet(1, 1), "policy": {"name": "greedy"}}
    application = create_app(
        make_settings(tmp_path, default_warehouse=json.dumps(definition), default_warehouse_id="main")
    )
    transport = httpx.ASGITransport(app=application)
    async with (
        application.router.lifespan_context(application),
        httpx.AsyncClient(transport=transport, base_url="http://t", headers={"X-API-Key": API_KEY}) as c,
    ):
        r = await c.post("/epoch", json={"epoch": 0, "time": 0, "orders": ORDERS0[:1]})
        assert r.status_code == 200 and r.json()["warehouse_id"] == "main"
        assert (await c.get("/v1/warehouses/main")).json()["last_epoch"] == 0


async def test_warehouses_are_independent(client: httpx.AsyncClient) -> None:
    """Two warehouses with the same order ids and epoch indices are served independently."""
    await create(client, wid="a")
    await create(client, wid="b", policy="greedy")
    ra = await client.post("/v1/warehouses/a/epoch", json={"epoch": 0, "time": 0, "orders": ORDERS0})
    rb = await client.post("/v1/warehouses/b/epoch", json={"epoch": 0, "time": 0, "orders": ORDERS0})
    assert ra.status_code == rb.status_code == 200
    assert ra.json()["solve"]["policy"] == "myopic-ilp" and rb.json()["solve"]["policy"] == "greedy"
    assert (await client.get("/v1/warehouses/a/metrics")).json()["orders_seen"] == 3


async def test_inline_layout_with_two_dropoffs(client: httpx.AsyncClient) -> None:
    """An inline layout with two drop-offs is stored with both, and a route's drop-off ETA is the trip to the nearest
    one."""
    line = {  # 0 (drop-off) - 1 (shelf) - 2 (charger) - 3 (shelf) - 4 (drop-off)
        "nodes": [
            {"id": 0, "kind": "dropoff"},
            {"id": 1, "kind": "shelf"},
            {"id": 2, "kind": "charger"},
            {"id": 3, "kind": "shelf"},
            {"id": 4, "kind": "dropoff"},
        ],
        "edges": [[0, 1], [1, 2], [2, 3], [3, 4]],
    }
    r = await client.post(
        "/v1/warehouses", json={"id": "line", "layout": line, "fleet": [{"id": "h", "kind": "human", "node": 2}]}
    )
    assert r.status_code == 201, r.text
    assert r.json()["dropoff"] == 0 and r.json()["dropoffs"] == [0, 4]
    assert (await client.get("/v1/warehouses/line/layout")).json()["dropoffs"] == [0, 4]
    r = await client.post("/v1/warehouses/line/epoch", json={"epoch": 0, "time": 0, "orders": [{"id": "o", "node": 3}]})
    assert r.status_code == 200, r.text
    (d,) = r.json()["decisions"]
    assert d["action"] == "assign" and d["dropoff_eta"] == 1.0  # 2 -> 3 -> 4: two edges of 0.5 min, not back to 0
    bad = {**line, "dropoffs": [0, 1]}
    r = await client.post(
        "/v1/warehouses", json={"id": "bad", "layout": bad, "fleet": [{"id": "h", "kind": "human", "node": 2}]}
    )
    assert r.status_code == 422 and "dropoff" in r.text
