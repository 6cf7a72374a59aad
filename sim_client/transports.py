"""The simulator talks to the dispatch service through one interface, embedded or over HTTP.

:class:`ServiceDispatcher` has a ``name`` and ``decide(state) -> Decision``, so it plugs into
``simulate_day`` exactly where a policy goes. On a day's first epoch it creates a warehouse
on the service (the scenario's parameters, the layout, the floor's fleet, the policy
name; never the floor's disruptions); then every epoch it posts the floor's telemetry
(positions, batteries, charge flags, each worker's ``status`` when it is not available or has
just come back, what each worker picked and dropped since the last epoch, with the minute of
each drop-off), the new orders and the ids the WMS cancelled, and turns the answer into a
``Decision`` that carries each worker's route as listed (``Decision.routes``: the floor follows
it literally). The floor (``simulate_day``) checks and applies it as it does any policy's, so
both transports and the direct policy call give the same day on a nominal floor.

* ``embedded``: the real application in-process: ``create_app()`` with its lifespan
  (migrations, warehouse loading), reached through :class:`EmbeddedClient`, which hands
  each request (JSON body, API key header) to the ASGI app and runs it to the answer on the
  calling thread; the service decides on that thread too (``decide_inline``). The
  database is a temporary SQLite file unless one is named.
* ``http``: an ``httpx.Client`` on ``--url http://HOST:PORT`` (a running service).
"""

from __future__ import annotations

import asyncio
import json as _json
import secrets
import shutil
import tempfile
import threading
import time
import uuid
from collections.abc import Callable, Coroutine, Mapping
from enum import StrEnum
from pathlib import Path
from typing import Any, TypeVar

import httpx

from app.domain.layout import PRESET_NAMES, load_layout
from app.domain.model import CHARGE, HOLD, Action, ActionKind, Batch, Order, WorkerStatus
from app.domain.warehouse import Warehouse
from app.engine.config import PARAMETER_FIELDS
from app.policies.base import Decision, EpochState
from app.settings import environment
from sim_client.floor import FloorState

T = TypeVar("T")


class Transport(StrEnum):
    """How a replay reaches its decision maker."""

    #: the policy objects called in this process (no service)
    direct = "direct"
    #: the service app in this process
    embedded = "embedded"
    #: a running service over HTTP (``--url``)
    http = "http"


#: the transports that go through the service
MODES = (Transport.embedded.value, Transport.http.value)


class TransportError(RuntimeError):
    """The service refused a request or could not be reached."""


class EmbeddedResponse:
    """The answer of an embedded request: what the simulator reads of an ``httpx.Response``
    (``status_code``, ``content``, ``text``, ``json()``, ``headers``), without building one."""

    __slots__ = ("status_code", "content", "_raw_headers")

    def __init__(self, status_code: int, raw_headers: list[tuple[bytes, bytes]], content: bytes) -> None:
        self.status_code = status_code
        self.content = content
        self._raw_headers = raw_headers

    @property
    def headers(self) -> httpx.Headers:
        return httpx.Headers(self._raw_headers)

    @property
    def text(self) -> str:
        return self.content.decode("utf-8", errors="replace")

    @property
    def is_success(self) -> bool:
        return 200 <= self.status_code < 300

    def json(self) -> Any:
        return _json.loads(self.content)


