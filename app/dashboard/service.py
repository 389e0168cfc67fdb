"""Read-only queries behind the dashboard's endpoints."""

from __future__ import annotations

import json

from sqlalchemy import func, select
from sqlalchemy.orm import Session

from app.dashboard.schemas import FleetVehiclePublic, HailsPublic
from app.engine import Network
from app.models import Assignment, HailCount, Vehicle
from app.runtime import Runtime

__all__ = ["fleet", "hails_per_horizon"]


def _names(indices: list[int], ids: tuple[str, ...]) -> list[str]:
    return [ids[i] for i in indices if 0 <= i < len(ids)]


def _node(index: int | None, net: Network) -> str | None:
    if index is None or not 0 <= index < len(net.node_ids):
        return None
    return net.node_ids[index]


def fleet(session: Session, runtime: Runtime) -> list[FleetVehiclePublic]:
    """Every vehicle with its last reported state and its order as last stored.

    Parameters
    ----------
    session : Session
        A read-only transaction.
    runtime : Runtime
        The service runtime (for the current network).

    Returns
    -------
    list of FleetVehiclePublic
        Ordered by vehicle id; a vehicle with no stored order is ``idle``.
    """
    _record, net = runtime.networks.current(session)
    rows = session.execute(
        select(Vehicle, Assignment)
        .outerjoin(Assignment, Assignment.vehicle_id == Vehicle.id)
        .order_by(Vehicle.id)
    )
    out: list[FleetVehiclePublic] = []
    for vehicle, order in rows:
        out.append(
            FleetVehiclePublic(
                id=vehicle.id,
                name=vehicle.name,
                state="serving" if vehicle.state == "serving" else "free",
                node=_node(vehicle.node_index, net),
                x=vehicle.x,
                y=vehicle.y,
                state_time=vehicle.state_time,
                kind=order.kind if order is not None else "idle",
                target=_node(order.node_index, net) if order is not None else None,
                route=_names(json.loads(order.route), net.link_ids) if order is not None else [],
                horizon=order.horizon if order is not None else None,
                version=order.version if order is not None else 0,
            )
        )
    return out


def hails_per_horizon(session: Session, runtime: Runtime, *, limit: int = 288) -> list[HailsPublic]:
    """Hails served per planning horizon on the current network, the latest `limit` horizons.

    Parameters
    ----------
    session : Session
        A read-only transaction.
    runtime : Runtime
        The service runtime (for the current network and the horizon length).
    limit : int, optional
        How many horizons at most (the latest ones), at least 1.

    Returns
    -------
    list of HailsPublic
        The horizons with hails recorded, oldest first.
    """
    if isinstance(limit, bool) or not isinstance(limit, int) or limit < 1:
        raise ValueError(f"limit must be a positive integer, not {limit!r}")
    record, _net = runtime.networks.current(session)
    total = func.sum(HailCount.served)
    rows = session.execute(
        select(HailCount.horizon, total)
        .where(HailCount.network_id == record.id)
        .group_by(HailCount.horizon)
        .order_by(HailCount.horizon.desc())
        .limit(limit)
    ).all()
    horizon_s = runtime.settings.horizon_s
    return [
        HailsPublic(horizon=int(h), horizon_start=int(h) * horizon_s, served=int(n or 0))
        for h, n in reversed(rows)
    ]
