"""Registering shuttles and reading the fleet."""

from __future__ import annotations

import secrets

from sqlalchemy import select, update
from sqlalchemy.orm import Session

from app.engine import Network
from app.models import ServiceState, Vehicle
from app.security import hash_token, new_token
from app.vehicles.schemas import VehicleCreated, VehiclePublic

__all__ = ["bump_fleet", "fleet", "register"]


def bump_fleet(session: Session) -> None:
    """Mark the fleet changed, so that assignments are recomputed."""
    session.execute(
        update(ServiceState).values(
            fleet_revision=ServiceState.fleet_revision + 1, revision=ServiceState.revision + 1
        )
    )


def register(session: Session, name: str) -> VehicleCreated:
    token = new_token()
    vehicle = Vehicle(
        id="v" + secrets.token_hex(6),
        name=name,
        token_hash=hash_token(token),
        state="free",
        revision=0,
    )
    session.add(vehicle)
    bump_fleet(session)
    session.flush()
    return VehicleCreated(id=vehicle.id, name=name, token=token)


def public(vehicle: Vehicle, net: Network) -> VehiclePublic:
    node = None if vehicle.node_index is None else net.node_ids[vehicle.node_index]
    return VehiclePublic(
        id=vehicle.id,
        name=vehicle.name,
        state=vehicle.state,
        node=node,
        x=vehicle.x,
        y=vehicle.y,
        state_time=vehicle.state_time,
    )


def fleet(session: Session, net: Network) -> list[VehiclePublic]:
    return [public(v, net) for v in session.scalars(select(Vehicle).order_by(Vehicle.id))]