class EmbeddedClient:
    """A synchronous client of an ASGI app running in this process (the embedded service).

    Each request is one ASGI call of the app (its middleware, routing, key check, validation
    and handlers: the real service contract), run to completion on this client's event loop
    in the calling thread: no HTTP library in between and no hand-off to another thread.
    The app's lifespan (migrations, warehouse loading) runs on the same loop when the
    client opens and when it closes. Requests are answered one at a time (a lock), in the
    order they come; the answers are :class:`EmbeddedResponse` objects (read like an
    ``httpx.Response``).
    """

    def __init__(self, asgi_app: Any, *, headers: Mapping[str, str] | None = None) -> None:
        self.app = asgi_app
        self.headers = dict(headers or {})
        self._raw_headers = [(k.lower().encode("latin-1"), v.encode("latin-1")) for k, v in self.headers.items()]
        self._lock = threading.Lock()
        self._loop = asyncio.new_event_loop()
        self._lifespan = asgi_app.router.lifespan_context(asgi_app)
        try:
            self._run(self._lifespan.__aenter__())
        except BaseException:
            self._loop.close()
            raise

    def _run(self, coro: Coroutine[Any, Any, T]) -> T:
        with self._lock:
            if self._loop.is_closed():
                raise httpx.TransportError("the embedded service is closed")
            return self._loop.run_until_complete(coro)

    def request(
        self,
        method: str,
        path: str,
        *,
        json: Any = None,
        content: bytes | None = None,
        headers: Mapping[str, str] | None = None,
    ) -> EmbeddedResponse:
        """Send one request to the app; ``json`` is encoded as a client would send it."""
        raw = list(self._raw_headers)
        if json is not None:
            content = _json.dumps(json, ensure_ascii=False, separators=(",", ":"), allow_nan=False).encode()
            raw.append((b"content-type", b"application/json"))
        body = content or b""
        if body or method in ("POST", "PUT", "PATCH"):
            raw.append((b"content-length", str(len(body)).encode()))
        for k, v in (headers or {}).items():
            raw.append((k.lower().encode("latin-1"), v.encode("latin-1")))
        target, _, query = path.partition("?")
        scope = {
            "type": "http",
            "asgi": {"version": "3.0"},
            "http_version": "1.1",
            "method": method,
            "scheme": "http",
            "path": target,
            "raw_path": target.encode(),
            "query_string": query.encode(),
            "root_path": "",
            "headers": raw,
            "client": ("127.0.0.1", 0),
            "server": ("embedded", 80),
        }
        status, out_headers, chunks = self._run(self._call(scope, body))
        return EmbeddedResponse(status, out_headers, chunks[0] if len(chunks) == 1 else b"".join(chunks))

    async def _call(self, scope: dict[str, Any], body: bytes) -> tuple[int, list[tuple[bytes, bytes]], list[bytes]]:
        sent = False
        status = 500
        out_headers: list[tuple[bytes, bytes]] = []
        chunks: list[bytes] = []
        done = asyncio.Event()

        async def receive() -> dict[str, Any]:
            nonlocal sent
            if not sent:
                sent = True
                return {"type": "http.request", "body": body, "more_body": False}
            await done.wait()  # the app waits for a disconnect only after it answered
            return {"type": "http.disconnect"}

        async def send(message: dict[str, Any]) -> None:
            nonlocal status, out_headers
            if message["type"] == "http.response.start":
                status = int(message["status"])
                out_headers = list(message.get("headers", ()))
            elif message["type"] == "http.response.body":
                chunks.append(bytes(message.get("body", b"")))
                if not message.get("more_body", False):
                    done.set()

        try:
            await self.app(scope, receive, send)
        except Exception as exc:  # what a server would answer with a 500
            raise httpx.TransportError(f"the embedded service failed: {type(exc).__name__}: {exc}") from exc
        finally:
            done.set()
        return status, out_headers, chunks

    def get(self, path: str, **kw: Any) -> EmbeddedResponse:
        return self.request("GET", path, **kw)

    def post(self, path: str, **kw: Any) -> EmbeddedResponse:
        return self.request("POST", path, **kw)

    def put(self, path: str, **kw: Any) -> EmbeddedResponse:
        return self.request("PUT", path, **kw)

    def delete(self, path: str, **kw: Any) -> EmbeddedResponse:
        return self.request("DELETE", path, **kw)

    def close(self) -> None:
        """Run the app's shutdown and close the loop (idempotent)."""
        with self._lock:
            if self._loop.is_closed():
                return
            try:
                self._loop.run_until_complete(self._lifespan.__aexit__(None, None, None))
            finally:
                try:
                    self._loop.run_until_complete(self._loop.shutdown_default_executor())
                finally:
                    self._loop.close()

    def __enter__(self) -> EmbeddedClient:
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()


Client = httpx.Client | EmbeddedClient


def embedded_client(
    *, database_url: str | None = None, api_key: str | None = None, settings: Mapping[str, Any] | None = None
) -> tuple[EmbeddedClient, str | None]:
    """A client of an in-process service; returns (client, temp folder to remove or None).

    The in-process service gets its own random key unless ``api_key`` is given (no environment
    needed); it decides on the client's thread (``create_app(..., decide_inline=True)``): one
    client, one request at a time, so there is nothing to hand off to a thread pool. Its temporary
    database (none named) is a scratch file: commits do not wait for the disk
    (``create_app(..., scratch_database=True)``)."""
    api_key = api_key or secrets.token_urlsafe(24)
    from app.main import create_app
    from app.settings import Settings

    tmp = None
    if database_url is None:
        tmp = tempfile.mkdtemp(prefix="dispatch-embedded-")
        database_url = f"sqlite:///{Path(tmp) / 'dispatch.db'}"
    cfg = Settings(database_url=database_url, api_key=api_key, log_level="warning", **dict(settings or {}))
    try:
        app = create_app(cfg, decide_inline=True, scratch_database=tmp is not None)
        client = EmbeddedClient(app, headers={"X-API-Key": api_key})
    except BaseException:
        if tmp is not None:
            shutil.rmtree(tmp, ignore_errors=True)
        raise
    return client, tmp


