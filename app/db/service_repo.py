"""Repository functions for the service tables (keyword-only; the caller owns the transaction)."""

from __future__ import annotations

import json
import statistics
from collections.abc import Callable, Iterable, Mapping, Sequence
from operator import itemgetter
from typing import Any, NamedTuple, cast

from sqlalchemy import Connection, Table, bindparam, func, insert, or_, select, text, update
from sqlalchemy.exc import DBAPIError
from sqlalchemy.orm import Session

from app.db.base import utcnow
from app.db.service_models import ServiceEpoch, ServiceFleetEvent, ServiceOrder, ServiceWarehouse, ServiceWorker
from app.stats import percentile


# ---------------------------------------------------------------------- warehouses
def add_warehouse(
    session: Session,
    *,
    warehouse_id: str,
    name: str,
    definition: Mapping[str, Any],
    policy: str,
    workers: Iterable[Mapping[str, Any]],
) -> None:
    """Insert a warehouse and its starting worker states."""
    session.add(ServiceWarehouse(id=warehouse_id, name=name, config=dict(definition), policy=policy))
    session.flush()
    rows = [{"warehouse_id": warehouse_id, **w} for w in workers]
    if rows:
        session.execute(insert(ServiceWorker), rows)


def get_warehouse(session: Session, *, warehouse_id: str) -> ServiceWarehouse | None:
    return session.get(ServiceWarehouse, warehouse_id)


class WarehouseHead(NamedTuple):
    """How far a stored warehouse has gone (its row without the configuration)."""

    id: str
    created_at: Any
    last_epoch: int | None
    last_time: float | None
    fleet_version: int = 0


_W = cast(Table, ServiceWarehouse.__table__)
_LOCK_WAREHOUSE = (
    select(_W.c.id, _W.c.created_at, _W.c.last_epoch, _W.c.last_time, _W.c.fleet_version)
    .where(_W.c.id == bindparam("warehouse_id"))
    .with_for_update(key_share=True)
)


def lock_warehouse(session: Session, *, warehouse_id: str) -> WarehouseHead | None:
    """The warehouse's progress, its row locked until the transaction ends (``SELECT ... FOR NO KEY UPDATE``
    on PostgreSQL: one epoch per warehouse at a time across processes; SQLite ignores it: one process only).

    A Core select of five columns (one statement built once, run on SQLite's cursor by :func:`_first`):
    this runs on every epoch; the configuration is read with :func:`warehouse_config` only when an
    engine must be rebuilt."""
    row = _first(session.connection(), ("lock_warehouse",), _LOCK_WAREHOUSE, {"warehouse_id": warehouse_id})
    return None if row is None else WarehouseHead(row[0], row[1], row[2], row[3], int(row[4] or 0))


def warehouse_config(session: Session, *, warehouse_id: str) -> dict[str, Any] | None:
    """A stored warehouse's definition, or None when it does not exist."""
    return session.scalar(select(ServiceWarehouse.config).where(ServiceWarehouse.id == warehouse_id))


Version = tuple[Any, int | None, int]  # (created_at, last_epoch, fleet_version)


def warehouse_version(session: Session, *, warehouse_id: str) -> Version | None:
    """One warehouse's (created_at, last_epoch, fleet_version), or None when it does not exist."""
    row = session.execute(
        select(ServiceWarehouse.created_at, ServiceWarehouse.last_epoch, ServiceWarehouse.fleet_version).where(
            ServiceWarehouse.id == warehouse_id
        )
    ).first()
    return None if row is None else (row[0], row[1], int(row[2] or 0))


def warehouse_versions(session: Session) -> dict[str, Version]:
    """Every warehouse's (created_at, last_epoch, fleet_version): what a replica compares with its in-memory copy."""
    rows = session.execute(
        select(
            ServiceWarehouse.id,
            ServiceWarehouse.created_at,
            ServiceWarehouse.last_epoch,
            ServiceWarehouse.fleet_version,
        )
    ).all()
    return {wid: (created, last, int(fv or 0)) for wid, created, last, fv in rows}


