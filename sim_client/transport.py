"""How the simulated fleet talks to the dispatcher: one protocol, two transports.

The fleet (:mod:`sim_client.world`) only ever calls these methods, with and receiving the
service's JSON bodies as plain dicts (``BatchCreate``, ``BatchAck``, ``AssignmentPublic``,
``PlanPublic``, ``NodePosteriorPublic``, ``NetworkPublic``; see ``openapi/openapi.json``).
:class:`sim_client.transports.inprocess.InProcessTransport` runs the service's own dispatcher
logic in this process with storage in memory; :class:`sim_client.transports.http.HttpTransport`
talks to a running ``hailfleet serve`` over HTTP and WebSocket.
"""

from __future__ import annotations

from typing import Any, Protocol

__all__ = ["Transport"]

Json = dict[str, Any]


class Transport(Protocol):
    """The dispatcher as the fleet sees it."""

    def network(self) -> Json:
        """The current network, as ``GET /v1/network`` returns it (nodes, links)."""
        ...

    def register(self, name: str) -> str:
        """Register a shuttle; returns its vehicle id (the transport keeps its token)."""
        ...

    def report(self, vehicle_id: str, batch: Json) -> Json:
        """Post one observation batch (``BatchCreate``); returns the ``BatchAck``."""
        ...

    def assignment(self, vehicle_id: str) -> Json:
        """The vehicle's current ``AssignmentPublic``, reflecting every report made so far."""
        ...

    def pushed(self) -> list[Json]:
        """Assignments that changed since the last call, of any vehicle (may be empty).

        Over HTTP these are the WebSocket pushes received so far; in process, the assignments
        whose version changed.  Never blocks.
        """
        ...

    def plan(self) -> Json:
        """The current horizon's ``PlanPublic`` (vehicles per node)."""
        ...

    def node_posteriors(self) -> list[Json]:
        """Every node's ``NodePosteriorPublic``."""
        ...

    def close(self) -> None:
        """Release connections; the transport is unusable afterwards."""
        ...
