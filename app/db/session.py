"""Engines and sessions: one cached engine per database URL, migrated to the Alembic head on first use.

This layer only receives URLs; the default one (``DISPATCH_DATABASE_URL`` or ``var/dispatch.db``) is
``app.settings.default_database_url``.
"""

from __future__ import annotations

import threading
from pathlib import Path

from alembic import command
from alembic.config import Config
from alembic.runtime.migration import MigrationContext
from alembic.script import ScriptDirectory
from alembic.util import CommandError
from sqlalchemy import Engine, create_engine, event
from sqlalchemy.engine import URL, make_url
from sqlalchemy.exc import SQLAlchemyError
from sqlalchemy.orm import Session, sessionmaker
from sqlalchemy.pool import NullPool, StaticPool

import app

MIGRATIONS_DIR = Path(app.__file__).resolve().parent.parent / "migrations"

_engines: dict[str, Engine] = {}
_engines_lock = threading.Lock()


class DatabaseUnavailable(RuntimeError):
    """The database URL cannot be parsed, reached, opened or migrated."""


def is_sqlite_memory(url: URL) -> bool:
    """True for SQLite URLs that name an in-memory database."""
    if url.get_backend_name() != "sqlite":
        return False
    database = url.database or ""
    return database in ("", ":memory:") or "mode=memory" in database or url.query.get("mode") == "memory"


def sqlite_file_path(url: str | URL) -> Path | None:
    """The file of a SQLite file URL (absolute), or None for other URLs and in-memory SQLite."""
    parsed = make_url(url) if isinstance(url, str) else url
    if parsed.get_backend_name() != "sqlite" or is_sqlite_memory(parsed):
        return None
    database = parsed.database or ""
    if database.startswith("file:"):  # URI filename (``?uri=true``): leave it to SQLite
        return None
    return Path(database).expanduser().resolve()


def safe_url(url: str | URL) -> str:
    """The URL with any password masked, for messages."""
    try:
        parsed = make_url(url) if isinstance(url, str) else url
    except SQLAlchemyError:
        return str(url)
    return parsed.render_as_string(hide_password=True)


def _normalise(url: str) -> URL:
    parsed = make_url(url)
    path = sqlite_file_path(parsed)
    if path is not None:
        parsed = parsed.set(database=str(path))
    return parsed


def _reason(exc: BaseException) -> str:
    orig = getattr(exc, "orig", None)
    text = str(orig if orig is not None else exc).strip() or type(exc).__name__
    return text.splitlines()[0]


def _enable_sqlite_foreign_keys(dbapi_connection, _record) -> None:  # type: ignore[no-untyped-def]
    cursor = dbapi_connection.cursor()
    try:
        cursor.execute("PRAGMA foreign_keys=ON")
    finally:
        cursor.close()


def _create_engine(url: URL, *, foreign_keys: bool = True, pooled: bool = True) -> Engine:
    if url.get_backend_name() != "sqlite":
        return create_engine(url, pool_pre_ping=True) if pooled else create_engine(url, poolclass=NullPool)
    kwargs: dict = {"connect_args": {"check_same_thread": False, "timeout": 30}}
    if is_sqlite_memory(url):
        kwargs["poolclass"] = StaticPool  # one shared connection, or each checkout sees an empty database
    elif not pooled:
        kwargs["poolclass"] = NullPool
    engine = create_engine(url, **kwargs)
    if foreign_keys:
        event.listen(engine, "connect", _enable_sqlite_foreign_keys)
    return engine


def alembic_config(url: str | URL) -> Config:
    """An Alembic configuration for the repository's ``migrations`` folder and this URL."""
    if not (MIGRATIONS_DIR / "env.py").is_file():
        raise DatabaseUnavailable(f"Alembic migrations not found at {MIGRATIONS_DIR}")
    cfg = Config()
    cfg.set_main_option("script_location", str(MIGRATIONS_DIR))
    rendered = url.render_as_string(hide_password=False) if isinstance(url, URL) else url
    cfg.set_main_option("sqlalchemy.url", rendered.replace("%", "%%"))
    return cfg


def _at_head(engine: Engine, cfg: Config) -> bool:
    heads = set(ScriptDirectory.from_config(cfg).get_heads())
    with engine.connect() as conn:
        current = set(MigrationContext.configure(conn).get_current_heads())
    return current == heads


def _migrate(engine: Engine, url: URL) -> None:
    cfg = alembic_config(url)
    if _at_head(engine, cfg):
        return
    if is_sqlite_memory(url):
        # The in-memory database lives on the engine's single connection: migrate through it.
        with engine.begin() as conn:
            cfg.attributes["connection"] = conn
            command.upgrade(cfg, "head")
        return
    # A separate connection without the foreign-key pragma, as Alembic's batch mode on SQLite wants.
    migrator = _create_engine(url, foreign_keys=False, pooled=False)
    try:
        try:
            with migrator.begin() as conn:
                cfg.attributes["connection"] = conn
                command.upgrade(cfg, "head")
        except (SQLAlchemyError, CommandError):
            # Another process may have migrated the same database at the same moment.
            if not _at_head(engine, alembic_config(url)):
                raise
    finally:
        migrator.dispose()


def make_engine(url: str) -> Engine:
    """The process-wide engine for ``url``, created on first use and migrated to the Alembic head.

    Raises ``DatabaseUnavailable`` (one-line message) when the URL is malformed, its driver is
    missing, the database cannot be opened, or the migrations fail.
    """
    try:
        parsed = _normalise(url)
    except SQLAlchemyError as exc:
        raise DatabaseUnavailable(f"invalid database URL {url!r}: {_reason(exc)}") from exc
    key = parsed.render_as_string(hide_password=False)
    with _engines_lock:
        engine = _engines.get(key)
        if engine is not None:
            return engine
        path = sqlite_file_path(parsed)
        if path is not None and not path.parent.is_dir():
            raise DatabaseUnavailable(f"cannot open database {safe_url(parsed)}: folder {path.parent} does not exist")
        engine = None
        try:
            engine = _create_engine(parsed)
            _migrate(engine, parsed)
        except (SQLAlchemyError, CommandError, ImportError, OSError) as exc:
            if engine is not None:
                engine.dispose()
            raise DatabaseUnavailable(f"cannot open database {safe_url(parsed)}: {_reason(exc)}") from exc
        _engines[key] = engine
        return engine


def dispose_engines() -> None:
    """Dispose and forget every cached engine (tests, forked workers)."""
    with _engines_lock:
        for engine in _engines.values():
            engine.dispose()
        _engines.clear()


def session_factory(engine: Engine) -> sessionmaker[Session]:
    """A session factory bound to ``engine`` whose objects stay readable after commit."""
    return sessionmaker(bind=engine, expire_on_commit=False)
