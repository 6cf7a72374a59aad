"""Bad, huge, concurrent and sneaky requests: each is a clear 4xx or a refused start, never a
500."""

from __future__ import annotations

import asyncio
import os
import subprocess
import sys
import threading

import httpx
import pytest
import websockets
from service_helpers import API_KEY, ROOT, Server, free_port, wait_ready, warehouse_body

from app.engine import limits
from app.engine.core import PolicyBox
from app.policies.base import Decision, EpochState

EPOCH_ROUTES = ("/v1/warehouses/w1/epoch", "/epoch")


async def _create(client: httpx.AsyncClient, **kw) -> None:
    r = await client.post("/v1/warehouses", json=warehouse_body(**kw))
    assert r.status_code == 201, r.text


@pytest.fixture
def default_wh(settings):
    """The settings with a default warehouse ``w1``, so both epoch routes reach the same warehouse."""
    import json

    return settings.model_copy(update={"default_warehouse": json.dumps(warehouse_body()), "default_warehouse_id": "w1"})


@pytest.mark.parametrize("epoch", [2**63, 10**30, limits.MAX_EPOCH + 1])
async def test_huge_epoch_indices_are_422_on_both_epoch_routes(default_wh, epoch: int) -> None:
    """An epoch index of 2**63, 10**30 or just above the limit is a 422 naming body.epoch on both epoch routes, and
    nothing is stored."""
    from app.main import create_app

    application = create_app(default_wh)
    transport = httpx.ASGITransport(app=application)
    async with (
        application.router.lifespan_context(application),
        httpx.AsyncClient(transport=transport, base_url="http://t", headers={"X-API-Key": API_KEY}) as c,
    ):
        for path in EPOCH_ROUTES:
            r = await c.post(path, json={"epoch": epoch, "time": 0})
            assert r.status_code == 422, (path, r.text)
            assert r.json()["detail"][0]["loc"] == ["body", "epoch"]
        assert (await c.get("/v1/warehouses/w1")).json()["last_epoch"] is None


async def test_the_largest_allowed_epoch_is_answered(client: httpx.AsyncClient) -> None:
    """The limits are real limits, not refusals of big numbers: epoch MAX_EPOCH at time MAX_MINUTES is answered and read
    back."""
    await _create(client)
    r = await client.post("/v1/warehouses/w1/epoch", json={"epoch": limits.MAX_EPOCH, "time": limits.MAX_MINUTES})
    assert r.status_code == 200, r.text
    assert (await client.get(f"/v1/warehouses/w1/epochs/{limits.MAX_EPOCH}")).status_code == 200


@pytest.mark.parametrize(
    ("path", "loc"),
    [
        ("/v1/warehouses/w1/epochs?offset=99999999999999999999", ["query", "offset"]),
        (f"/v1/warehouses/w1/epochs?offset={limits.MAX_OFFSET + 1}", ["query", "offset"]),
        ("/v1/warehouses/w1/epochs/100000000000000000000000", ["path", "epoch"]),
        ("/v1/warehouses?offset=99999999999999999999", ["query", "offset"]),
    ],
)
async def test_huge_offsets_and_epoch_path_parameters_are_422(client: httpx.AsyncClient, path: str, loc: list) -> None:
    """A huge paging offset or epoch path parameter is a 422 naming it (it used to overflow the database: 500)."""
    await _create(client)
    r = await client.get(path)
    assert r.status_code == 422, r.text
    assert r.json()["detail"][0]["loc"] == loc