def list_warehouses(session: Session, *, offset: int = 0, limit: int | None = None) -> list[ServiceWarehouse]:
    q = select(ServiceWarehouse).order_by(ServiceWarehouse.created_at, ServiceWarehouse.id).offset(offset)
    if limit is not None:
        q = q.limit(limit)
    return list(session.scalars(q))


def count_warehouses(session: Session) -> int:
    return int(session.scalar(select(func.count()).select_from(ServiceWarehouse)) or 0)


def delete_warehouse(session: Session, *, warehouse_id: str) -> bool:
    """Delete a warehouse and (by cascade) its epochs, orders and workers; False if it did not exist."""
    row = session.get(ServiceWarehouse, warehouse_id)
    if row is None:
        return False
    for model in (ServiceEpoch, ServiceOrder, ServiceWorker, ServiceFleetEvent):
        session.query(model).filter(model.warehouse_id == warehouse_id).delete(synchronize_session=False)
    session.delete(row)
    return True


def load_workers(session: Session, *, warehouse_id: str) -> list[dict[str, Any]]:
    rows = session.scalars(
        select(ServiceWorker).where(ServiceWorker.warehouse_id == warehouse_id).order_by(ServiceWorker.position)
    )
    return [_worker_dict(r) for r in rows]


def _worker_dict(r: Any) -> dict[str, Any]:
    """A worker row (ORM or Core) as the engine restores it."""
    return {
        "worker_id": r.worker_id,
        "node": r.node,
        "next_node": r.next_node,
        "to_next": r.to_next,
        "battery": r.battery,
        "charging": r.charging,
        "pending": list(r.pending),
        "onboard": list(r.onboard),
        "status": r.status,
    }


# ---------------------------------------------------------------------- fleet changes
def change_fleet(
    session: Session,
    *,
    warehouse_id: str,
    definition: Mapping[str, Any],
    fleet_version: int,
    after_epoch: int | None,
    action: str,
    worker_id: str,
    worker: Mapping[str, Any] | None,
    worker_row: Mapping[str, Any] | None,
    position: int | None,
    released: Sequence[Mapping[str, Any]],
) -> dict[str, Any]:
    """Write one fleet change: the new definition and fleet version, the worker's row (added, replaced
    or deleted), the orders it released (status ``released``) and the event; returns the event."""
    row = session.get(ServiceWarehouse, warehouse_id)
    assert row is not None
    row.config = dict(definition)
    row.fleet_version = fleet_version
    row.updated_at = utcnow()
    old = session.get(ServiceWorker, (warehouse_id, worker_id))
    if old is not None:
        session.delete(old)
        session.flush()
    if worker_row is not None:
        if position is None:
            position = (
                old.position
                if old is not None
                else int(
                    session.scalar(
                        select(func.max(ServiceWorker.position)).where(ServiceWorker.warehouse_id == warehouse_id)
                    )
                    or 0
                )
                + 1
            )
        session.add(ServiceWorker(warehouse_id=warehouse_id, position=position, **dict(worker_row)))
    for o in released:
        rec = session.get(ServiceOrder, (warehouse_id, o["order_id"]))
        if rec is not None:
            rec.status = "released"
            rec.worker_id = None
            rec.at_risk = False
    event = ServiceFleetEvent(
        warehouse_id=warehouse_id,
        seq=fleet_version,
        after_epoch=after_epoch,
        action=action,
        worker_id=worker_id,
        worker=dict(worker) if worker is not None else None,
        released=[o["order_id"] for o in released],
    )
    session.add(event)
    session.flush()
    if session.connection().dialect.name == "postgresql":  # the stream of the other replicas, in commit order
        notify(session, {"w": warehouse_id, "f": fleet_version})
    return fleet_event_dict(event)


def fleet_event_dict(e: ServiceFleetEvent) -> dict[str, Any]:
    return {
        "seq": e.seq,
        "after_epoch": e.after_epoch,
        "action": e.action,
        "worker_id": e.worker_id,
        "worker": e.worker,
        "released_order_ids": list(e.released),
        "at": e.created_at.isoformat() if e.created_at is not None else None,
    }