def warehouse_definition(
    wh: Warehouse, state: EpochState, policy: str, policy_options: Mapping[str, Any] | None, warehouse_id: str
) -> dict[str, Any]:
    """The service's warehouse definition of the simulated floor: layout, parameters, fleet, policy."""
    sc = wh.scenario
    layout: Any = (
        sc.layout if sc.layout in PRESET_NAMES and load_layout(sc.layout) == wh.layout else wh.layout.to_dict()
    )
    params: dict[str, Any] = {k: getattr(sc, k) for k in PARAMETER_FIELDS if k != "reward_beta"}
    if sc.reward_beta is not None:
        params["reward_beta"] = sc.reward_beta
    params["semantics"] = sc.semantics.to_dict()
    fleet = [
        {"id": w.id, "kind": w.kind.value, "node": w.node, "capacity": w.capacity, "battery": w.battery}
        for w in state.workers
    ]
    return {
        "id": warehouse_id,
        "name": sc.name,
        "layout": layout,
        "parameters": params,
        "fleet": fleet,
        "policy": {"name": policy, **dict(policy_options or {})},
    }


class ServiceDispatcher:
    """A policy stand-in that asks the dispatch service (embedded or over HTTP) for every epoch's decisions."""

    def __init__(
        self,
        client: Client,
        policy: str,
        *,
        mode: str = "http",
        policy_options: Mapping[str, Any] | None = None,
        warehouse_prefix: str = "sim",
        cleanup_dir: str | None = None,
        owns_client: bool = True,
        delete_finished_days: bool = False,
    ) -> None:
        self.client = client
        self.policy = policy
        self.name = policy
        self.mode = mode
        self.policy_options = dict(policy_options or {})
        self.prefix = warehouse_prefix
        self.warehouse_id: str | None = None
        self.warehouse_ids: list[str] = []
        self.latencies_ms: list[float] = []
        self._carried: dict[str, list[str]] = {}
        self._onboard: dict[str, set[str]] = {}
        #: the status last reported per worker (a worker back to ``available`` says so once)
        self._status: dict[str, WorkerStatus] = {}
        self._cleanup_dir = cleanup_dir
        self._owns_client = owns_client
        #: delete a day's warehouse on the service when the next day starts (a throw-away service:
        #: its engines and database then hold one day per dispatcher, not every day replayed)
        self.delete_finished_days = delete_finished_days

    # ------------------------------------------------------------------ protocol
    def decide(self, state: EpochState) -> Decision:
        if state.epoch == 0 or self.warehouse_id is None:
            self._start_day(state)
        body = self.epoch_body(state)
        t0 = time.perf_counter()
        resp = self._post(f"/v1/warehouses/{self.warehouse_id}/epoch", body)
        self.latencies_ms.append((time.perf_counter() - t0) * 1000.0)
        return self._decision(state, resp)

    # ------------------------------------------------------------------ pieces
    def _post(self, path: str, body: dict[str, Any]) -> dict[str, Any]:
        try:
            r = self.client.post(path, json=body)
        except httpx.HTTPError as exc:
            raise TransportError(f"{self.mode} service: {path}: {exc}") from exc
        if r.status_code >= 400:
            raise TransportError(f"{self.mode} service: {path}: {r.status_code} {r.text[:500]}")
        return r.json()

    def _start_day(self, state: EpochState) -> None:
        if self.delete_finished_days and self.warehouse_id is not None:
            self._delete(self.warehouse_id)
            self.warehouse_id = None
        wid = f"{self.prefix}-{self.policy}-{uuid.uuid4().hex[:10]}"
        self._post(
            "/v1/warehouses", warehouse_definition(state.warehouse, state, self.policy, self.policy_options, wid)
        )
        self.warehouse_id = wid
        self.warehouse_ids.append(wid)
        self._carried = {w.id: [] for w in state.workers}
        self._onboard = {w.id: set() for w in state.workers}
        self._status = {w.id: WorkerStatus.AVAILABLE for w in state.workers}

    def _delete(self, warehouse_id: str) -> None:
        try:
            r = self.client.delete(f"/v1/warehouses/{warehouse_id}")
        except httpx.HTTPError as exc:
            raise TransportError(f"{self.mode} service: delete {warehouse_id}: {exc}") from exc
        if r.status_code >= 400 and r.status_code != 404:
            raise TransportError(f"{self.mode} service: delete {warehouse_id}: {r.status_code} {r.text[:500]}")

    def epoch_body(self, state: EpochState) -> dict[str, Any]:
        """The floor's telemetry, the epoch's new orders and cancellations, as the service's epoch request.

        A :class:`~sim_client.floor.FloorState` (what ``simulate_day`` hands over) says what the
        WMS reports: the new orders (not those the floor offers again after their worker became
        unavailable: the service re-plans those itself), the cancelled ids, each worker's picks and
        drop-offs (with their minutes). For a plain ``EpochState`` the picks and drop-offs are
        inferred from what each worker carried at the last answer."""
        report = state if isinstance(state, FloorState) else None
        workers = []
        for w in state.workers:
            if report is not None:
                picked = list(report.picked.get(w.id, ()))
                delivered: list[Any] = [{"id": i, "at": at} for i, at in report.delivered.get(w.id, ())]
            else:
                now_ids = {o.id for o in w.pending} | {o.id for o in w.onboard}
                prev_onboard = self._onboard.get(w.id, set())
                picked = [o.id for o in w.onboard if o.id not in prev_onboard]
                delivered = [i for i in self._carried.get(w.id, []) if i not in now_ids]
            # a battery sensor reads 0 at worst (the domain keeps a battery run below 0 negative, as a flag)
            t: dict[str, Any] = {"id": w.id, "node": w.node, "battery": max(0.0, w.battery), "charging": w.charging}
            if w.to_next > 0:
                t["next_node"] = w.next_node
                t["to_next"] = w.to_next
            if picked:
                t["picked"] = picked
            if delivered:
                t["delivered"] = delivered
            if w.status is not WorkerStatus.AVAILABLE or self._status.get(w.id, WorkerStatus.AVAILABLE) is not w.status:
                t["status"] = w.status.value
            self._status[w.id] = w.status
            workers.append(t)
        orders = []
        for o in report.new_orders if report is not None else state.orders:
            item: dict[str, Any] = {"id": o.id, "node": o.node, "human_only": o.human_only, "deadline": o.deadline}
            if o.arrival != state.now:
                item["arrival"] = o.arrival
            orders.append(item)
        body: dict[str, Any] = {"epoch": state.epoch, "time": state.now, "orders": orders, "workers": workers}
        if report is not None and report.cancelled:
            body["cancelled"] = list(report.cancelled)
        return body

    def _decision(self, state: EpochState, resp: Mapping[str, Any]) -> Decision:
        known: dict[str, Order] = {o.id: o for o in state.orders}
        for w in state.workers:
            for o in w.pending + w.onboard:
                known[o.id] = o
        actions: dict[str, Action] = {}
        routes: dict[str, tuple[Order, ...]] = {}
        by_worker = {w.id: w for w in state.workers}
        for d in resp["decisions"]:
            wid = d["worker_id"]
            kind = ActionKind(d["action"])
            try:
                route = tuple(known[s["order_id"]] for s in d.get("route") or ())
                new = tuple(known[i] for i in d["new_order_ids"])
            except KeyError as exc:
                why = f"epoch {state.epoch}: worker {wid}: unknown order {exc} in the answer"
                raise TransportError(f"{self.mode} service: {why}") from None
            routes[wid] = route
            if kind is ActionKind.ASSIGN:
                minutes = float(d["dropoff_eta"]) - state.now if d["dropoff_eta"] is not None else 0.0
                actions[wid] = Action(ActionKind.ASSIGN, Batch(new, route, minutes))
            else:
                actions[wid] = CHARGE if kind is ActionKind.CHARGE else HOLD
            w = by_worker[wid]
            self._onboard[wid] = {o.id for o in w.onboard}
            self._carried[wid] = [o.id for o in w.pending + w.onboard] + list(d["new_order_ids"])
        solve = resp["solve"]
        return Decision(
            actions,
            objective=solve.get("objective"),
            solve_ms=float(solve.get("solve_ms", 0.0)),
            fallback=bool(solve.get("fallback", False)),
            optimal=bool(solve.get("optimal", True)),
            info={
                "transport": self.mode,
                "latency_ms": self.latencies_ms[-1],
                "model_version": solve.get("model_version"),
            },
            routes=routes,
        )

    # ------------------------------------------------------------------ life cycle
    def close(self) -> None:
        if self._owns_client:
            self.client.close()
        if self._cleanup_dir is not None:
            shutil.rmtree(self._cleanup_dir, ignore_errors=True)
            self._cleanup_dir = None

    def __enter__(self) -> ServiceDispatcher:
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()


