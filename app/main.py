"""The FastAPI application: ``create_app()`` builds it from settings; ``app`` is what uvicorn serves.

Start-up (lifespan): read the settings, open the database and apply the Alembic migrations
to head (on a SQLite file, start the thread that checkpoints its WAL, app.wal_checkpoint), build
the service, load every stored warehouse (their policies and value models built once), create
the configured default warehouse if it is missing, start the decision workers (each warms up
before its first epoch, app.engine.warmup), then freeze what it built out of the cyclic garbage
collector (``gc.freeze()``). Run with
``uvicorn app.main:app`` (the ``app`` object builds itself from ``DISPATCH_*`` variables
on start-up) or ``sim_client serve``.

Without ``DISPATCH_API_KEY`` (or with a blank one) the service does not start: building
``app.main:app`` prints one line saying so and exits with code 2. Keys never reach a log:
a filter on the uvicorn and dispatch loggers masks ``api_key=...`` in every record (the
WebSocket's query key would otherwise be in the access lines).
"""

from __future__ import annotations

import gc
import logging
import re
import sys
from collections.abc import AsyncIterator, Awaitable, Callable
from contextlib import asynccontextmanager
from typing import Any

from fastapi import FastAPI, Request
from fastapi.encoders import jsonable_encoder
from fastapi.exceptions import RequestValidationError
from fastapi.openapi.docs import get_swagger_ui_html
from fastapi.responses import HTMLResponse, JSONResponse
from sqlalchemy import Engine, event
from sqlalchemy.exc import SQLAlchemyError

from app.api.dashboard import dashboard
from app.api.hub import StreamHub
from app.api.metrics import metrics as metrics_router
from app.api.pg_stream import PgStreamHub
from app.api.routes import api, default_epoch, health
from app.api.stream import stream
from app.db.session import DatabaseUnavailable, make_engine, safe_url, session_factory, sqlite_file_path
from app.engine.config import build_config
from app.engine.errors import EpochConflict, FleetConflict, InputError, NotFound, WarehouseExists
from app.engine.service import DispatchService
from app.engine.warmup import warm_provider
from app.logging_setup import configure as configure_logging
from app.observability import EpochObserver, ReloadCollector, epoch_hook, fleet_hook
from app.settings import Settings, SettingsError, load_settings
from app.wal_checkpoint import start_checkpointer

log = logging.getLogger("dispatch")

ASGIApp = Callable[
    [dict[str, Any], Callable[[], Awaitable[dict[str, Any]]], Callable[[dict[str, Any]], Awaitable[None]]],
    Awaitable[None],
]


class BodyLimit:
    """Pure ASGI middleware: a request body over ``limit`` bytes gets 413 (declared or streamed)."""

    def __init__(self, app: ASGIApp, default: int = 2_000_000) -> None:
        self.app = app
        self.default = default

    async def __call__(self, scope, receive, send):  # type: ignore[no-untyped-def]
        if scope["type"] != "http":
            return await self.app(scope, receive, send)
        state = getattr(scope.get("app"), "state", None)
        limit = getattr(state, "body_limit", self.default)
        for name, value in scope.get("headers", ()):
            if name == b"content-length":
                try:
                    declared = int(value)
                except ValueError:
                    declared = 0
                if declared > limit:
                    return await self._refuse(send, limit)
        seen = 0
        too_big = False

        async def limited():  # type: ignore[no-untyped-def]
            nonlocal seen, too_big
            msg = await receive()
            if msg["type"] == "http.request":
                seen += len(msg.get("body", b""))
                if seen > limit:
                    too_big = True
                    raise _TooLarge
            return msg

        started = False
        refused = False

        async def tracking_send(msg):  # type: ignore[no-untyped-def]
            # once the body went over the limit, whatever the app answers (FastAPI turns the
            # interrupted read into a 400) is replaced by the 413
            nonlocal started, refused
            if too_big and not started:
                if not refused:
                    refused = True
                    await self._refuse(send, limit)
                return
            if msg["type"] == "http.response.start":
                started = True
            await send(msg)

        try:
            await self.app(scope, limited, tracking_send)
        except Exception:
            if not (too_big and not started):
                raise
        if too_big and not started and not refused:
            await self._refuse(send, limit)

    @staticmethod
    async def _refuse(send, limit):  # type: ignore[no-untyped-def]
        body = b'{"detail":"request body too large (limit %d bytes)"}' % limit
        await send(
            {
                "type": "http.response.start",
                "status": 413,
                "headers": [(b"content-type", b"application/json"), (b"content-length", str(len(body)).encode())],
            }
        )
        await send({"type": "http.response.body", "body": body})


