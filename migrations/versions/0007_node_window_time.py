"""node window time: how long each node was watched, the exposure of what was seen there

Revision ID: 0007
Revises: 0006
Create Date: 2026-12-18

``node_stats.window_us`` sums the parts of a node's observation windows after its watermark
(each instant once, however many shuttles watched): the time over which its customers and
non-customers were seen.  With it a node's pedestrian rate learns from what waiting shuttles
saw there, an empty wait included (:func:`app.engine.watched_node_rates`).  Existing rows
start at 0, and a database that has a log is marked (``service_state.node_window_time``
false): the service's next start replays the log into them before it serves (``rebuild`` with
``fix``, as ``hailfleet db rebuild`` does), so no node rate counts arrivals without the time
they were seen in.
"""

from __future__ import annotations

import sqlalchemy as sa
from alembic import op

revision = "0007"
down_revision = "0006"
branch_labels = None
depends_on = None


def upgrade() -> None:
    with op.batch_alter_table("node_stats", schema=None) as batch_op:
        batch_op.add_column(
            sa.Column("window_us", sa.BigInteger(), nullable=False, server_default="0")
        )
    with op.batch_alter_table("service_state", schema=None) as batch_op:
        batch_op.add_column(
            sa.Column("node_window_time", sa.Boolean(), nullable=False, server_default=sa.true())
        )
    state = sa.table("service_state", sa.column("node_window_time", sa.Boolean()))
    batches = sa.table("batches", sa.column("id"))
    op.execute(state.update().values(node_window_time=~sa.exists().select_from(batches)))


def downgrade() -> None:
    with op.batch_alter_table("service_state", schema=None) as batch_op:
        batch_op.drop_column("node_window_time")
    with op.batch_alter_table("node_stats", schema=None) as batch_op:
        batch_op.drop_column("window_us")
