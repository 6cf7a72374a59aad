"""One service across replicas: each epoch's stream summary is stored (the stream's log), and each order
row carries the epoch that last wrote it (a replica catches up with what changed since its copy).

Revision ID: 0005_replica_stream
Revises: 0004_real_floor
Create Date: 2026-12-16
"""

from __future__ import annotations

from collections.abc import Sequence

import sqlalchemy as sa
from alembic import op

revision: str = "0005_replica_stream"
down_revision: str | None = "0004_real_floor"
branch_labels: str | Sequence[str] | None = None
depends_on: str | Sequence[str] | None = None


def upgrade() -> None:
    with op.batch_alter_table("service_epochs", schema=None) as batch_op:
        batch_op.add_column(sa.Column("stream_summary", sa.JSON(), nullable=True))
    with op.batch_alter_table("service_orders", schema=None) as batch_op:
        batch_op.add_column(sa.Column("updated_epoch", sa.BigInteger(), nullable=True))
    # rows written before: changed at the latest by their warehouse's last epoch (a copy older than that reads them all)
    op.execute(
        "UPDATE service_orders SET updated_epoch ="
        " (SELECT service_warehouses.last_epoch FROM service_warehouses WHERE service_warehouses.id = service_orders.warehouse_id)"
    )
    with op.batch_alter_table("service_orders", schema=None) as batch_op:
        batch_op.create_index("ix_service_orders_warehouse_updated", ["warehouse_id", "updated_epoch"], unique=False)


def downgrade() -> None:
    with op.batch_alter_table("service_orders", schema=None) as batch_op:
        batch_op.drop_index("ix_service_orders_warehouse_updated")
        batch_op.drop_column("updated_epoch")
    with op.batch_alter_table("service_epochs", schema=None) as batch_op:
        batch_op.drop_column("stream_summary")
