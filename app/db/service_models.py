"""Tables of the dispatch service: warehouses, their epochs, orders and worker states.

A warehouse row holds its configuration (layout, parameters, fleet, policy) and the index
and time of the last epoch it answered; every epoch writes one ``ServiceEpoch`` (request,
its hash and the stored answer), upserts the orders and worker states it touched and
advances the warehouse row, all in one transaction, so the service restarts from the
last committed epoch.
"""

from __future__ import annotations

from datetime import datetime
from typing import Any

from sqlalchemy import JSON, BigInteger, Boolean, Float, ForeignKey, Index, Integer, String, UniqueConstraint
from sqlalchemy.orm import Mapped, mapped_column

from app.db.base import Base, UTCDateTime, utcnow

ORDER_STATUSES = ("assigned", "picked", "delivered", "rejected", "cancelled", "released")
WORKER_STATUSES = ("available", "break", "offline")


class ServiceWarehouse(Base):
    """One served warehouse: its configuration and how far its day has gone."""

    __tablename__ = "service_warehouses"

    id: Mapped[str] = mapped_column(String(64), primary_key=True)
    name: Mapped[str] = mapped_column(String(128))
    config: Mapped[dict[str, Any]] = mapped_column(JSON)
    policy: Mapped[str] = mapped_column(String(64))
    last_epoch: Mapped[int | None] = mapped_column(BigInteger, nullable=True)
    last_time: Mapped[float | None] = mapped_column(Float, nullable=True)
    #: how many fleet changes (PUT/DELETE of a worker) the warehouse has had: part of a replica's version
    fleet_version: Mapped[int] = mapped_column(Integer, default=0, server_default="0")
    created_at: Mapped[datetime] = mapped_column(UTCDateTime(), default=utcnow)
    updated_at: Mapped[datetime] = mapped_column(UTCDateTime(), default=utcnow, onupdate=utcnow)


class ServiceEpoch(Base):
    """One answered epoch: the request as received, its hash, the stored answer and summary figures."""

    __tablename__ = "service_epochs"
    __table_args__ = (UniqueConstraint("warehouse_id", "epoch"),)

    id: Mapped[int] = mapped_column(Integer, primary_key=True, autoincrement=True)
    warehouse_id: Mapped[str] = mapped_column(
        String(64), ForeignKey("service_warehouses.id", ondelete="CASCADE"), index=True
    )
    epoch: Mapped[int] = mapped_column(BigInteger)
    time: Mapped[float] = mapped_column(Float)
    request_hash: Mapped[str] = mapped_column(String(64))
    request: Mapped[dict[str, Any]] = mapped_column(JSON)
    response: Mapped[dict[str, Any]] = mapped_column(JSON)
    new_orders: Mapped[int] = mapped_column(Integer)
    assigned_orders: Mapped[int] = mapped_column(Integer)
    agvs_charging: Mapped[int] = mapped_column(Integer)
    agv_battery_mean: Mapped[float | None] = mapped_column(Float, nullable=True)
    solve_ms: Mapped[float] = mapped_column(Float)
    fallback: Mapped[bool] = mapped_column(Boolean)
    created_at: Mapped[datetime] = mapped_column(UTCDateTime(), default=utcnow)
    #: the stream message's ``summary`` (the epoch's figures and the workers after it): the stream is
    #: read back from these rows on every replica (resume, epochs answered elsewhere); None before it was stored
    stream_summary: Mapped[dict[str, Any] | None] = mapped_column(JSON, nullable=True)


class ServiceOrder(Base):
    """One order a warehouse received, with its life cycle (assigned, picked, delivered or rejected)."""

    __tablename__ = "service_orders"
    __table_args__ = (Index("ix_service_orders_warehouse_updated", "warehouse_id", "updated_epoch"),)

    warehouse_id: Mapped[str] = mapped_column(
        String(64), ForeignKey("service_warehouses.id", ondelete="CASCADE"), primary_key=True
    )
    order_id: Mapped[str] = mapped_column(String(64), primary_key=True)
    node: Mapped[int] = mapped_column(Integer)
    arrival: Mapped[float] = mapped_column(Float)
    deadline: Mapped[float] = mapped_column(Float)
    human_only: Mapped[bool] = mapped_column(Boolean)
    status: Mapped[str] = mapped_column(String(16), index=True)
    worker_id: Mapped[str | None] = mapped_column(String(64), nullable=True)
    epoch: Mapped[int] = mapped_column(BigInteger)
    picked_at: Mapped[float | None] = mapped_column(Float, nullable=True)
    delivered_at: Mapped[float | None] = mapped_column(Float, nullable=True)
    at_risk: Mapped[bool] = mapped_column(Boolean, default=False)
    #: the epoch whose transaction last wrote this row (a replica whose copy is at epoch k reads the rows
    #: with ``updated_epoch > k``); every writer of the row sets it
    updated_epoch: Mapped[int | None] = mapped_column(BigInteger, nullable=True)


class ServiceWorker(Base):
    """A worker's state after the last epoch: position, battery, charge mission and plan (order ids)."""

    __tablename__ = "service_workers"

    warehouse_id: Mapped[str] = mapped_column(
        String(64), ForeignKey("service_warehouses.id", ondelete="CASCADE"), primary_key=True
    )
    worker_id: Mapped[str] = mapped_column(String(64), primary_key=True)
    position: Mapped[int] = mapped_column(Integer)  # fleet order
    kind: Mapped[str] = mapped_column(String(8))
    capacity: Mapped[int] = mapped_column(Integer)
    node: Mapped[int] = mapped_column(Integer)
    next_node: Mapped[int] = mapped_column(Integer)
    to_next: Mapped[float] = mapped_column(Float)
    battery: Mapped[float] = mapped_column(Float)
    charging: Mapped[bool] = mapped_column(Boolean)
    pending: Mapped[list[str]] = mapped_column(JSON)
    onboard: Mapped[list[str]] = mapped_column(JSON)
    status: Mapped[str] = mapped_column(String(16), default="available", server_default="available")


class ServiceFleetEvent(Base):
    """One fleet change of a warehouse: a worker added, replaced or removed, after which epoch."""

    __tablename__ = "service_fleet_events"
    __table_args__ = (UniqueConstraint("warehouse_id", "seq"),)

    id: Mapped[int] = mapped_column(Integer, primary_key=True, autoincrement=True)
    warehouse_id: Mapped[str] = mapped_column(
        String(64), ForeignKey("service_warehouses.id", ondelete="CASCADE"), index=True
    )
    seq: Mapped[int] = mapped_column(Integer)
    after_epoch: Mapped[int | None] = mapped_column(BigInteger, nullable=True)
    action: Mapped[str] = mapped_column(String(16))
    worker_id: Mapped[str] = mapped_column(String(64))
    worker: Mapped[dict[str, Any] | None] = mapped_column(JSON, nullable=True)
    released: Mapped[list[str]] = mapped_column(JSON)
    created_at: Mapped[datetime] = mapped_column(UTCDateTime(), default=utcnow)