def list_fleet_events(
    session: Session, *, warehouse_id: str, offset: int, limit: int
) -> tuple[list[dict[str, Any]], int]:
    """One page of a warehouse's fleet changes (oldest first) and the total count."""
    total = session.scalar(
        select(func.count()).select_from(ServiceFleetEvent).where(ServiceFleetEvent.warehouse_id == warehouse_id)
    )
    rows = session.scalars(
        select(ServiceFleetEvent)
        .where(ServiceFleetEvent.warehouse_id == warehouse_id)
        .order_by(ServiceFleetEvent.seq)
        .offset(offset)
        .limit(limit)
    )
    return [fleet_event_dict(e) for e in rows], int(total or 0)


def load_orders(session: Session, *, warehouse_id: str) -> list[ServiceOrder]:
    return list(session.scalars(select(ServiceOrder).where(ServiceOrder.warehouse_id == warehouse_id)))


_O = cast(Table, ServiceOrder.__table__)
_WK = cast(Table, ServiceWorker.__table__)
_CHANGED_ORDERS = select(_O).where(
    _O.c.warehouse_id == bindparam("warehouse_id"),
    or_(_O.c.updated_epoch > bindparam("since"), _O.c.updated_epoch.is_(None)),
)
_WORKER_ROWS = select(_WK).where(_WK.c.warehouse_id == bindparam("warehouse_id")).order_by(_WK.c.position)


def changed_orders(session: Session, *, warehouse_id: str, since_epoch: int) -> list[Any]:
    """The warehouse's order rows written by epochs after ``since_epoch`` (and any row whose writer did not say
    when), as Core rows with the columns' names (a replica catching up: one indexed statement built once)."""
    return list(session.connection().execute(_CHANGED_ORDERS, {"warehouse_id": warehouse_id, "since": since_epoch}))


def worker_rows(session: Session, *, warehouse_id: str) -> list[dict[str, Any]]:
    """:func:`load_workers` as one Core statement built once (a replica catching up)."""
    return [_worker_dict(r) for r in session.connection().execute(_WORKER_ROWS, {"warehouse_id": warehouse_id})]


# ---------------------------------------------------------------------- epochs
# The statements of the per-epoch writes, built once per process: a statement object built anew
# on every epoch costs SQLAlchemy a cache-key walk (every bound parameter, every column type) before
# it finds the compiled form in its cache; the same object is keyed once.
_STATEMENTS: dict[tuple[Any, ...], Any] = {}


def _update_by_key(table: Any, keys: tuple[str, ...], row: Mapping[str, Any]) -> tuple[Any, dict[str, str]]:
    """A Core UPDATE of rows shaped like ``row`` matched on the primary-key columns ``keys``: the statement (built
    once) and its parameters' names -> the rows' keys (``k_<key>``, ``v_<column>``: a bound parameter may not
    carry a column's own name)."""
    cols = tuple(c for c in row if c not in keys)
    key = ("update", table.name, keys, cols)
    cached = _STATEMENTS.get(key)
    if cached is None:
        stmt = (
            update(table)
            .where(*(table.c[k] == bindparam(f"k_{k}") for k in keys))
            .values({c: bindparam(f"v_{c}") for c in cols})
        )
        names = {f"k_{k}": k for k in keys} | {f"v_{c}": c for c in cols}
        cached = _STATEMENTS[key] = (stmt, names)
    return cached


class _Prepared(NamedTuple):
    """A statement compiled once for a dialect: its SQL, a getter of a row's values in the statement's parameter
    order, and the positions whose values go through their column's bind processor (JSON, timestamps, booleans,
    floats) with that processor."""

    sql: str
    values: Callable[[Mapping[str, Any]], Sequence[Any]]
    processed: tuple[tuple[int, Callable[[Any], Any]], ...]


_PREPARED: dict[tuple[Any, ...], _Prepared] = {}
#: the SQLite fast path of :func:`_execute` (tests switch it off to compare the two paths)
SQLITE_FAST_PATH = True


