"""Dashboard read bodies."""

from __future__ import annotations

from pydantic import BaseModel, Field

from app.vocabulary import OrderKind, VehicleState

__all__ = ["FleetVehiclePublic", "HailsPublic"]


class FleetVehiclePublic(BaseModel):
    """A vehicle's last reported state and its stored order."""

    id: str
    name: str
    state: VehicleState
    node: str | None = Field(description="node of its latest report")
    x: float | None = Field(description="reported position in metres (else the node's)")
    y: float | None
    state_time: float | None
    kind: OrderKind = Field(
        description="its stored order: wait at `target`; drive `route`; serving; or none yet"
    )
    target: str | None = Field(None, description="the node to wait at (`kind` wait)")
    route: list[str] = Field(default_factory=list, description="link ids, in order")
    horizon: int | None = Field(None, description="the horizon its order was made for")
    version: int = 0


class HailsPublic(BaseModel):
    """Hails served in one planning horizon, summed over the nodes."""

    horizon: int
    horizon_start: float = Field(description="seconds")
    served: int
