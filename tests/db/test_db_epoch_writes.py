"""The per-epoch writes of the service: SQLite's direct-to-cursor path stores exactly what SQLAlchemy's execute
stores."""

from __future__ import annotations

import re
import sqlite3
from datetime import UTC, datetime
from pathlib import Path

import pytest

from app.db import service_repo as repo
from app.db.service_models import ServiceEpoch, ServiceOrder, ServiceWarehouse, ServiceWorker
from app.db.session import make_engine, session_factory

TIMESTAMPS = {"created_at", "updated_at"}


def _order(i: int, epoch: int, status: str, **kw: object) -> dict:
    row = {
        "order_id": f"o{i}",
        "node": i,
        "arrival": 5.0 * epoch,
        "deadline": 5.0 * epoch + 15.0,
        "human_only": i % 2 == 0,
        "status": status,
        "worker_id": "w1" if status != "rejected" else None,
        "epoch": epoch,
        "picked_at": None,
        "delivered_at": None,
        "at_risk": False,
    }
    return {**row, **kw}


def _worker(wid: str, battery: float, pending: list[str], onboard: list[str]) -> dict:
    return {
        "worker_id": wid,
        "node": 3,
        "next_node": 4,
        "to_next": 0.25,
        "battery": battery,
        "charging": False,
        "pending": pending,
        "onboard": onboard,
    }


def _write(url: str) -> None:
    sessions = session_factory(make_engine(url))
    with sessions() as s, s.begin():
        repo.add_warehouse(
            s,
            warehouse_id="wh",
            name="wh",
            definition={"layout": "grid-10x10"},
            policy="hf-20",
            workers=[{"position": i, "kind": "agv", "capacity": 2, **_worker(f"w{i}", 100.0, [], [])} for i in (1, 2)],
        )
    epochs = [
        (
            [_order(1, 0, "assigned"), _order(2, 0, "rejected"), _order(3, 0, "assigned", at_risk=True)],
            [],
            [_worker("w1", 97.5, ["o1", "o3"], []), _worker("w2", 99.0, [], [])],
        ),
        (
            [_order(4, 1, "assigned")],
            [_order(1, 0, "picked", picked_at=6.5), _order(3, 0, "delivered", picked_at=7.0, delivered_at=9.25)],
            [_worker("w1", 95.0, ["o4"], ["o1"])],
        ),
    ]
    for e, (new, changed, workers) in enumerate(epochs):
        lock = None
        with sessions() as s, s.begin():
            lock = repo.lock_warehouse(s, warehouse_id="wh")
            repo.record_epoch(
                s,
                warehouse_id="wh",
                epoch=e,
                time=5.0 * e,
                request_hash=f"h{e}",
                request={"epoch": e, "orders": [o["order_id"] for o in new], "ünïcode": "✓"},
                response={"epoch": e, "decisions": [{"worker_id": "w1", "eta": 1.5, "none": None}]},
                summary={
                    "new_orders": len(new),
                    "assigned_orders": 1,
                    "agvs_charging": 0,
                    "agv_battery_mean": 97.25,
                    "solve_ms": 0.5,
                    "fallback": e == 1,
                },
                new_orders=new,
                changed_orders=changed,
                workers=workers,
            )
        assert lock is not None and lock.id == "wh" and lock.last_epoch == (None if e == 0 else e - 1)


def _dump(path: Path) -> dict[str, list[tuple]]:
    con = sqlite3.connect(path)
    out = {}
    for model in (ServiceWarehouse, ServiceEpoch, ServiceOrder, ServiceWorker):
        table = model.__table__.name
        cols = [r[1] for r in con.execute(f"PRAGMA table_info({table})")]
        rows = con.execute(f"SELECT * FROM {table} ORDER BY 1, 2").fetchall()
        masked = []
        for row in rows:  # timestamps are written at different instants: compare their stored format
            masked.append(
                tuple(re.sub(r"\d", "9", v) if c in TIMESTAMPS else v for c, v in zip(cols, row, strict=True))
            )
        out[table] = masked
    con.close()
    return out


