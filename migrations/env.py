"""Alembic environment: the URL from the Alembic config (set by ``make_engine``) or the default database.

``make_engine`` passes its own connection in ``config.attributes["connection"]``; from the command
line (``alembic upgrade head``) an engine is made here from ``sqlalchemy.url``, or from
``app.settings.database_url_or_default`` (``$DISPATCH_DATABASE_URL`` or ``./var/dispatch.db``) when that is empty.
"""

from __future__ import annotations

import importlib
import importlib.util
from logging.config import fileConfig

from alembic import context
from sqlalchemy import create_engine, pool
from sqlalchemy.engine import Connection, make_url

import app.db.models  # noqa: F401  (registers the results tables on Base.metadata)
from app.db.base import Base
from app.settings import database_url_or_default

if importlib.util.find_spec("app.db.service_models") is not None:
    importlib.import_module("app.db.service_models")  # the service tables, once they exist

config = context.config

if config.config_file_name is not None and config.attributes.get("configure_logger", True):
    fileConfig(config.config_file_name, disable_existing_loggers=False)

target_metadata = Base.metadata


def _url() -> str:
    url = (config.get_main_option("sqlalchemy.url") or "").strip()
    return database_url_or_default(url)


def _is_sqlite(url: str) -> bool:
    return make_url(url).get_backend_name() == "sqlite"


def run_migrations_offline() -> None:
    """Emit the migration SQL for the configured URL without connecting."""
    url = _url()
    context.configure(
        url=url,
        target_metadata=target_metadata,
        literal_binds=True,
        dialect_opts={"paramstyle": "named"},
        render_as_batch=_is_sqlite(url),
    )
    with context.begin_transaction():
        context.run_migrations()


def _run_with(connection: Connection) -> None:
    context.configure(
        connection=connection,
        target_metadata=target_metadata,
        render_as_batch=connection.dialect.name == "sqlite",
    )
    with context.begin_transaction():
        context.run_migrations()


def run_migrations_online() -> None:
    """Migrate through the connection ``make_engine`` handed over, or through a fresh engine."""
    connection = config.attributes.get("connection")
    if connection is not None:
        _run_with(connection)
        return
    engine = create_engine(_url(), poolclass=pool.NullPool)
    try:
        with engine.begin() as conn:
            _run_with(conn)
    finally:
        engine.dispose()


if context.is_offline_mode():
    run_migrations_offline()
else:
    run_migrations_online()
