"""Network request and response bodies."""

from __future__ import annotations

from typing import Literal

from pydantic import BaseModel, ConfigDict, Field

__all__ = ["LinkIn", "NetworkCreate", "NetworkPublic", "NodeIn"]

_STRICT = ConfigDict(extra="forbid", strict=True, allow_inf_nan=False)
# PostgreSQL text cannot hold NUL characters: the name is stored as given.
_NO_NUL = r"^[^\x00]*$"


class NodeIn(BaseModel):
    model_config = _STRICT

    id: str = Field(min_length=1, max_length=64)
    x: float = Field(description="metres")
    y: float = Field(description="metres")


class LinkIn(BaseModel):
    model_config = _STRICT

    id: str | None = Field(None, min_length=1, max_length=140)
    origin: str = Field(min_length=1, max_length=64)
    destination: str = Field(min_length=1, max_length=64)
    length: float = Field(gt=0, le=1e6, description="metres")
    kind: Literal["street", "path"]


class NetworkCreate(BaseModel):
    """A network to load: nodes with coordinates in metres and directed links."""

    model_config = _STRICT

    name: str = Field("network", min_length=1, max_length=200, pattern=_NO_NUL)
    nodes: list[NodeIn] = Field(min_length=2, max_length=20_000)
    links: list[LinkIn] = Field(min_length=2, max_length=100_000)


class NetworkPublic(BaseModel):
    id: int
    name: str
    n_nodes: int
    n_links: int
    nodes: list[NodeIn]
    links: list[LinkIn]