def test_sqlite_cursor_path_stores_what_sqlalchemy_execute_stores(
    tmp_path: Path, monkeypatch: pytest.MonkeyPatch
) -> None:
    """Two epochs written through the SQLite fast path and through SQLAlchemy's execute leave identical rows (JSON,
    booleans, floats, NULLs, timestamp format)."""
    _write(f"sqlite:///{tmp_path / 'fast.db'}")
    monkeypatch.setattr(repo, "SQLITE_FAST_PATH", False)
    _write(f"sqlite:///{tmp_path / 'generic.db'}")
    fast, generic = _dump(tmp_path / "fast.db"), _dump(tmp_path / "generic.db")
    assert fast == generic
    assert len(fast["service_epochs"]) == 2 and len(fast["service_orders"]) == 4


def test_epoch_rows_read_back_through_the_orm(tmp_path: Path) -> None:
    """What the fast path wrote reads back through the ORM as the service restores it: aware timestamps, JSON,
    statuses."""
    url = f"sqlite:///{tmp_path / 'fast.db'}"
    _write(url)
    with session_factory(make_engine(url))() as s:
        ep = repo.get_epoch(s, warehouse_id="wh", epoch=1)
        assert (
            ep is not None
            and ep.request["ünïcode"] == "✓"
            and ep.response["decisions"][0]["none"] is None
            and ep.fallback is True
        )
        assert ep.created_at.tzinfo is not None and abs((datetime.now(UTC) - ep.created_at).total_seconds()) < 600
        orders = {o.order_id: o for o in repo.load_orders(s, warehouse_id="wh")}
        assert (
            orders["o3"].status == "delivered" and orders["o3"].delivered_at == 9.25 and orders["o2"].worker_id is None
        )
        workers = {w["worker_id"]: w for w in repo.load_workers(s, warehouse_id="wh")}
        assert workers["w1"]["onboard"] == ["o1"] and workers["w2"]["battery"] == 99.0
        assert repo.warehouse_version(s, warehouse_id="wh")[1] == 1


def test_a_refused_write_is_an_sqlalchemy_error_and_nothing_is_kept(tmp_path: Path) -> None:
    """A constraint the fast path hits (the same epoch twice) raises SQLAlchemy's DBAPIError and rolls the epoch
    back."""
    from sqlalchemy.exc import DBAPIError

    url = f"sqlite:///{tmp_path / 'fast.db'}"
    _write(url)
    sessions = session_factory(make_engine(url))
    with pytest.raises(DBAPIError), sessions() as s, s.begin():
        repo.record_epoch(
            s,
            warehouse_id="wh",
            epoch=1,
            time=99.0,
            request_hash="x",
            request={},
            response={},
            summary={
                "new_orders": 0,
                "assigned_orders": 0,
                "agvs_charging": 0,
                "agv_battery_mean": None,
                "solve_ms": 0.0,
                "fallback": False,
            },
            new_orders=[_order(9, 1, "assigned")],
            changed_orders=[],
            workers=[],
        )
    with sessions() as s:
        assert {o.order_id for o in repo.load_orders(s, warehouse_id="wh")} == {"o1", "o2", "o3", "o4"}


def test_lock_warehouse_reads_on_the_cursor_what_sqlalchemy_reads(
    tmp_path: Path, monkeypatch: pytest.MonkeyPatch
) -> None:
    """The SQLite cursor path of ``lock_warehouse`` gives the row SQLAlchemy's execute gives (an aware created_at
    equal to the ORM's, so the service's version check matches), and None for an unknown warehouse."""
    url = f"sqlite:///{tmp_path / 'fast.db'}"
    _write(url)
    sessions = session_factory(make_engine(url))
    with sessions() as s, s.begin():
        fast = repo.lock_warehouse(s, warehouse_id="wh")
        missing = repo.lock_warehouse(s, warehouse_id="nope")
        orm = repo.get_warehouse(s, warehouse_id="wh")
    monkeypatch.setattr(repo, "SQLITE_FAST_PATH", False)
    with sessions() as s, s.begin():
        generic = repo.lock_warehouse(s, warehouse_id="wh")
    assert fast == generic and missing is None and orm is not None
    assert fast is not None and fast.created_at == orm.created_at and fast.created_at.tzinfo is not None
    assert (fast.last_epoch, fast.last_time, fast.fleet_version) == (1, 5.0, 0)
