"""Registering shuttles and reading the fleet."""

from __future__ import annotations

import secrets

from app.auth import hash_token, new_token
from app.engine import Network
from app.store import FleetRow, Store
from app.vehicles.schemas import VehicleCreated, VehiclePublic

__all__ = ["fleet", "public", "register"]


def register(store: Store, name: str, *, vehicle_id: str | None = None) -> VehicleCreated:
    """Register a shuttle: a fresh bearer token (only its hash is stored) and id.

    `vehicle_id` replaces the random id, for simulations that must be reproducible (vehicles
    are ordered by id when assignments are made).
    """
    token = new_token()
    vehicle_id = vehicle_id or "v" + secrets.token_hex(6)
    store.add_vehicle(vehicle_id, name, hash_token(token))
    store.bump_fleet()
    return VehicleCreated(id=vehicle_id, name=name, token=token)


def public(vehicle: FleetRow, net: Network) -> VehiclePublic:
    """`vehicle` as the API shows it on `net`."""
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


def fleet(store: Store) -> list[VehiclePublic]:
    """Every vehicle's last reported state, by id."""
    _network_id, net = store.current_network()
    return [public(v, net) for v in store.fleet()]