def _prepare(dialect: Any, stmt: Any, params: Sequence[str], rename: Mapping[str, str] | None) -> _Prepared:
    """``stmt`` compiled for ``dialect`` with the parameters ``params``, read from rows keyed by ``rename``."""
    compiled = stmt.compile(dialect=dialect, column_keys=list(params))
    names = tuple(compiled.positiontup or ())
    procs = [compiled.binds[n].type.dialect_impl(dialect).bind_processor(dialect) for n in names]
    keys = [rename[n] if rename is not None else n for n in names]
    values: Callable[[Mapping[str, Any]], Sequence[Any]]
    if len(keys) == 1:
        only = keys[0]
        values = lambda r: (r[only],)  # noqa: E731  (itemgetter of one key gives the value, not a tuple)
    else:
        values = itemgetter(*keys) if keys else lambda r: ()
    processed = tuple((i, f) for i, f in enumerate(procs) if f is not None)
    return _Prepared(compiled.string, values, processed)


def _execute(
    conn: Connection,
    key: tuple[Any, ...],
    stmt: Any,
    rows: Sequence[Mapping[str, Any]],
    rename: Mapping[str, str] | None = None,
) -> None:
    """Execute ``stmt`` (built once, cached under ``key``) for ``rows`` (one execute or an executemany);
    ``rename``: the statement's parameter names -> the rows' keys (None: the same names).

    On SQLite the statement is compiled once and each row's values go through the columns' own
    bind processors (SQLAlchemy's: JSON, timestamps, booleans) straight to the driver's cursor,
    in the session's transaction: the same SQL and the same stored values as ``conn.execute``
    (``tests/db`` compares the rows), without SQLAlchemy's per-statement and per-row execution
    machinery, which costs more than the statements themselves on this hot path. Other
    databases get ``conn.execute``."""
    dialect = conn.dialect
    if not SQLITE_FAST_PATH or dialect.name != "sqlite" or not dialect.positional:
        if rename is not None:
            rows = [{p: r[k] for p, k in rename.items()} for r in rows]
        conn.execute(stmt, list(rows) if len(rows) != 1 else rows[0])
        return
    pkey = (*key, tuple(rows[0]), id(dialect))
    prep = _PREPARED.get(pkey)
    if prep is None:
        prep = _PREPARED[pkey] = _prepare(dialect, stmt, list(rename) if rename is not None else list(rows[0]), rename)
    values, processed = prep.values, prep.processed
    params: list[Sequence[Any]] = []
    for r in rows:
        v = list(values(r))
        for i, f in processed:
            v[i] = f(v[i])
        params.append(v)
    cursor = conn.connection.driver_connection.cursor()  # type: ignore[union-attr]
    try:
        if len(params) == 1:
            cursor.execute(prep.sql, params[0])
        else:
            cursor.executemany(prep.sql, params)
    except dialect.loaded_dbapi.Error as exc:
        raise DBAPIError.instance(prep.sql, params, exc, dialect.loaded_dbapi.Error) from exc
    finally:
        cursor.close()


class _Query(NamedTuple):
    """A select compiled once for a dialect: its SQL, its parameter names in order and its columns' result
    processors."""

    sql: str
    names: tuple[str, ...]
    binds: tuple[Callable[[Any], Any] | None, ...]
    results: tuple[Callable[[Any], Any] | None, ...]


_QUERIES: dict[tuple[Any, ...], _Query] = {}


def _first(conn: Connection, key: tuple[Any, ...], stmt: Any, params: Mapping[str, Any]) -> Sequence[Any] | None:
    """The first row of the select ``stmt`` (built once, cached under ``key``) for ``params``, or None.

    On SQLite (as :func:`_execute`) the statement is compiled once and run on the driver's cursor,
    each column read back through its type's result processor (timestamps: aware UTC): the values
    ``conn.execute(stmt, params).first()`` gives (``tests/db`` compares them). Other databases get
    ``conn.execute``."""
    dialect = conn.dialect
    if not SQLITE_FAST_PATH or dialect.name != "sqlite" or not dialect.positional:
        return conn.execute(stmt, dict(params)).first()
    qkey = (*key, tuple(params), id(dialect))
    q = _QUERIES.get(qkey)
    if q is None:
        compiled = stmt.compile(dialect=dialect, column_keys=list(params))
        names = tuple(compiled.positiontup or ())
        binds = tuple(compiled.binds[n].type.dialect_impl(dialect).bind_processor(dialect) for n in names)
        results = tuple(c[3]._cached_result_processor(dialect, None) for c in compiled._result_columns)
        q = _QUERIES[qkey] = _Query(compiled.string, names, binds, results)
    args = tuple(params[n] if f is None else f(params[n]) for n, f in zip(q.names, q.binds, strict=True))
    cursor = conn.connection.driver_connection.cursor()  # type: ignore[union-attr]
    try:
        try:
            cursor.execute(q.sql, args)
        except dialect.loaded_dbapi.Error as exc:
            raise DBAPIError.instance(q.sql, args, exc, dialect.loaded_dbapi.Error) from exc
        row = cursor.fetchone()
    finally:
        cursor.close()
    if row is None:
        return None
    return tuple(v if f is None else f(v) for v, f in zip(row, q.results, strict=True))