class _TooLarge(Exception):
    pass


_KEY_IN_URL = re.compile(r"(api_key=)[^&\s\"']+", re.IGNORECASE)


def redact(text: str) -> str:
    """``text`` with every ``api_key=...`` value masked."""
    return _KEY_IN_URL.sub(r"\1***", text)


class RedactKeys(logging.Filter):
    """Masks ``api_key=...`` in a log record's message and arguments (uvicorn logs WebSocket URLs with their query)."""

    def filter(self, record: logging.LogRecord) -> bool:
        if isinstance(record.msg, str):
            record.msg = redact(record.msg)
        if isinstance(record.args, tuple):
            record.args = tuple(redact(a) if isinstance(a, str) else a for a in record.args)
        elif isinstance(record.args, dict):
            record.args = {k: redact(v) if isinstance(v, str) else v for k, v in record.args.items()}
        return True


_REDACTOR = RedactKeys()
LOGGERS = ("uvicorn", "uvicorn.error", "uvicorn.access", "dispatch", "dispatch.service")


def install_redaction() -> None:
    """Put the key filter on the service's and uvicorn's loggers and on the root handlers (idempotent)."""
    for name in LOGGERS:
        lg = logging.getLogger(name)
        if _REDACTOR not in lg.filters:
            lg.addFilter(_REDACTOR)
        for h in lg.handlers:
            if _REDACTOR not in h.filters:
                h.addFilter(_REDACTOR)
    for h in logging.getLogger().handlers:
        if _REDACTOR not in h.filters:
            h.addFilter(_REDACTOR)


def _sqlite_pragmas(dbapi_connection, _record) -> None:  # type: ignore[no-untyped-def]
    _set_pragmas(dbapi_connection, "NORMAL")


def _scratch_sqlite_pragmas(dbapi_connection, _record) -> None:  # type: ignore[no-untyped-def]
    _set_pragmas(dbapi_connection, "OFF")


def _set_pragmas(dbapi_connection: Any, synchronous: str) -> None:
    cursor = dbapi_connection.cursor()
    try:
        cursor.execute("PRAGMA journal_mode=WAL")
        cursor.execute(f"PRAGMA synchronous={synchronous}")
    finally:
        cursor.close()


def tune_sqlite(engine: Engine, *, scratch: bool = False) -> None:
    """WAL journal + ``synchronous=NORMAL`` on a SQLite file: a commit stays durable across a
    process crash (SIGKILL) and costs about a millisecond instead of two fsyncs.

    ``scratch``: the file is thrown away when the app stops (the embedded service's temporary
    database): ``synchronous=OFF``, no commit or checkpoint waits for the disk (the same rows; a
    process crash still loses nothing committed, only an operating-system crash could)."""
    if engine.dialect.name != "sqlite" or sqlite_file_path(engine.url) is None:
        return
    wanted, other = (
        (_scratch_sqlite_pragmas, _sqlite_pragmas) if scratch else (_sqlite_pragmas, _scratch_sqlite_pragmas)
    )
    if not event.contains(engine, "connect", wanted):
        if event.contains(engine, "connect", other):
            event.remove(engine, "connect", other)
        event.listen(engine, "connect", wanted)
        engine.dispose()  # pooled connections were opened before the listener: reopen them tuned


def _errors(errors: list[tuple[tuple[str | int, ...], str]]) -> list[dict[str, Any]]:
    return [{"loc": list(loc), "msg": msg, "type": "value_error"} for loc, msg in errors]


