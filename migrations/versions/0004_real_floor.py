"""The real floor: worker status, fleet changes (a version per warehouse, one row per change).

Revision ID: 0004_real_floor
Revises: 0003_bigint_epochs
Create Date: 2026-12-22
"""

from __future__ import annotations

from collections.abc import Sequence

import sqlalchemy as sa
from alembic import op

revision: str = "0004_real_floor"
down_revision: str | None = "0003_bigint_epochs"
branch_labels: str | Sequence[str] | None = None
depends_on: str | Sequence[str] | None = None


def upgrade() -> None:
    with op.batch_alter_table("service_workers", schema=None) as batch_op:
        batch_op.add_column(sa.Column("status", sa.String(16), nullable=False, server_default="available"))
    with op.batch_alter_table("service_warehouses", schema=None) as batch_op:
        batch_op.add_column(sa.Column("fleet_version", sa.Integer(), nullable=False, server_default="0"))
    op.create_table(
        "service_fleet_events",
        sa.Column("id", sa.Integer(), autoincrement=True, nullable=False),
        sa.Column("warehouse_id", sa.String(length=64), nullable=False),
        sa.Column("seq", sa.Integer(), nullable=False),
        sa.Column("after_epoch", sa.BigInteger(), nullable=True),
        sa.Column("action", sa.String(length=16), nullable=False),
        sa.Column("worker_id", sa.String(length=64), nullable=False),
        sa.Column("worker", sa.JSON(), nullable=True),
        sa.Column("released", sa.JSON(), nullable=False),
        sa.Column("created_at", sa.DateTime(timezone=True), nullable=False),
        sa.ForeignKeyConstraint(
            ["warehouse_id"],
            ["service_warehouses.id"],
            name=op.f("fk_service_fleet_events_warehouse_id_service_warehouses"),
            ondelete="CASCADE",
        ),
        sa.PrimaryKeyConstraint("id", name=op.f("pk_service_fleet_events")),
        sa.UniqueConstraint("warehouse_id", "seq", name=op.f("uq_service_fleet_events_warehouse_id")),
    )
    with op.batch_alter_table("service_fleet_events", schema=None) as batch_op:
        batch_op.create_index(batch_op.f("ix_service_fleet_events_warehouse_id"), ["warehouse_id"], unique=False)


def downgrade() -> None:
    with op.batch_alter_table("service_fleet_events", schema=None) as batch_op:
        batch_op.drop_index(batch_op.f("ix_service_fleet_events_warehouse_id"))
    op.drop_table("service_fleet_events")
    with op.batch_alter_table("service_warehouses", schema=None) as batch_op:
        batch_op.drop_column("fleet_version")
    with op.batch_alter_table("service_workers", schema=None) as batch_op:
        batch_op.drop_column("status")
