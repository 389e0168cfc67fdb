"""vehicle changed revision: the fleet revision of each vehicle's last assignment-changing report

Revision ID: 0008
Revises: 0007
Create Date: 2026-12-18

A vehicle's assignment read needs the assignments made since its own last change that can
change them (``vehicles.changed_revision``), not since anyone's: under a fleet that changes all
the time most reads are then answered from one snapshot.  Existing rows start at the fleet's
current revision, as if each vehicle had just changed: the first read of each waits for
assignments made after the upgrade, as every read did before it.
"""

from __future__ import annotations

import sqlalchemy as sa
from alembic import op

revision = "0008"
down_revision = "0007"
branch_labels = None
depends_on = None


def upgrade() -> None:
    with op.batch_alter_table("vehicles", schema=None) as batch_op:
        batch_op.add_column(
            sa.Column("changed_revision", sa.BigInteger(), nullable=False, server_default="0")
        )
    vehicles = sa.table("vehicles", sa.column("changed_revision", sa.BigInteger()))
    state = sa.table("service_state", sa.column("fleet_revision", sa.BigInteger()))
    current = sa.select(sa.func.coalesce(sa.func.max(state.c.fleet_revision), 0))
    op.execute(vehicles.update().values(changed_revision=current.scalar_subquery()))


def downgrade() -> None:
    with op.batch_alter_table("vehicles", schema=None) as batch_op:
        batch_op.drop_column("changed_revision")
