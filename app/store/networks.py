"""The engine networks of the stored network records, built once per process."""

from __future__ import annotations

import json
import threading
from dataclasses import dataclass
from typing import Any

from app.engine import Network

__all__ = ["NetworkCache", "NetworkRow"]


@dataclass(frozen=True, slots=True)
class NetworkRow:
    """A stored network: its record id and name and its JSON shape (nodes and links)."""

    id: int
    name: str
    nodes: list[dict[str, Any]]
    links: list[dict[str, Any]]

    @property
    def n_nodes(self) -> int:
        return len(self.nodes)

    @property
    def n_links(self) -> int:
        return len(self.links)


class NetworkCache:
    """Network records and their engine networks by record id.

    Building a network (all-pairs travel times, candidate routes) is not free, and records
    never change once written: each is parsed and built once per process, on first use, and
    kept.  Safe to share between threads.

    Parameters
    ----------
    route_links : int
        Links per candidate exploration route of the networks built.
    """

    def __init__(self, route_links: int) -> None:
        self._route_links = route_links
        self._built: dict[int, tuple[NetworkRow, Network]] = {}
        self._lock = threading.Lock()

    def known(self, record_id: int) -> tuple[NetworkRow, Network] | None:
        """The record and network of `record_id` if they were built already."""
        return self._built.get(record_id)

    def build(self, record_id: int, name: str, data: str) -> tuple[NetworkRow, Network]:
        """The record and network of `record_id`, parsed from its JSON `data` on first use."""
        with self._lock:
            entry = self._built.get(record_id)
            if entry is None:
                shape = json.loads(data)
                net = Network.from_dict(shape, route_links=self._route_links)
                row = NetworkRow(record_id, name, shape["nodes"], shape["links"])
                entry = self._built[record_id] = (row, net)
            return entry