def _insert(table: Any) -> Any:
    key = ("insert", table.name)
    stmt = _STATEMENTS.get(key)
    if stmt is None:
        stmt = _STATEMENTS[key] = insert(table)
    return stmt


def _advance_warehouse() -> Any:
    stmt = _STATEMENTS.get(("advance",))
    if stmt is None:
        t = cast(Table, ServiceWarehouse.__table__)
        stmt = _STATEMENTS[("advance",)] = (
            update(t)
            .where(t.c.id == bindparam("k_id"))
            .values(last_epoch=bindparam("v_epoch"), last_time=bindparam("v_time"), updated_at=bindparam("v_now"))
        )
    return stmt


def record_epoch(
    session: Session,
    *,
    warehouse_id: str,
    epoch: int,
    time: float,
    request_hash: str,
    request: Mapping[str, Any],
    response: Mapping[str, Any],
    summary: Mapping[str, Any],
    new_orders: Sequence[Mapping[str, Any]],
    changed_orders: Sequence[Mapping[str, Any]],
    workers: Sequence[Mapping[str, Any]],
    stream_summary: Mapping[str, Any] | None = None,
) -> None:
    """Write one answered epoch: the request and answer, the orders and worker states, the warehouse's progress.

    Plain Core statements built once (one executemany per table), on the session's connection
    (no ORM layer): this runs on every epoch. ``workers`` may hold only the workers whose stored
    state changed. Every order row written carries ``updated_epoch = epoch``; ``stream_summary`` is
    the stream message's summary, stored with the epoch (the stream's log). On PostgreSQL the
    transaction also notifies ``STREAM_CHANNEL`` (delivered to every replica's listener when, and
    only if, it commits; in commit order).
    """
    now = utcnow()
    conn = session.connection()
    epochs = cast(Table, ServiceEpoch.__table__)
    row = {
        "warehouse_id": warehouse_id,
        "epoch": epoch,
        "time": time,
        "request_hash": request_hash,
        "request": dict(request),
        "response": dict(response),
        **_epoch_figures(summary),
        "created_at": now,
        "stream_summary": None if stream_summary is None else dict(stream_summary),
    }
    _execute(conn, ("insert", epochs.name), _insert(epochs), [row])
    _write_rows(conn, warehouse_id, epoch, new_orders, changed_orders, workers)
    _execute(
        conn,
        ("advance",),
        _advance_warehouse(),
        [{"k_id": warehouse_id, "v_epoch": epoch, "v_time": time, "v_now": now}],
    )
    if conn.dialect.name == "postgresql":
        notify(session, {"w": warehouse_id, "e": epoch})


def _epoch_figures(summary: Mapping[str, Any]) -> dict[str, Any]:
    """The columns of an epoch row taken from its summary."""
    return {
        "new_orders": int(summary["new_orders"]),
        "assigned_orders": int(summary["assigned_orders"]),
        "agvs_charging": int(summary["agvs_charging"]),
        "agv_battery_mean": summary["agv_battery_mean"],
        "solve_ms": float(summary["solve_ms"]),
        "fallback": bool(summary["fallback"]),
    }


