"""Network request and response bodies."""

from __future__ import annotations

from typing import Literal

from pydantic import BaseModel, ConfigDict, Field, JsonValue

__all__ = ["LinkIn", "NetworkCreate", "NetworkPublic", "NodeIn"]

# A triangle of one-way streets: about the smallest network there is to dispatch on.
_NODES: list[JsonValue] = [
    {"id": "n00", "x": 0.0, "y": 0.0},
    {"id": "n01", "x": 147.02, "y": -6.55},
    {"id": "n02", "x": 60.0, "y": 120.0},
]
_LINKS: list[JsonValue] = [
    {"id": "n00->n01", "origin": "n00", "destination": "n01", "length": 155.45, "kind": "street"},
    {"id": "n01->n02", "origin": "n01", "destination": "n02", "length": 160.2, "kind": "street"},
    {"id": "n02->n00", "origin": "n02", "destination": "n00", "length": 134.16, "kind": "street"},
]


def _strict(example: JsonValue) -> ConfigDict:
    return ConfigDict(
        extra="forbid", strict=True, allow_inf_nan=False, json_schema_extra={"examples": [example]}
    )


# PostgreSQL text cannot hold NUL characters: the name is stored as given.
_NO_NUL = r"^[^\x00]*$"


class NodeIn(BaseModel):
    """A node (a junction or a stop) at planar coordinates in metres."""

    model_config = _strict(_NODES[0])

    id: str = Field(min_length=1, max_length=64, description="unique in the network")
    x: float = Field(description="metres")
    y: float = Field(description="metres")


class LinkIn(BaseModel):
    """A directed link from one node to another: a street vehicles drive, or a footpath
    pedestrians walk (and vehicles do not)."""

    model_config = _strict(_LINKS[0])

    id: str | None = Field(
        None,
        min_length=1,
        max_length=140,
        description="unique in the network; omitted: `origin->destination`",
    )
    origin: str = Field(min_length=1, max_length=64, description="a node id")
    destination: str = Field(min_length=1, max_length=64, description="a node id")
    length: float = Field(gt=0, le=1e6, description="metres")
    kind: Literal["street", "path"] = Field(description="`street`: vehicles drive it too")


class NetworkCreate(BaseModel):
    """A network to load: nodes with coordinates in metres and directed links."""

    model_config = _strict({"name": "triangle", "nodes": _NODES, "links": _LINKS})

    name: str = Field("network", min_length=1, max_length=200, pattern=_NO_NUL)
    nodes: list[NodeIn] = Field(min_length=2, max_length=20_000)
    links: list[LinkIn] = Field(min_length=2, max_length=100_000)


class NetworkPublic(BaseModel):
    """The current network, as it was loaded."""

    model_config = ConfigDict(
        json_schema_extra={
            "examples": [
                {
                    "id": 2,
                    "name": "triangle",
                    "n_nodes": 3,
                    "n_links": 3,
                    "nodes": _NODES,
                    "links": _LINKS,
                }
            ]
        }
    )

    id: int = Field(description="the network's number: each load makes a new one")
    name: str
    n_nodes: int
    n_links: int
    nodes: list[NodeIn]
    links: list[LinkIn]
