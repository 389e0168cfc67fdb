"""forgetting: weighted statistics per epoch, each link's latest count time

Revision ID: 0004
Revises: 0003
Create Date: 2026-12-17

``forgetting_sums`` holds the fixed-point weighted sums of a service with a half-life
(``HAILFLEET_HALF_LIFE_S``; see :mod:`app.observations.forgetting`), and
``service_state.half_life_s`` the half-life they were summed with: a service started with
another one sums them again from the log.  ``link_stats.last_us`` is the latest count time on
each link (-1 before any; on a database that already holds batches ``hailfleet db rebuild``
fills it in from the log).
"""

from __future__ import annotations

import sqlalchemy as sa
from alembic import op

revision = "0004"
down_revision = "0003"
branch_labels = None
depends_on = None


def upgrade() -> None:
    op.create_table(
        "forgetting_sums",
        sa.Column("network_id", sa.Integer(), sa.ForeignKey("networks.id"), nullable=False),
        sa.Column("stat", sa.String(length=16), nullable=False),
        sa.Column("item", sa.Integer(), nullable=False),
        sa.Column("epoch", sa.BigInteger(), nullable=False),
        sa.Column("hi", sa.BigInteger(), nullable=False),
        sa.Column("lo", sa.BigInteger(), nullable=False),
        sa.PrimaryKeyConstraint("network_id", "stat", "item", "epoch"),
    )
    with op.batch_alter_table("link_stats", schema=None) as batch_op:
        batch_op.add_column(
            sa.Column("last_us", sa.BigInteger(), nullable=False, server_default="-1")
        )
    with op.batch_alter_table("service_state", schema=None) as batch_op:
        batch_op.add_column(sa.Column("half_life_s", sa.Float(), nullable=True))


def downgrade() -> None:
    with op.batch_alter_table("service_state", schema=None) as batch_op:
        batch_op.drop_column("half_life_s")
    with op.batch_alter_table("link_stats", schema=None) as batch_op:
        batch_op.drop_column("last_us")
    op.drop_table("forgetting_sums")