class EmbeddedService:
    """One in-process service (one app, one database) shared by the dispatchers of several policies.

    A replay process starts it once: every policy's days become warehouses on the same
    service (its policies and value models are built once per process), instead of one
    application start-up, database and migration run per policy. ``dispatcher(policy)``
    hands out dispatchers that use its client; ``close()`` stops the service and removes
    its temporary database.
    """

    def __init__(self, *, database_url: str | None = None, api_key: str | None = None) -> None:
        self.client, self._tmp = embedded_client(database_url=database_url, api_key=api_key)
        self._dispatchers: list[ServiceDispatcher] = []

    def dispatcher(self, policy_name: str, policy_options: Mapping[str, Any] | None = None) -> ServiceDispatcher:
        """A dispatcher for ``policy_name`` on this service; on a temporary database each day's
        warehouse is deleted when the dispatcher's next day starts."""
        d = ServiceDispatcher(
            self.client,
            policy_name,
            mode="embedded",
            policy_options=policy_options,
            owns_client=False,
            delete_finished_days=self._tmp is not None,
        )
        self._dispatchers.append(d)
        return d

    def close(self) -> None:
        for d in self._dispatchers:
            d.close()
        self._dispatchers.clear()
        self.client.close()
        if self._tmp is not None:
            shutil.rmtree(self._tmp, ignore_errors=True)
            self._tmp = None

    def __enter__(self) -> EmbeddedService:
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()


