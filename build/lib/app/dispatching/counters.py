"""Hails served per node and horizon."""

from __future__ import annotations

from sqlalchemy import select
from sqlalchemy.orm import Session

from app.dispatching.schemas import CounterPublic
from app.models import HailCount
from app.runtime import Runtime

__all__ = ["hails"]


def hails(session: Session, runtime: Runtime) -> list[CounterPublic]:
    record, net = runtime.networks.current(session)
    rows = session.scalars(
        select(HailCount)
        .where(HailCount.network_id == record.id)
        .order_by(HailCount.horizon, HailCount.node_index)
    )
    return [
        CounterPublic(node=net.node_ids[r.node_index], horizon=r.horizon, served=r.served)
        for r in rows
    ]
