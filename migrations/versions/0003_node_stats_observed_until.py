"""node_stats.observed_until_us: each node's watermark of counted observation windows

Revision ID: 0003
Revises: 0002
Create Date: 2026-12-20

Existing rows start at 0.  Their non-customers were summed without watermarks: on a database
that already holds batches, ``hailfleet db rebuild --check`` (which replays the whole log with
them) reports the nodes where overlapping windows were counted more than once, and
``hailfleet db rebuild`` rewrites them, watermarks included.
"""

from __future__ import annotations

import sqlalchemy as sa
from alembic import op

revision = "0003"
down_revision = "0002"
branch_labels = None
depends_on = None


def upgrade() -> None:
    with op.batch_alter_table("node_stats", schema=None) as batch_op:
        batch_op.add_column(
            sa.Column("observed_until_us", sa.BigInteger(), nullable=False, server_default="0")
        )


def downgrade() -> None:
    with op.batch_alter_table("node_stats", schema=None) as batch_op:
        batch_op.drop_column("observed_until_us")
