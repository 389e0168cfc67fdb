"""Dashboard read bodies."""

from __future__ import annotations

from typing import Literal

from pydantic import BaseModel, ConfigDict, Field, JsonValue

from app.vocabulary import OrderKind, VehicleState

__all__ = ["Activity", "FleetVehiclePublic", "HailsPublic"]

Activity = Literal["driving", "waiting", "exploring", "serving", "idle"]
"""What a vehicle is doing now, from its last report and its stored order together
(:func:`app.dashboard.service.activity`)."""

_EXAMPLE: dict[str, JsonValue] = {
    "id": "v63eb22b0e01d",
    "name": "shuttle-4",
    "state": "free",
    "node": "n27",
    "x": 119.46,
    "y": 505.43,
    "state_time": 2182.0,
    "kind": "wait",
    "target": "n28",
    "route": [],
    "horizon": 7,
    "version": 17,
    "activity": "driving",
    "activity_node": "n28",
    "route_ahead": [],
}


class FleetVehiclePublic(BaseModel):
    """A vehicle's last reported state, its stored order, and what the two say it is doing."""

    model_config = ConfigDict(json_schema_extra={"examples": [_EXAMPLE]})

    id: str
    name: str
    state: VehicleState
    node: str | None = Field(description="node of its latest report")
    x: float | None = Field(description="reported position in metres (else the node's)")
    y: float | None
    state_time: float | None = Field(description="event time of its latest status report")
    kind: OrderKind = Field(
        description="its stored order: wait at `target`; drive `route`; serving; or none yet"
    )
    target: str | None = Field(None, description="the node to wait at (`kind` wait)")
    route: list[str] = Field(default_factory=list, description="link ids, in order")
    horizon: int | None = Field(None, description="the horizon its order was made for")
    version: int = 0
    activity: Activity = Field(
        "idle",
        description="what it is doing now: `serving` (its last status says it carries a "
        "customer); `waiting` (free, at the node its wait order names); `driving` (free, "
        "told to wait at a node it has not reached yet); `exploring` (free, links of its "
        "exploration route still ahead); `idle` (free with no order to carry out: no "
        "position yet, no order yet, its route driven, or dropped off and not yet ordered)",
    )
    activity_node: str | None = Field(
        None,
        description="the node it waits at (`waiting`), drives to (`driving`), or whose "
        "exploration route ends at (`exploring`); null otherwise",
    )
    route_ahead: list[str] = Field(
        default_factory=list,
        description="`exploring`: the links of its route still ahead of its last reported "
        "node, in order (what the dispatcher counts as visits to come); empty otherwise",
    )


class HailsPublic(BaseModel):
    """Hails served in one planning horizon, summed over the nodes."""

    model_config = ConfigDict(
        json_schema_extra={"examples": [{"horizon": 7, "horizon_start": 2100.0, "served": 3}]}
    )

    horizon: int = Field(description="index of the planning horizon (event time // horizon)")
    horizon_start: float = Field(description="event time the horizon starts at, seconds")
    served: int = Field(description="customers picked up in the horizon (0: none)")
