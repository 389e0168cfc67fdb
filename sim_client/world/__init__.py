"""The simulated campus world: pedestrians, customers, shuttles and sensors (pure, seeded).

:class:`World` plays one episode of a :class:`Scenario` against a
:class:`~sim_client.transport.Transport`, in simulated time and deterministically for a
generator seed and the transport's answers; :mod:`sim_client.realtime` paces it against the
wall clock.  The episode is documented in :mod:`sim_client.world._world`, the fleet's
protocol in :mod:`sim_client.world._fleet`, the sensor model in
:mod:`sim_client.world._sensors`; a :class:`RateProfile` (:func:`profile`) makes the routes'
rates vary over the episode.

The parts: :mod:`~sim_client.world._events` (the event queue), ``_scenario`` and
``_profiles`` (what is played), ``_pedestrians`` (the pedestrians, sampled up front),
``_vehicle`` (one shuttle's state), ``_orders`` (the dispatcher's orders as driven),
``_sensors`` (the readings and the batches that carry them), ``_fleet`` (the shuttles acting on
their events), ``_estimation`` (true rates, estimates, horizon costs), ``_result``
(:class:`EpisodeResult`) and ``_world`` (:class:`World`, which schedules the episode and
measures it).
"""

from __future__ import annotations

from sim_client.world._events import EventQueue
from sim_client.world._profiles import (
    MELBOURNE_HOURLY_MEANS,
    PROFILES,
    RateProfile,
    constant_profile,
    diurnal_profile,
    melbourne_hourly_means,
    profile,
    step_profile,
)
from sim_client.world._result import EpisodeResult
from sim_client.world._scenario import (
    PedestrianRoute,
    Scenario,
    paper_campus_scenario,
    random_routes_scenario,
)
from sim_client.world._world import World

__all__ = [
    "MELBOURNE_HOURLY_MEANS",
    "PROFILES",
    "EpisodeResult",
    "EventQueue",
    "PedestrianRoute",
    "RateProfile",
    "Scenario",
    "World",
    "constant_profile",
    "diurnal_profile",
    "melbourne_hourly_means",
    "paper_campus_scenario",
    "profile",
    "random_routes_scenario",
    "step_profile",
]