def create_app(
    settings: Settings | None = None,
    served: bool = False,
    *,
    decide_inline: bool = False,
    scratch_database: bool = False,
) -> FastAPI:
    """Build the application; the settings default to the ``DISPATCH_*`` environment, read at start-up.

    ``served``: the app is served over HTTP (``uvicorn app.main:app``): ``DISPATCH_DECISION_MODE=auto``
    decides in worker processes; an app embedded in another program (``sim_client``'s embedded
    transport) decides in threads.

    ``decide_inline``: decide and write each epoch on the event loop instead of the decision
    pool, for an app with a single caller that waits for every answer (the simulator's
    embedded service, ``sim_client.transports.EmbeddedClient``): the same work, without two
    thread hand-offs per request. A server never sets it (one slow epoch would stall every
    other request).

    ``scratch_database``: the database is a temporary SQLite file removed after the app stops (the
    embedded service's own): its commits do not wait for the disk (``tune_sqlite(scratch=True)``)."""

    @asynccontextmanager
    async def lifespan(app: FastAPI) -> AsyncIterator[None]:
        service, hub = await _start(app, settings or load_settings(), served, decide_inline, scratch_database)
        try:
            yield
        finally:
            await hub.stop()
            service.close()
            if app.state.wal is not None:
                app.state.wal.stop()

    app = FastAPI(
        title="Mixed human/AGV dispatch service",
        version="0.1.0",
        description="Answers each decision epoch of a warehouse with one decision per worker (NeurADP or benchmark "
        "policies).",
        lifespan=lifespan,
        docs_url=None,
        redoc_url=None,
        openapi_url=None,
    )
    app.add_middleware(BodyLimit)  # type: ignore[arg-type]  # limit: app.state.body_limit, set at start-up
    for router in (health, api, default_epoch, stream, metrics_router, dashboard):
        app.include_router(router)
    _add_docs(app)
    for exc_class, handler in ERROR_HANDLERS:
        app.add_exception_handler(exc_class, handler)
    return app


async def _start(
    app: FastAPI, cfg: Settings, served: bool, inline: bool, scratch: bool = False
) -> tuple[DispatchService, StreamHub | PgStreamHub]:
    """The start-up: logging, the database (migrated to head), the stream hub, the service with every stored
    warehouse and the default one, the metrics; what it built is put on ``app.state`` and frozen out of the
    cyclic garbage collector."""
    configure_logging(cfg.log_level, cfg.log_format)
    install_redaction()
    # the deciding threads run Python (enumeration, model building) holding the GIL; a shorter switch
    # interval lets the event loop take it back sooner (benchmarks/load.py: /healthz p99 and throughput)
    sys.setswitchinterval(cfg.switch_interval_ms / 1000.0)
    url = cfg.resolved_database_url()
    engine = make_engine(url)  # applies the Alembic migrations to head
    tune_sqlite(engine, scratch=scratch)
    # SQLite's WAL checkpoints off the epochs' commits (a scratch file's commits do not wait for the disk anyway)
    app.state.wal = None if scratch else start_checkpointer(engine)
    sessions = session_factory(engine)
    # one stream across replicas on PostgreSQL (LISTEN/NOTIFY, the stored epochs as the log); one process on SQLite
    hub = (
        PgStreamHub(url, sessions, cfg.stream_queue)
        if engine.dialect.name == "postgresql"
        else StreamHub(cfg.stream_queue)
    )
    service = DispatchService(
        cfg, sessions, publish=hub.publish, listeners=hub.subscribers, served=served, inline=inline
    )
    n = service.load_all()
    await hub.start()
    service.ensure_default()
    service.start_workers()  # process mode: the decision workers start (and warm up) in the background
    if served and service.workers is None:  # deciding in threads: the policies of the stored warehouses warm up here
        warm_provider(service.policies, tuple(sorted({e.config.policy for e in service.engines.values()})))
    observer = EpochObserver()
    observer.registry.register(ReloadCollector(service.reloads))
    service.epoch_hooks.append(epoch_hook(observer))
    service.fleet_hooks.append(fleet_hook(observer))
    app.state.observer = observer
    app.state.settings = cfg
    app.state.hub = hub
    app.state.service = service
    app.state.body_limit = cfg.max_body_bytes
    # what start-up built (models, layouts, engines) lives as long as the process: keep it out of
    # the cyclic collector's scans, so its pauses in the deciding path stay short
    gc.collect()
    gc.freeze()
    log.info("dispatch service ready: database %s, %d warehouse(s) restored", safe_url(url), n)
    return service, hub