@pytest.mark.parametrize(
    ("req", "loc"),
    [
        ({"epoch": 0, "time": 1e300}, ["body", "time"]),
        ({"epoch": 0, "time": limits.MAX_MINUTES * 1.01}, ["body", "time"]),
        (
            {"epoch": 0, "time": 0, "orders": [{"id": "o", "node": 33, "deadline": 1e300}]},
            ["body", "orders", 0, "deadline"],
        ),
        ({"epoch": 0, "time": 0, "orders": [{"id": "o", "node": 10**12}]}, ["body", "orders", 0, "node"]),
        (
            {"epoch": 0, "time": 0, "workers": [{"id": "a0", "node": 21, "next_node": 22, "to_next": 1e300}]},
            ["body", "workers", 0, "to_next"],
        ),
        (
            {"epoch": 0, "time": 0, "workers": [{"id": "a0", "node": 21, "delivered": [{"id": "x", "at": 1e300}]}]},
            ["body", "workers", 0, "delivered"],
        ),
    ],
)
async def test_absurd_times_and_nodes_are_422(client: httpx.AsyncClient, req: dict, loc: list) -> None:
    """Times of 1e300 minutes, deadlines, edge offsets and node ids past the limits are a 422 naming the field, not an
    answer."""
    await _create(client)
    r = await client.post("/v1/warehouses/w1/epoch", json=req)
    assert r.status_code == 422, r.text
    assert any(e["loc"][: len(loc)] == loc for e in r.json()["detail"]), r.json()


@pytest.mark.parametrize("wid", [".", "..", "a/b", "-x", "x" * 65])
async def test_unsafe_warehouse_ids_are_refused_in_the_body_and_the_path(client: httpx.AsyncClient, wid: str) -> None:
    """Warehouse ids must match the safe pattern: '.', '..', slashes, a leading '-' or 65 characters are a 422, never
    stored."""
    r = await client.post("/v1/warehouses", json=warehouse_body(wid))
    assert r.status_code == 422 and r.json()["detail"][0]["loc"] == ["body", "id"], r.text
    assert (await client.get("/v1/warehouses")).json()["total"] == 0
    if "/" not in wid and wid not in (".", ".."):  # an HTTP client normalises those paths away
        assert (await client.get(f"/v1/warehouses/{wid}")).status_code == 422


def _grid(rows: int, cols: int) -> dict:
    nodes = [{"id": r * cols + c, "kind": "shelf"} for r in range(rows) for c in range(cols)]
    nodes[0]["kind"], nodes[-1]["kind"] = "dropoff", "charger"
    edges = [[r * cols + c, r * cols + c + 1] for r in range(rows) for c in range(cols - 1)]
    edges += [[r * cols + c, (r + 1) * cols + c] for r in range(rows - 1) for c in range(cols)]
    return {"nodes": nodes, "edges": edges}


