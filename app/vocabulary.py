"""The words the service, its storage and its API share: order kinds, vehicle states, plan
statuses, and how the engine's assignment kinds become orders."""

from __future__ import annotations

from collections.abc import Mapping
from typing import Final, Literal

from app.engine import VehicleKind

__all__ = ["ORDER_OF_ASSIGNMENT", "OrderKind", "PlanStatus", "VehicleState"]

OrderKind = Literal["wait", "route", "serve", "idle"]
"""What a vehicle is told: wait at a node, drive an exploration route, serve the customer it
carries, or (no position on the current network yet) nothing."""

VehicleState = Literal["free", "serving"]
"""What a vehicle reports: free to be hailed, or carrying a customer."""

PlanStatus = Literal["computing", "done"]
"""A horizon's plan: claimed by a worker that is computing it, or made."""

ORDER_OF_ASSIGNMENT: Final[Mapping[VehicleKind, OrderKind | None]] = {
    "wait": "wait",
    "explore": "route",
    "serve": "serve",
    "continue": None,
}
"""The order each kind of :func:`app.engine.assign_vehicles` result gives; ``None``: the order
the vehicle is driving stands."""