def _add_docs(app: FastAPI) -> None:
    """The schema and the docs page. They are public (they hold no data); the page never takes or shows a
    key: Swagger's "Authorize" button sends it in the X-API-Key header (or as a bearer token)."""

    @app.get("/openapi.json", include_in_schema=False)
    async def openapi() -> JSONResponse:
        return JSONResponse(app.openapi())

    @app.get("/docs", include_in_schema=False)
    async def docs() -> HTMLResponse:
        return get_swagger_ui_html(openapi_url="/openapi.json", title="dispatch API")


# ---------------------------------------------------------------------- errors as HTTP answers
async def _validation(_: Request, exc: RequestValidationError) -> JSONResponse:
    detail = [{k: v for k, v in e.items() if k in ("loc", "msg", "type")} for e in exc.errors()]
    return JSONResponse(status_code=422, content={"detail": jsonable_encoder(detail)})


async def _input(_: Request, exc: InputError) -> JSONResponse:
    return JSONResponse(status_code=422, content={"detail": _errors(exc.errors)})


async def _not_found(_: Request, exc: NotFound) -> JSONResponse:
    return JSONResponse(status_code=404, content={"detail": str(exc).strip("'\"")})


async def _conflict(_: Request, exc: EpochConflict | FleetConflict) -> JSONResponse:
    return JSONResponse(status_code=409, content={"detail": exc.reason})


async def _exists(_: Request, exc: WarehouseExists) -> JSONResponse:
    return JSONResponse(status_code=409, content={"detail": str(exc)})


async def _db(_: Request, exc: SQLAlchemyError) -> JSONResponse:
    log.error("database error: %s", type(exc).__name__)
    return JSONResponse(status_code=503, content={"detail": "database unavailable"})


async def _db_unavailable(_: Request, exc: DatabaseUnavailable) -> JSONResponse:
    return JSONResponse(status_code=503, content={"detail": "database unavailable"})


#: each error the routes may raise and the handler that answers it
ERROR_HANDLERS: tuple[tuple[type[Exception], Callable[..., Awaitable[JSONResponse]]], ...] = (
    (RequestValidationError, _validation),
    (InputError, _input),
    (NotFound, _not_found),
    (EpochConflict, _conflict),
    (FleetConflict, _conflict),
    (WarehouseExists, _exists),
    (SQLAlchemyError, _db),
    (DatabaseUnavailable, _db_unavailable),
)


def check_default_warehouse(cfg: Settings) -> None:
    """Build the configured default warehouse once (it is created on start-up): a definition the
    service would refuse is a :class:`SettingsError` naming the problem."""
    definition = cfg.default_warehouse_config()
    if definition is None:
        return
    try:
        build_config({**definition, "id": cfg.default_warehouse_id})
    except InputError as exc:
        raise SettingsError(f"DISPATCH_DEFAULT_WAREHOUSE: {exc}") from None


def _served_app() -> FastAPI:
    """The application uvicorn serves, its settings read from the environment now: a missing or blank
    key, or a default warehouse that cannot be built, is one line on stderr and exit code 2, not a traceback."""
    try:
        cfg = load_settings()
        check_default_warehouse(cfg)
    except SettingsError as exc:
        print(f"error: {exc}", file=sys.stderr)
        raise SystemExit(2) from None
    return create_app(cfg, served=True)


def __getattr__(name: str) -> Any:
    # ``app`` is built on first access (``uvicorn app.main:app``), so importing this module
    # (tests, the embedded transport) needs no environment.
    if name == "app":
        application = _served_app()
        globals()["app"] = application
        return application
    raise AttributeError(f"module {__name__!r} has no attribute {name!r}")
