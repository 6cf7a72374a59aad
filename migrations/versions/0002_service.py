"""Dispatch service tables: service_warehouses, service_epochs, service_orders, service_workers.

Revision ID: 0002_service
Revises: 0001_results
Create Date: 2026-12-13
"""

from __future__ import annotations

from collections.abc import Sequence

import sqlalchemy as sa
from alembic import op

revision: str = "0002_service"
down_revision: str | None = "0001_results"
branch_labels: str | Sequence[str] | None = None
depends_on: str | Sequence[str] | None = None


def upgrade() -> None:
    op.create_table(
        "service_warehouses",
        sa.Column("id", sa.String(length=64), nullable=False),
        sa.Column("name", sa.String(length=128), nullable=False),
        sa.Column("config", sa.JSON(), nullable=False),
        sa.Column("policy", sa.String(length=64), nullable=False),
        sa.Column("last_epoch", sa.Integer(), nullable=True),
        sa.Column("last_time", sa.Float(), nullable=True),
        sa.Column("created_at", sa.DateTime(timezone=True), nullable=False),
        sa.Column("updated_at", sa.DateTime(timezone=True), nullable=False),
        sa.PrimaryKeyConstraint("id", name=op.f("pk_service_warehouses")),
    )
    op.create_table(
        "service_epochs",
        sa.Column("id", sa.Integer(), autoincrement=True, nullable=False),
        sa.Column("warehouse_id", sa.String(length=64), nullable=False),
        sa.Column("epoch", sa.Integer(), nullable=False),
        sa.Column("time", sa.Float(), nullable=False),
        sa.Column("request_hash", sa.String(length=64), nullable=False),
        sa.Column("request", sa.JSON(), nullable=False),
        sa.Column("response", sa.JSON(), nullable=False),
        sa.Column("new_orders", sa.Integer(), nullable=False),
        sa.Column("assigned_orders", sa.Integer(), nullable=False),
        sa.Column("agvs_charging", sa.Integer(), nullable=False),
        sa.Column("agv_battery_mean", sa.Float(), nullable=True),
        sa.Column("solve_ms", sa.Float(), nullable=False),
        sa.Column("fallback", sa.Boolean(), nullable=False),
        sa.Column("created_at", sa.DateTime(timezone=True), nullable=False),
        sa.ForeignKeyConstraint(
            ["warehouse_id"],
            ["service_warehouses.id"],
            name=op.f("fk_service_epochs_warehouse_id_service_warehouses"),
            ondelete="CASCADE",
        ),
        sa.PrimaryKeyConstraint("id", name=op.f("pk_service_epochs")),
        sa.UniqueConstraint("warehouse_id", "epoch", name=op.f("uq_service_epochs_warehouse_id")),
    )
    with op.batch_alter_table("service_epochs", schema=None) as batch_op:
        batch_op.create_index(batch_op.f("ix_service_epochs_warehouse_id"), ["warehouse_id"], unique=False)
    op.create_table(
        "service_orders",
        sa.Column("warehouse_id", sa.String(length=64), nullable=False),
        sa.Column("order_id", sa.String(length=64), nullable=False),
        sa.Column("node", sa.Integer(), nullable=False),
        sa.Column("arrival", sa.Float(), nullable=False),
        sa.Column("deadline", sa.Float(), nullable=False),
        sa.Column("human_only", sa.Boolean(), nullable=False),
        sa.Column("status", sa.String(length=16), nullable=False),
        sa.Column("worker_id", sa.String(length=64), nullable=True),
        sa.Column("epoch", sa.Integer(), nullable=False),
        sa.Column("picked_at", sa.Float(), nullable=True),
        sa.Column("delivered_at", sa.Float(), nullable=True),
        sa.Column("at_risk", sa.Boolean(), nullable=False),
        sa.ForeignKeyConstraint(
            ["warehouse_id"],
            ["service_warehouses.id"],
            name=op.f("fk_service_orders_warehouse_id_service_warehouses"),
            ondelete="CASCADE",
        ),
        sa.PrimaryKeyConstraint("warehouse_id", "order_id", name=op.f("pk_service_orders")),
    )
    with op.batch_alter_table("service_orders", schema=None) as batch_op:
        batch_op.create_index(batch_op.f("ix_service_orders_status"), ["status"], unique=False)
    op.create_table(
        "service_workers",
        sa.Column("warehouse_id", sa.String(length=64), nullable=False),
        sa.Column("worker_id", sa.String(length=64), nullable=False),
        sa.Column("position", sa.Integer(), nullable=False),
        sa.Column("kind", sa.String(length=8), nullable=False),
        sa.Column("capacity", sa.Integer(), nullable=False),
        sa.Column("node", sa.Integer(), nullable=False),
        sa.Column("next_node", sa.Integer(), nullable=False),
        sa.Column("to_next", sa.Float(), nullable=False),
        sa.Column("battery", sa.Float(), nullable=False),
        sa.Column("charging", sa.Boolean(), nullable=False),
        sa.Column("pending", sa.JSON(), nullable=False),
        sa.Column("onboard", sa.JSON(), nullable=False),
        sa.ForeignKeyConstraint(
            ["warehouse_id"],
            ["service_warehouses.id"],
            name=op.f("fk_service_workers_warehouse_id_service_warehouses"),
            ondelete="CASCADE",
        ),
        sa.PrimaryKeyConstraint("warehouse_id", "worker_id", name=op.f("pk_service_workers")),
    )


def downgrade() -> None:
    op.drop_table("service_workers")
    with op.batch_alter_table("service_orders", schema=None) as batch_op:
        batch_op.drop_index(batch_op.f("ix_service_orders_status"))
    op.drop_table("service_orders")
    with op.batch_alter_table("service_epochs", schema=None) as batch_op:
        batch_op.drop_index(batch_op.f("ix_service_epochs_warehouse_id"))
    op.drop_table("service_epochs")
    op.drop_table("service_warehouses")