def _write_rows(
    conn: Connection,
    warehouse_id: str,
    epoch: int,
    new_orders: Sequence[Mapping[str, Any]],
    changed_orders: Sequence[Mapping[str, Any]],
    workers: Sequence[Mapping[str, Any]],
) -> None:
    """An epoch's new and changed orders (each marked ``updated_epoch = epoch``) and its changed workers."""
    orders = cast(Table, ServiceOrder.__table__)
    if new_orders:
        rows = [{"warehouse_id": warehouse_id, **o, "updated_epoch": epoch} for o in new_orders]
        _execute(conn, ("insert", orders.name), _insert(orders), rows)
    if changed_orders:
        rows = [{"warehouse_id": warehouse_id, **o, "updated_epoch": epoch} for o in changed_orders]
        stmt, names = _update_by_key(orders, ("warehouse_id", "order_id"), rows[0])
        _execute(conn, ("update", orders.name), stmt, rows, names)
    if workers:
        wt = cast(Table, ServiceWorker.__table__)
        rows = [{"warehouse_id": warehouse_id, **w} for w in workers]
        stmt, names = _update_by_key(wt, ("warehouse_id", "worker_id"), rows[0])
        _execute(conn, ("update", wt.name), stmt, rows, names)


# ---------------------------------------------------------------------- the stream's log
#: the PostgreSQL channel every replica listens on (app.api.pg_stream): ``{"w": warehouse, "e": epoch}`` when an
#: epoch commits, ``{"w": warehouse, "f": seq}`` when a fleet change does; other stream events carry their message
STREAM_CHANNEL = "dispatch_stream"
_NOTIFY = text("SELECT pg_notify(:channel, :payload)")


def notify(session: Session, payload: Mapping[str, Any]) -> None:
    """Notify ``STREAM_CHANNEL`` with ``payload`` (JSON, at most ~8,000 bytes) when the session's transaction
    commits (PostgreSQL only)."""
    session.connection().execute(
        _NOTIFY, {"channel": STREAM_CHANNEL, "payload": json.dumps(payload, separators=(",", ":"))}
    )


def stream_fleet_events(session: Session, *, warehouse_id: str, after_seq: int, limit: int) -> list[dict[str, Any]]:
    """The warehouse's fleet changes after ``after_seq``, oldest first, at most ``limit`` (as ``GET
    .../fleet-events``)."""
    rows = session.scalars(
        select(ServiceFleetEvent)
        .where(ServiceFleetEvent.warehouse_id == warehouse_id, ServiceFleetEvent.seq > after_seq)
        .order_by(ServiceFleetEvent.seq)
        .limit(limit)
    )
    return [fleet_event_dict(e) for e in rows]


def fleet_rows(session: Session, *, warehouse_id: str) -> list[dict[str, Any]]:
    """The warehouse's workers now, in fleet order, as ``GET .../workers`` lists them."""
    rows = session.scalars(
        select(ServiceWorker).where(ServiceWorker.warehouse_id == warehouse_id).order_by(ServiceWorker.position)
    )
    return [
        {
            "id": r.worker_id,
            "kind": r.kind,
            "capacity": r.capacity,
            "node": r.node,
            "next_node": None if r.next_node < 0 else r.next_node,
            "to_next": r.to_next,
            "battery": r.battery if r.kind == "agv" else None,
            "status": r.status,
            "onboard": list(r.onboard),
            "pending": list(r.pending),
        }
        for r in rows
    ]


class StoredEpoch(NamedTuple):
    """One answered epoch as the stream sends it: its index, the stored answer and the stream summary."""

    epoch: int
    response: dict[str, Any]
    summary: dict[str, Any]


_E = cast(Table, ServiceEpoch.__table__)
_LEGACY_SUMMARY = ("new_orders", "assigned_orders", "agvs_charging", "agv_battery_mean", "solve_ms", "fallback")


