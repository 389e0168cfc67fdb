"""Observation batch bodies: what a shuttle reports."""

from __future__ import annotations

import json
from typing import Any

from pydantic import BaseModel, ConfigDict, Field, JsonValue, ValidationError

from app.vocabulary import VehicleState

__all__ = [
    "BATCH_EXAMPLES",
    "BatchAck",
    "BatchCreate",
    "DropoffIn",
    "LinkCountIn",
    "NodeObservationIn",
    "PickupIn",
    "StatusIn",
    "read_logged",
]

_TIME = Field(ge=0.0, le=1e12, description="event time, seconds")

# One report on the paper-campus network: a link driven, a wait, a pickup, the status after.
_LINK_COUNT: dict[str, JsonValue] = {
    "link": "n00->n01",
    "pedestrians": 2,
    "window_s": 14.5,
    "time": 124.0,
}
_NODE_OBSERVATION: dict[str, JsonValue] = {
    "node": "n00",
    "non_customers": 1,
    "window_s": 30.0,
    "time": 110.0,
}
_PICKUP: dict[str, JsonValue] = {"node": "n01", "time": 125.0}
_DROPOFF: dict[str, JsonValue] = {"node": "n07", "time": 139.0}
_STATUS: dict[str, JsonValue] = {
    "node": "n01",
    "state": "serving",
    "x": 147.02,
    "y": -6.55,
    "time": 125.0,
}
BATCH_EXAMPLES: dict[str, dict[str, Any]] = {
    "report": {
        "summary": "a link driven, a wait, a pickup and the status after",
        "value": {
            "seq": 1,
            "event_time": 125.0,
            "link_counts": [_LINK_COUNT],
            "node_observations": [_NODE_OBSERVATION],
            "pickups": [_PICKUP],
            "status": _STATUS,
        },
    },
    "dropoff": {
        "summary": "a customer dropped off: free again",
        "value": {
            "seq": 2,
            "event_time": 140.0,
            "dropoffs": [_DROPOFF],
            "status": {"node": "n07", "state": "free", "time": 140.0},
        },
    },
    "status": {
        "summary": "a status alone (where the vehicle is, and free)",
        "value": {
            "seq": 3,
            "event_time": 150.0,
            "status": {"node": "n07", "state": "free", "time": 150.0},
        },
    },
}
"""Named examples of :class:`BatchCreate` (the OpenAPI ``examples`` of its request body)."""


def _strict(example: JsonValue) -> ConfigDict:
    return ConfigDict(
        extra="forbid", strict=True, allow_inf_nan=False, json_schema_extra={"examples": [example]}
    )


class LinkCountIn(BaseModel):
    """Pedestrians who entered a link while the vehicle traversed it (moving observer)."""

    model_config = _strict(_LINK_COUNT)

    link: str = Field(min_length=1, max_length=140, description="a link id of the network")
    pedestrians: int = Field(ge=0, le=100_000, description="pedestrians counted")
    window_s: float = Field(gt=0.0, le=86_400.0, description="seconds spent on the link")
    time: float = _TIME


class NodeObservationIn(BaseModel):
    """Non-customer pedestrians who arrived at a node in the window (time - window_s, time],
    seen by the vehicle waiting there.

    Counted once however many vehicles report the same time: each node keeps the latest end of
    the windows it counted, and a window counts only its share after that (nothing if it ends
    before it), so report promptly and in event-time order.
    """

    model_config = _strict(_NODE_OBSERVATION)

    node: str = Field(min_length=1, max_length=64, description="a node id of the network")
    non_customers: int = Field(ge=0, le=100_000, description="pedestrians who did not hail")
    window_s: float = Field(gt=0.0, le=86_400.0, description="seconds watched, up to `time`")
    time: float = _TIME


class PickupIn(BaseModel):
    """A hail served: a customer picked up at a node."""

    model_config = _strict(_PICKUP)

    node: str = Field(min_length=1, max_length=64, description="a node id of the network")
    time: float = _TIME


class DropoffIn(BaseModel):
    """A customer dropped off at a node: the vehicle is free again."""

    model_config = _strict(_DROPOFF)

    node: str = Field(min_length=1, max_length=64, description="a node id of the network")
    time: float = _TIME


class StatusIn(BaseModel):
    """Where the vehicle is and whether it is free."""

    model_config = _strict(_STATUS)

    node: str = Field(min_length=1, max_length=64, description="the node it is at")
    state: VehicleState = Field(description="`free` to be hailed, or `serving` a customer")
    x: float | None = Field(None, ge=-1e7, le=1e7, description="position in metres, if known")
    y: float | None = Field(None, ge=-1e7, le=1e7, description="position in metres, if known")
    time: float = _TIME


class BatchCreate(BaseModel):
    """One report of a shuttle; `seq` makes retries safe (same number, same body: counted once)."""

    model_config = _strict(BATCH_EXAMPLES["report"]["value"])

    seq: int = Field(
        ge=1, le=2**53, description="the vehicle's number for this report: a retry repeats it"
    )
    event_time: float = _TIME
    link_counts: list[LinkCountIn] = Field(default_factory=list, max_length=100_000)
    node_observations: list[NodeObservationIn] = Field(default_factory=list, max_length=100_000)
    pickups: list[PickupIn] = Field(default_factory=list, max_length=100_000)
    dropoffs: list[DropoffIn] = Field(default_factory=list, max_length=100_000)
    status: StatusIn | None = None


def read_logged(text: str) -> BatchCreate:
    """A batch from the event log, read back the way the service accepted it.

    Bodies are logged as the vehicle sent them (decoded as UTF-8).  The service validates a
    body straight from its JSON and, only when that fails, as FastAPI would
    (:func:`json.loads` of the bytes, then Python validation; see :mod:`app.routing`), so the
    same two steps read it back: a body that starts with a byte order mark, say, is only
    accepted by the second.  Both are lax, as the service was before it typed bodies strictly
    (``"seq": 4.0`` was then accepted as 4), so that older logs replay as they were accepted.
    """
    try:
        return BatchCreate.model_validate_json(text, strict=False)
    except ValidationError:
        return BatchCreate.model_validate(json.loads(text.encode()), strict=False)


class BatchAck(BaseModel):
    """A batch accepted (now, or before: a retry)."""

    model_config = ConfigDict(
        json_schema_extra={
            "examples": [{"seq": 1, "duplicate": False, "observations": 4, "clock": 125.0}]
        }
    )

    seq: int
    duplicate: bool = Field(description="true when this batch had already been accepted")
    observations: int = Field(
        description="link counts, node observations, pickups, drop-offs and status in the batch"
    )
    clock: float = Field(description="the service's event-time clock after this batch")
