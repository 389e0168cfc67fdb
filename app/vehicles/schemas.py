"""Vehicle request and response bodies."""

from __future__ import annotations

from pydantic import BaseModel, ConfigDict, Field

from app.vocabulary import VehicleState

__all__ = ["VehicleCreate", "VehicleCreated", "VehiclePublic"]

# PostgreSQL text cannot hold NUL characters: names stored as given must not contain one.
_NO_NUL = r"^[^\x00]*$"


class VehicleCreate(BaseModel):
    model_config = ConfigDict(extra="forbid", strict=True)

    name: str = Field("shuttle", min_length=1, max_length=200, pattern=_NO_NUL)


class VehicleCreated(BaseModel):
    id: str
    name: str
    token: str = Field(description="bearer token for this vehicle's writes; shown only once")


class VehiclePublic(BaseModel):
    id: str
    name: str
    state: VehicleState
    node: str | None
    x: float | None
    y: float | None
    state_time: float | None
