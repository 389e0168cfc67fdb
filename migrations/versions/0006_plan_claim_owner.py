"""plan claim owner: who holds a plan's claim, so that a dead worker's is taken over at once

Revision ID: 0006
Revises: 0005
Create Date: 2026-12-18

``plans.claimed_by`` names the worker ("host:pid") that claimed a plan; it holds the plan's
lock while it computes (:meth:`app.store.Stores.plan_lock`), so a "computing" claim whose lock
is free was left by a worker that died, and is taken over at once.  Existing rows keep no
owner: claims made by an earlier version, which took no lock, are taken over only after the
wall-clock timeout they always had.
"""

from __future__ import annotations

import sqlalchemy as sa
from alembic import op

revision = "0006"
down_revision = "0005"
branch_labels = None
depends_on = None


def upgrade() -> None:
    with op.batch_alter_table("plans", schema=None) as batch_op:
        batch_op.add_column(sa.Column("claimed_by", sa.String(length=200), nullable=True))


def downgrade() -> None:
    with op.batch_alter_table("plans", schema=None) as batch_op:
        batch_op.drop_column("claimed_by")
