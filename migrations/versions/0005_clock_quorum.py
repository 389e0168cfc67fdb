"""clock quorum: the two latest event times of the fleet, so that one shuttle cannot drag the clock

Revision ID: 0005
Revises: 0004
Create Date: 2026-12-17

The clock becomes the second-largest of the vehicles' latest event times (see
:meth:`app.store.Store.advance`).  ``service_state.clock_lead`` is the largest, reported by
``clock_lead_vehicle``, and ``clock_second`` the largest among the other vehicles.  The
existing row starts with no lead vehicle, ``clock_lead`` the clock and no second: the clock
never goes back anyway, and the next batches fill them in.
"""

from __future__ import annotations

import sqlalchemy as sa
from alembic import op

revision = "0005"
down_revision = "0004"
branch_labels = None
depends_on = None


def upgrade() -> None:
    with op.batch_alter_table("service_state", schema=None) as batch_op:
        batch_op.add_column(sa.Column("clock_lead_vehicle", sa.String(length=64), nullable=True))
        batch_op.add_column(sa.Column("clock_lead", sa.Float(), nullable=False, server_default="0"))
        batch_op.add_column(sa.Column("clock_second", sa.Float(), nullable=True))
    op.execute(sa.text("UPDATE service_state SET clock_lead = clock"))


def downgrade() -> None:
    with op.batch_alter_table("service_state", schema=None) as batch_op:
        batch_op.drop_column("clock_second")
        batch_op.drop_column("clock_lead")
        batch_op.drop_column("clock_lead_vehicle")