def stream_epochs(
    session: Session, *, warehouse_id: str, after: int | None, limit: int, upto: int | None = None
) -> list[StoredEpoch]:
    """The warehouse's answered epochs with an index above ``after`` (None: from the first) and at most ``upto``
    (None: any), oldest first, at most ``limit``. An epoch stored before the stream summary was kept gets the
    figures of its row."""
    q = select(_E.c.epoch, _E.c.response, _E.c.stream_summary, *(_E.c[c] for c in _LEGACY_SUMMARY)).where(
        _E.c.warehouse_id == warehouse_id
    )
    if after is not None:
        q = q.where(_E.c.epoch > after)
    if upto is not None:
        q = q.where(_E.c.epoch <= upto)
    out = []
    for row in session.execute(q.order_by(_E.c.epoch).limit(limit)):
        summary = (
            row.stream_summary if row.stream_summary is not None else {c: getattr(row, c) for c in _LEGACY_SUMMARY}
        )
        out.append(StoredEpoch(int(row.epoch), row.response, summary))
    return out


def get_epoch(session: Session, *, warehouse_id: str, epoch: int) -> ServiceEpoch | None:
    return session.scalar(
        select(ServiceEpoch).where(ServiceEpoch.warehouse_id == warehouse_id, ServiceEpoch.epoch == epoch)
    )


def list_epochs(session: Session, *, warehouse_id: str, offset: int, limit: int) -> tuple[list[ServiceEpoch], int]:
    """One page of a warehouse's epochs (oldest first) and the total count."""
    total = session.scalar(
        select(func.count()).select_from(ServiceEpoch).where(ServiceEpoch.warehouse_id == warehouse_id)
    )
    rows = session.scalars(
        select(ServiceEpoch)
        .where(ServiceEpoch.warehouse_id == warehouse_id)
        .order_by(ServiceEpoch.epoch)
        .offset(offset)
        .limit(limit)
    )
    return list(rows), int(total or 0)


def metrics(session: Session, *, warehouse_id: str) -> dict[str, Any]:
    """Order and epoch figures of a warehouse: seen, assigned, delivered, on time, delivery times, battery, charging."""
    status_counts = dict(
        session.execute(
            select(ServiceOrder.status, func.count())
            .where(ServiceOrder.warehouse_id == warehouse_id)
            .group_by(ServiceOrder.status)
        ).all()
    )
    delivered = session.execute(
        select(ServiceOrder.arrival, ServiceOrder.deadline, ServiceOrder.delivered_at).where(
            ServiceOrder.warehouse_id == warehouse_id, ServiceOrder.status == "delivered"
        )
    ).all()
    at_risk = session.scalar(
        select(func.count())
        .select_from(ServiceOrder)
        .where(ServiceOrder.warehouse_id == warehouse_id, ServiceOrder.at_risk.is_(True))
    )
    done = [(a, dl, d) for a, dl, d in delivered if a is not None and dl is not None and d is not None]
    times = [d - a for a, _, d in done]
    on_time = sum(1 for _, dl, d in done if d <= dl + 1e-9)
    ep = session.execute(
        select(
            ServiceEpoch.agv_battery_mean, ServiceEpoch.agvs_charging, ServiceEpoch.solve_ms, ServiceEpoch.fallback
        ).where(ServiceEpoch.warehouse_id == warehouse_id)
    ).all()
    batteries = [b for b, _, _, _ in ep if b is not None]
    solve = [s for _, _, s, _ in ep]
    seen = sum(status_counts.values())
    return {
        "epochs": len(ep),
        "orders_seen": seen,
        "orders_assigned": seen - status_counts.get("rejected", 0),
        "orders_rejected": status_counts.get("rejected", 0),
        "orders_open": status_counts.get("assigned", 0) + status_counts.get("picked", 0),
        "orders_cancelled": status_counts.get("cancelled", 0),
        "orders_delivered": len(delivered),
        "orders_on_time": on_time,
        "orders_late": len(delivered) - on_time,
        "orders_at_risk": int(at_risk or 0),
        "delivery_minutes_mean": statistics.fmean(times) if times else None,
        "delivery_minutes_median": statistics.median(times) if times else None,
        "delivery_minutes_max": max(times) if times else None,
        "agv_battery_mean": statistics.fmean(batteries) if batteries else None,
        "agvs_charging_mean": statistics.fmean(c for _, c, _, _ in ep) if ep else None,
        "solve_ms_median": statistics.median(solve) if solve else None,
        "solve_ms_p99": percentile(solve, 0.99, None),
        "fallbacks": sum(1 for *_, f in ep if f),
    }
