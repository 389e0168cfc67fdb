"""The simulated campus world: pedestrians, customers, shuttles and sensors (pure, seeded).

:class:`World` plays one episode of a :class:`Scenario` against a
:class:`~sim_client.transport.Transport`, in simulated time and deterministically for a
generator seed and the transport's answers; :mod:`sim_client.realtime` paces it against the
wall clock.  The protocol and the sensor model are documented in
:mod:`sim_client.world._world`.
"""

from __future__ import annotations

from sim_client.world._events import EventQueue
from sim_client.world._scenario import (
    PedestrianRoute,
    Scenario,
    paper_campus_scenario,
    random_routes_scenario,
)
from sim_client.world._world import EpisodeResult, World

__all__ = [
    "EpisodeResult",
    "EventQueue",
    "PedestrianRoute",
    "Scenario",
    "World",
    "paper_campus_scenario",
    "random_routes_scenario",
]