async def test_layout_size_is_limited_in_the_schema(client: httpx.AsyncClient) -> None:
    """An inline layout over MAX_LAYOUT_NODES nodes or MAX_LAYOUT_EDGES edges is a 422 naming it, and the OpenAPI
    document states both limits."""
    fleet = [{"id": "h", "kind": "human", "node": 1}]
    big = _grid(1, limits.MAX_LAYOUT_NODES + 1)
    r = await client.post("/v1/warehouses", json={"id": "big", "layout": big, "fleet": fleet})
    assert r.status_code == 422 and any(
        e["loc"][:4] == ["body", "layout", "LayoutSpec", "nodes"] for e in r.json()["detail"]
    ), r.text
    dense = _grid(2, 10)
    dense["edges"] = dense["edges"] * (limits.MAX_LAYOUT_EDGES // len(dense["edges"]) + 1)
    r = await client.post("/v1/warehouses", json={"id": "dense", "layout": dense, "fleet": fleet})
    assert r.status_code == 422 and any(
        e["loc"][:4] == ["body", "layout", "LayoutSpec", "edges"] for e in r.json()["detail"]
    ), r.text
    spec = (await client.get("/openapi.json")).json()["components"]["schemas"]["LayoutSpec"]["properties"]
    assert spec["nodes"]["maxItems"] == limits.MAX_LAYOUT_NODES and spec["edges"]["maxItems"] == limits.MAX_LAYOUT_EDGES


async def test_every_number_in_the_request_schemas_is_bounded(client: httpx.AsyncClient) -> None:
    """Every integer and number property of every request schema in the OpenAPI document has a maximum (so the document
    says what is enforced)."""
    doc = (await client.get("/openapi.json")).json()
    schemas = doc["components"]["schemas"]
    request_models = (
        "WarehouseCreate",
        "WorkerSpec",
        "ParametersSpec",
        "PolicySpec",
        "LayoutSpec",
        "NodeSpec",
        "EpochRequest",
        "OrderSpec",
        "DeliverySpec",
        "TelemetrySpec",
    )
    unbounded = []

    def walk(where: str, node: object) -> None:
        if isinstance(node, dict):
            if node.get("type") in ("integer", "number") and "maximum" not in node and "exclusiveMaximum" not in node:
                unbounded.append(where)
            for k, v in node.items():
                walk(f"{where}.{k}", v)
        elif isinstance(node, list):
            for i, v in enumerate(node):
                walk(f"{where}[{i}]", v)

    for name in request_models:
        walk(name, schemas[name])
    for path, ops in doc["paths"].items():
        for op in ops.values():
            for p in op.get("parameters", []):
                walk(f"{path}:{p['name']}", p["schema"])
    assert not unbounded, unbounded


def test_a_chunked_body_over_the_limit_is_413(tmp_path) -> None:
    """A 5 MB body sent chunked (no Content-Length) through uvicorn is refused with 413, as documented, not 400."""
    srv = Server(
        tmp_path / "chunked.db", DISPATCH_DECISION_MODE="thread"
    ).start()  # the limit is the app's, not a worker's
    try:
        chunk = b" " * 65536

        def body():
            yield b'{"epoch": 0, "time": 0, "orders": ['
            for _ in range(80):  # 80 x 64 KiB = 5 MiB
                yield chunk
            yield b"]}"

        with httpx.Client(base_url=srv.url, headers={"X-API-Key": API_KEY}, timeout=30) as c:
            assert c.post("/v1/warehouses", json=warehouse_body()).status_code == 201
            r = c.post("/v1/warehouses/w1/epoch", content=body(), headers={"content-type": "application/json"})
            assert r.status_code == 413 and "too large" in r.json()["detail"]
            assert c.get("/v1/warehouses/w1").json()["last_epoch"] is None
    finally:
        srv.stop()


def _start_uvicorn(env: dict[str, str], port: int) -> subprocess.Popen[bytes]:
    return subprocess.Popen(
        [sys.executable, "-m", "uvicorn", "app.main:app", "--host", "127.0.0.1", "--port", str(port)],
        cwd=ROOT,
        env=env,
        stdout=subprocess.PIPE,
        stderr=subprocess.PIPE,
    )


@pytest.mark.parametrize("key", [None, "", "   "])
def test_the_service_refuses_to_start_without_a_key(tmp_path, key: str | None) -> None:
    """Without DISPATCH_API_KEY, or with an empty or blank one, uvicorn app.main:app exits with code 2 and one line
    naming the variable."""
    env = {k: v for k, v in os.environ.items() if k != "DISPATCH_API_KEY"}
    env["DISPATCH_DATABASE_URL"] = f"sqlite:///{tmp_path / 'nokey.db'}"
    if key is not None:
        env["DISPATCH_API_KEY"] = key
    proc = _start_uvicorn(env, free_port())
    out, err = proc.communicate(timeout=60)
    lines = [ln for ln in err.decode().splitlines() if ln.strip()]
    assert proc.returncode == 2, err.decode()
    assert len(lines) == 1 and lines[0].startswith("error: DISPATCH_API_KEY"), lines
    assert not (tmp_path / "nokey.db").exists()


@pytest.mark.parametrize(
    ("definition", "message"),
    [
        ("MISSING", "cannot be read"),
        ('{"id": "x", "layout"', "not valid JSON"),
        ("[1, 2]", "must hold a JSON object"),
        ('{"layout": "nope", "fleet": [{"id": "h", "kind": "human", "node": 5}]}', "unknown layout preset 'nope'"),
    ],
)
def test_a_bad_default_warehouse_is_one_line_and_exit_2(tmp_path, definition: str, message: str) -> None:
    """An unreadable, malformed or unbuildable DISPATCH_DEFAULT_WAREHOUSE stops uvicorn app.main:app with exit 2 and one
    line naming it, before any database is made."""
    env = dict(os.environ, DISPATCH_API_KEY="k", DISPATCH_DATABASE_URL=f"sqlite:///{tmp_path / 'default.db'}")
    if definition == "[1, 2]":
        (tmp_path / "list.json").write_text(definition)
        definition = str(tmp_path / "list.json")
    env["DISPATCH_DEFAULT_WAREHOUSE"] = str(tmp_path / "missing.json") if definition == "MISSING" else definition
    proc = _start_uvicorn(env, free_port())
    _, err = proc.communicate(timeout=60)
    lines = [ln for ln in err.decode().splitlines() if ln.strip()]
    assert proc.returncode == 2, err.decode()
    assert len(lines) == 1 and lines[0].startswith("error: DISPATCH_DEFAULT_WAREHOUSE") and message in lines[0], lines
    assert not (tmp_path / "default.db").exists()


def test_sim_client_serve_needs_a_key_or_dev(tmp_path) -> None:
    """`sim_client serve` without a key exits 2 with one line; with --dev it prints a random key once and serves with
    it."""
    env = {k: v for k, v in os.environ.items() if k != "DISPATCH_API_KEY"}
    env["DISPATCH_DATABASE_URL"] = f"sqlite:///{tmp_path / 'serve.db'}"
    env["DISPATCH_LOG_LEVEL"] = "warning"
    env["DISPATCH_DECISION_MODE"] = (
        "thread"  # the key is checked by the serving process (starts sooner without workers)
    )
    exe = (
        [sys.executable, "-m", "sim_client.cli"]
        if not (ROOT / ".venv/bin/sim_client").exists()
        else [str(ROOT / ".venv/bin/sim_client")]
    )
    r = subprocess.run([*exe, "serve"], cwd=ROOT, env=env, capture_output=True, timeout=60)
    assert r.returncode == 2 and r.stderr.decode().strip().count("\n") == 0 and "DISPATCH_API_KEY" in r.stderr.decode()
    port = free_port()
    proc = subprocess.Popen(
        [*exe, "serve", "--dev", "--port", str(port)], cwd=ROOT, env=env, stdout=subprocess.PIPE, stderr=subprocess.PIPE
    )
    try:
        assert proc.stdout is not None
        first = proc.stdout.readline().decode()
        assert first.startswith("development key (this run only): ")
        key = first.rsplit(" ", 1)[1].strip()
        assert len(key) >= 24
        url = f"http://127.0.0.1:{port}"
        wait_ready(url, proc)
        assert httpx.get(f"{url}/v1/warehouses", headers={"X-API-Key": key}).status_code == 200
        assert httpx.get(f"{url}/v1/warehouses", headers={"X-API-Key": "dev-key"}).status_code == 403
    finally:
        proc.terminate()
        proc.communicate(timeout=20)


def test_keys_never_reach_the_logs(tmp_path) -> None:
    """With info-level access logs, a WebSocket key in the query and a REST key in the query are masked in everything
    uvicorn prints."""
    port = free_port()
    env = {
        **os.environ,
        "DISPATCH_API_KEY": API_KEY,
        "DISPATCH_DATABASE_URL": f"sqlite:///{tmp_path / 'logs.db'}",
        "DISPATCH_LOG_LEVEL": "info",
    }
    env["DISPATCH_DECISION_MODE"] = (
        "thread"  # requests are logged by the serving process (starts sooner without workers)
    )
    proc = _start_uvicorn(env, port)
    try:
        url = f"http://127.0.0.1:{port}"
        wait_ready(url, proc)
        with httpx.Client(base_url=url, headers={"X-API-Key": API_KEY}) as c:
            assert c.post("/v1/warehouses", json=warehouse_body(policy="greedy")).status_code == 201
        assert httpx.get(f"{url}/v1/warehouses", params={"api_key": API_KEY}).status_code == 401

        async def stream() -> dict:
            import json

            async with websockets.connect(f"ws://127.0.0.1:{port}/v1/warehouses/w1/stream?api_key={API_KEY}") as ws:
                return json.loads(await ws.recv())

        assert asyncio.run(stream())["type"] == "hello"
    finally:
        proc.terminate()
        out, err = proc.communicate(timeout=20)
    logs = (out + err).decode()
    assert "/v1/warehouses/w1/stream" in logs and "api_key=***" in logs, logs
    assert API_KEY not in logs


def test_unknown_warehouse_on_the_stream_closes_with_4404(server: Server) -> None:
    """A stream for an unknown warehouse, with a valid key, is closed with code 4404 (not refused as if the key were
    wrong)."""

    async def go() -> int | None:
        async with websockets.connect(
            f"ws://127.0.0.1:{server.port}/v1/warehouses/nope/stream", additional_headers={"X-API-Key": API_KEY}
        ) as ws:
            with pytest.raises(websockets.ConnectionClosed):
                await ws.recv()
            return ws.close_code

    assert asyncio.run(go()) == 4404


class _Gate:
    """A policy that blocks in ``decide`` until released (stands for a long ILP solve)."""

    def __init__(self, inner) -> None:
        self.inner = inner
        self.entered = threading.Event()
        self.release = threading.Event()
        self.name = getattr(inner, "name", "gate")

    def decide(self, state: EpochState) -> Decision:
        self.entered.set()
        assert self.release.wait(30), "never released"
        return self.inner.decide(state)


async def test_a_solving_warehouse_blocks_neither_health_nor_other_warehouses_and_keeps_its_order(
    client: httpx.AsyncClient, app
) -> None:
    """While warehouse A's epoch is being decided, /healthz, reads and warehouse B's epoch are answered; A's next epoch
    waits for the first and follows it."""
    await _create(client, wid="a", policy="greedy")
    await _create(client, wid="b", policy="greedy")
    eng = app.state.service.engines["a"]
    gate = _Gate(eng.policy.policy)
    eng.policy = PolicyBox(gate)  # type: ignore[arg-type]
    first = asyncio.create_task(
        client.post("/v1/warehouses/a/epoch", json={"epoch": 0, "time": 0, "orders": [{"id": "o1", "node": 33}]})
    )
    assert await asyncio.to_thread(gate.entered.wait, 30)
    second = asyncio.create_task(client.post("/v1/warehouses/a/epoch", json={"epoch": 1, "time": 5}))
    assert (await client.get("/healthz")).status_code == 200
    assert (await client.get("/v1/warehouses/a")).json()["last_epoch"] is None
    rb = await client.post("/v1/warehouses/b/epoch", json={"epoch": 0, "time": 0, "orders": [{"id": "o1", "node": 33}]})
    assert rb.status_code == 200
    await asyncio.sleep(0.2)
    assert not first.done() and not second.done()  # A's epochs wait for A's solve, in order
    gate.release.set()
    r0, r1 = await first, await second
    assert r0.status_code == 200 and r1.status_code == 200, (r0.text, r1.text)
    assert [i["epoch"] for i in (await client.get("/v1/warehouses/a/epochs")).json()["items"]] == [0, 1]


async def test_building_a_large_layout_does_not_block_the_loop(client: httpx.AsyncClient) -> None:
    """While a warehouse on the largest allowed layout is being built, /healthz is answered before the create
    returns."""
    layout = _grid(20, limits.MAX_LAYOUT_NODES // 20)
    order: list[str] = []

    async def create() -> None:
        r = await client.post(
            "/v1/warehouses",
            json={
                "id": "big",
                "layout": layout,
                "fleet": [{"id": "h", "kind": "human", "node": 5}],
                "policy": {"name": "greedy"},
            },
        )
        assert r.status_code == 201, r.text
        order.append("create")

    async def health() -> None:
        await asyncio.sleep(0.05)
        assert (await client.get("/healthz")).status_code == 200
        order.append("healthz")

    await asyncio.gather(create(), health())
    assert order == ["healthz", "create"]
    assert (await client.get("/v1/warehouses/big")).json()["nodes"] == limits.MAX_LAYOUT_NODES
