"""Vehicle request and response bodies."""

from __future__ import annotations

from pydantic import BaseModel, ConfigDict, Field

from app.vocabulary import VehicleState

__all__ = ["VehicleCreate", "VehicleCreated", "VehiclePublic"]

# PostgreSQL text cannot hold NUL characters: names stored as given must not contain one.
_NO_NUL = r"^[^\x00]*$"


_ID = "v3c9a1f02b7d4"


class VehicleCreate(BaseModel):
    """A shuttle to register."""

    model_config = ConfigDict(
        extra="forbid", strict=True, json_schema_extra={"examples": [{"name": "shuttle-7"}]}
    )

    name: str = Field(
        "shuttle",
        min_length=1,
        max_length=200,
        pattern=_NO_NUL,
        description="for people: need not be unique",
    )


class VehicleCreated(BaseModel):
    """A registered shuttle: its id and the token it reports with."""

    model_config = ConfigDict(
        json_schema_extra={
            "examples": [
                {
                    "id": _ID,
                    "name": "shuttle-7",
                    "token": "z8H5IlKKZUjwoYydiJSW6PiEchjmvJ3EWI3H1ONo2Kg",
                }
            ]
        }
    )

    id: str = Field(description="the vehicle's id in paths (`/v1/vehicles/{vehicle_id}/...`)")
    name: str
    token: str = Field(description="bearer token for this vehicle's writes; shown only once")


class VehiclePublic(BaseModel):
    """A vehicle and its last reported state (all null before its first status report)."""

    model_config = ConfigDict(
        json_schema_extra={
            "examples": [
                {
                    "id": _ID,
                    "name": "shuttle-7",
                    "state": "free",
                    "node": "n01",
                    "x": 147.02,
                    "y": -6.55,
                    "state_time": 140.0,
                }
            ]
        }
    )

    id: str
    name: str
    state: VehicleState = Field(description="`free` to be hailed, or `serving` a customer")
    node: str | None = Field(description="the node of its latest status report")
    x: float | None = Field(description="reported position in metres; null: none reported")
    y: float | None = Field(description="reported position in metres; null: none reported")
    state_time: float | None = Field(description="event time of its latest status, seconds")
