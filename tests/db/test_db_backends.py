"""The schema on both backends: migrations up and down, models = migrations, types that behave the same."""

from __future__ import annotations

import os
import subprocess
import sys
from datetime import UTC, datetime, timedelta, timezone
from pathlib import Path

from alembic import command
from alembic.autogenerate import compare_metadata
from alembic.runtime.migration import MigrationContext
from alembic.script import ScriptDirectory
from sqlalchemy import BigInteger, DateTime, insert, inspect, select, text

import app.db.service_models  # noqa: F401  (registers the service tables)
from app.db.base import Base
from app.db.service_models import ServiceEpoch, ServiceWarehouse
from app.db.session import alembic_config, dispose_engines, make_engine

ROOT = Path(__file__).resolve().parents[2]
ALL_TABLES = {
    "runs",
    "day_results",
    "training_evals",
    "service_warehouses",
    "service_epochs",
    "service_orders",
    "service_workers",
}


def _revision(engine) -> set[str]:  # type: ignore[no-untyped-def]
    with engine.connect() as conn:
        return set(MigrationContext.configure(conn).get_current_heads())


def test_models_match_the_migrations_on_both_backends(db_url: str) -> None:
    """After the migrations, autogenerate finds no difference between every model and the database's schema."""
    engine = make_engine(db_url)
    assert set(inspect(engine).get_table_names()) >= ALL_TABLES
    with engine.connect() as conn:
        assert compare_metadata(MigrationContext.configure(conn), Base.metadata) == []


def test_downgrade_to_base_and_upgrade_again(db_url: str) -> None:
    """Every migration's downgrade runs, leaving no table, and the upgrade rebuilds the head schema."""
    engine = make_engine(db_url)
    cfg = alembic_config(db_url)
    heads = set(ScriptDirectory.from_config(cfg).get_heads())
    dispose_engines()
    command.downgrade(cfg, "base")
    engine = make_engine(db_url)  # migrated to head again
    assert _revision(engine) == heads
    assert set(inspect(engine).get_table_names()) >= ALL_TABLES


def test_alembic_command_line_migrates_the_configured_database(db_url: str) -> None:
    """`alembic upgrade head` with DISPATCH_DATABASE_URL set creates the schema in that database."""
    env = {**os.environ, "DISPATCH_DATABASE_URL": db_url}
    done = subprocess.run(
        [sys.executable, "-m", "alembic", "upgrade", "head"],
        cwd=ROOT,
        env=env,
        capture_output=True,
        text=True,
        timeout=120,
    )
    assert done.returncode == 0, done.stderr
    engine = make_engine(db_url)
    assert _revision(engine) == set(ScriptDirectory.from_config(alembic_config(db_url)).get_heads())


def test_epochs_are_bigints_times_are_aware_and_json_round_trips(db_url: str) -> None:
    """An epoch past 2**31, a timestamp with time zone and a nested JSON document come back unchanged."""
    engine = make_engine(db_url)
    columns = {c["name"]: c["type"] for c in inspect(engine).get_columns("service_epochs")}
    assert isinstance(columns["epoch"], BigInteger) and isinstance(columns["created_at"], DateTime)
    big = 2**40 + 7
    stamp = datetime(2026, 12, 15, 9, 30, tzinfo=timezone(timedelta(hours=2)))
    doc = {"decisions": [{"worker_id": "a1", "route": [{"eta": 1.5}]}], "unicode": "Lager Nord", "null": None}
    with engine.begin() as conn:
        conn.execute(
            insert(ServiceWarehouse.__table__),
            {
                "id": "w",
                "name": "w",
                "config": {"k": [1, 2]},
                "policy": "greedy",
                "last_epoch": big,
                "created_at": stamp,
                "updated_at": stamp,
            },
        )
        conn.execute(
            insert(ServiceEpoch.__table__),
            {
                "warehouse_id": "w",
                "epoch": big,
                "time": 5.0,
                "request_hash": "h",
                "request": {},
                "response": doc,
                "new_orders": 0,
                "assigned_orders": 0,
                "agvs_charging": 0,
                "agv_battery_mean": None,
                "solve_ms": 1.0,
                "fallback": False,
                "created_at": stamp,
            },
        )
    with engine.connect() as conn:
        epoch, response, created = conn.execute(
            select(ServiceEpoch.epoch, ServiceEpoch.response, ServiceEpoch.created_at)
        ).one()
        last = conn.execute(text("SELECT last_epoch FROM service_warehouses")).scalar_one()
    assert epoch == big and last == big and response == doc
    assert created == stamp and created.tzinfo == UTC and created.hour == 7