def make_dispatcher(
    policy_name: str,
    mode: str = "embedded",
    url: str | None = None,
    *,
    api_key: str | None = None,
    database_url: str | None = None,
    policy_options: Mapping[str, Any] | None = None,
    timeout_s: float = 60.0,
    settings: Mapping[str, Any] | None = None,
) -> ServiceDispatcher:
    """A dispatcher for ``simulate_day`` that asks the service: ``mode`` ``embedded`` (in-process app,
    temporary SQLite file unless ``database_url``) or ``http`` (``url`` of a running service).

    ``api_key`` defaults to ``$DISPATCH_API_KEY`` (http: required one way or the other) or a
    random private key (embedded);
    ``policy_options`` go into the warehouse's policy (``model``, ``time_limit_s``); ``settings``
    override the embedded service's settings (e.g. ``model_path``: the model file it serves). Close it
    (or use it as a context manager) to stop the embedded service.
    """
    if mode not in MODES:
        raise ValueError(f"transport must be one of {', '.join(MODES)}, got {mode!r}")
    if mode == "http":
        if not url:
            raise ValueError("the http transport needs --url http://HOST:PORT")
        key = api_key or (environment().api_key or "").strip()
        if not key:
            raise ValueError("the http transport needs the service's API key: set DISPATCH_API_KEY")
        http = httpx.Client(base_url=url.rstrip("/"), headers={"X-API-Key": key}, timeout=timeout_s)
        return ServiceDispatcher(http, policy_name, mode="http", policy_options=policy_options)
    client, tmp = embedded_client(database_url=database_url, api_key=api_key, settings=settings)
    return ServiceDispatcher(client, policy_name, mode="embedded", policy_options=policy_options, cleanup_dir=tmp)


def service_options(transport: Transport, options: Mapping[str, Any]) -> tuple[dict[str, Any], dict[str, Any] | None]:
    """A replay's options of one policy as (the warehouse's policy options, the embedded service's settings or None).

    A model file given by path is served as it is by an embedded service of its own; a remote service
    looks the file's name up in its own model folder (``DISPATCH_MODEL_PATH``)."""
    opts = {k: v for k, v in options.items() if k in ("time_limit_s", "model_path")}
    settings: dict[str, Any] | None = None
    if "model_path" in opts:
        path = Path(opts.pop("model_path"))
        if transport is Transport.embedded:
            settings = {"model_path": str(path.resolve())}
        else:
            opts["model"] = path.name
    return opts, settings


def replay_dispatcher(
    transport: Transport,
    policy: str,
    url: str | None,
    options: Mapping[str, Any],
    shared: Callable[[], EmbeddedService],
) -> ServiceDispatcher:
    """The service dispatcher of a replay's ``policy``: on the ``shared`` embedded service, or (http, or an embedded
    service serving a model file given by path) one of its own."""
    opts, settings = service_options(transport, options)
    if transport is Transport.embedded and settings is None:
        return shared().dispatcher(policy, policy_options=opts or None)
    return make_dispatcher(policy, transport.value, url, policy_options=opts or None, settings=settings)
