"""Observation batch bodies: what a shuttle reports."""

from __future__ import annotations

import json

from pydantic import BaseModel, ConfigDict, Field, ValidationError

from app.vocabulary import VehicleState

__all__ = [
    "BatchAck",
    "BatchCreate",
    "DropoffIn",
    "LinkCountIn",
    "NodeObservationIn",
    "PickupIn",
    "StatusIn",
    "read_logged",
]

_STRICT = ConfigDict(extra="forbid", strict=True, allow_inf_nan=False)
_TIME = Field(ge=0.0, le=1e12, description="event time, seconds")


class LinkCountIn(BaseModel):
    """Pedestrians who entered a link while the vehicle traversed it (moving observer)."""

    model_config = _STRICT

    link: str = Field(min_length=1, max_length=140)
    pedestrians: int = Field(ge=0, le=100_000)
    window_s: float = Field(gt=0.0, le=86_400.0)
    time: float = _TIME


class NodeObservationIn(BaseModel):
    """Non-customer pedestrians who arrived at a node in the window (time - window_s, time],
    seen by the vehicle waiting there.

    Counted once however many vehicles report the same time: each node keeps the latest end of
    the windows it counted, and a window counts only its share after that (nothing if it ends
    before it), so report promptly and in event-time order.
    """

    model_config = _STRICT

    node: str = Field(min_length=1, max_length=64)
    non_customers: int = Field(ge=0, le=100_000)
    window_s: float = Field(gt=0.0, le=86_400.0)
    time: float = _TIME


class PickupIn(BaseModel):
    """A hail served: a customer picked up at a node."""

    model_config = _STRICT

    node: str = Field(min_length=1, max_length=64)
    time: float = _TIME


class DropoffIn(BaseModel):
    model_config = _STRICT

    node: str = Field(min_length=1, max_length=64)
    time: float = _TIME


class StatusIn(BaseModel):
    """Where the vehicle is and whether it is free."""

    model_config = _STRICT

    node: str = Field(min_length=1, max_length=64)
    state: VehicleState
    x: float | None = Field(None, ge=-1e7, le=1e7)
    y: float | None = Field(None, ge=-1e7, le=1e7)
    time: float = _TIME


class BatchCreate(BaseModel):
    """One report of a shuttle; `seq` makes retries safe (same number, same body: counted once)."""

    model_config = _STRICT

    seq: int = Field(ge=1, le=2**53)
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
    seq: int
    duplicate: bool = Field(description="true when this batch had already been accepted")
    observations: int
    clock: float = Field(description="the service's event-time clock after this batch")
