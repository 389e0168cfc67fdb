"""Scenarios: a network, pedestrian routes and the fleet's operating parameters."""

from __future__ import annotations

import math
from collections.abc import Mapping
from dataclasses import dataclass, field
from typing import Any

import numpy as np

from app.engine import Network, Speeds
from app.engine._validation import integer, real_number
from app.scenarios import paper_campus_network_data
from sim_client.world._profiles import RateProfile

__all__ = ["PedestrianRoute", "Scenario", "paper_campus_scenario", "random_routes_scenario"]


def _number(value: object, name: str, *, low: float, strict: bool = False) -> float:
    out = real_number(value, name)
    if not math.isfinite(out) or out < low or (strict and out == low):
        bound = f"> {low}" if strict else f">= {low}"
        raise ValueError(f"{name} must be finite and {bound}, got {value!r}")
    return out


@dataclass(frozen=True)
class PedestrianRoute:
    """A stream of pedestrians from one node to another.

    Parameters
    ----------
    origin, destination : str
        Node ids, different from each other.
    gamma : float
        Poisson arrival rate in pedestrians per second, ``>= 0`` (its average over the episode
        if the scenario has a time-varying :attr:`Scenario.profile`).
    customer_fraction : float
        Probability that an arriving pedestrian is a customer, in ``[0, 1]``.

    Raises
    ------
    ValueError
        If a field is out of range; the message names it.

    Examples
    --------
    >>> PedestrianRoute("n00", "n05", gamma=1 / 60, customer_fraction=0.5).gamma * 60
    1.0
    """

    origin: str
    destination: str
    gamma: float
    customer_fraction: float = 0.0

    def __post_init__(self) -> None:
        for name in ("origin", "destination"):
            value = getattr(self, name)
            if not isinstance(value, str) or not value:
                raise ValueError(f"PedestrianRoute.{name} must be a non-empty str, got {value!r}")
        if self.origin == self.destination:
            raise ValueError(f"PedestrianRoute.destination must differ from origin {self.origin!r}")
        object.__setattr__(self, "gamma", _number(self.gamma, "PedestrianRoute.gamma", low=0.0))
        f = _number(self.customer_fraction, "PedestrianRoute.customer_fraction", low=0.0)
        if f > 1.0:
            raise ValueError(f"PedestrianRoute.customer_fraction must be <= 1, got {f}")
        object.__setattr__(self, "customer_fraction", f)


@dataclass(frozen=True, kw_only=True)
class Scenario:
    """Everything a :class:`~sim_client.world.World` needs besides its random generator.

    Parameters
    ----------
    network_data : mapping
        The network in the JSON shape of :meth:`app.engine.Network.from_dict`.
    routes : tuple of PedestrianRoute
        Pedestrian routes; their nodes must be in the network.
    name : str, default "custom"
        Scenario name, for reports.
    n_vehicles : int, default 5
        Fleet size, ``1 <= n_vehicles <= n_nodes`` (vehicles start on distinct nodes).
    duration_s : float, default 3600.0
        Episode length in seconds, ``> 0``; pedestrians arrive during ``[0, duration_s)``.
    horizon_s : float, default 300.0
        Planning horizon in seconds, ``> 0``.
    route_links : int, default 5
        Links per exploration route (passed to the network and the dispatcher).
    walk_speed : float, default 1.5
        Pedestrian walking speed in m/s, ``> 0``.
    wait_s : float, default 30.0
        How long a customer waits for a vehicle at their origin, ``>= 0``.
    pickup_radius_m : float, default 20.0
        A free vehicle this close to a waiting customer's node serves them, ``>= 0`` (the
        paper's 20 m).  The world treats reaching the node as coming within the radius; a
        node observation's window is the customers' wait, not a time in the radius (see
        :mod:`sim_client.world._sensors`).
    profile : RateProfile, optional
        How the routes' rates vary over the episode: route ``r`` arrives at rate
        ``gamma_r * profile.factor(r, t)`` (see :mod:`sim_client.world._profiles`).  ``None``
        (the default) is the paper's constant world; every break of the profile must be
        before `duration_s`, so build the profile for the scenario's duration.

    Raises
    ------
    ValueError
        If a field is out of range, a route names an unknown node, or there are more vehicles
        than nodes; the message names the field.
    """

    network_data: Mapping[str, Any] = field(repr=False)
    routes: tuple[PedestrianRoute, ...]
    name: str = "custom"
    n_vehicles: int = 5
    duration_s: float = 3600.0
    horizon_s: float = 300.0
    route_links: int = 5
    walk_speed: float = 1.5
    wait_s: float = 30.0
    pickup_radius_m: float = 20.0
    profile: RateProfile | None = None

    def __post_init__(self) -> None:
        if not isinstance(self.network_data, Mapping) or "nodes" not in self.network_data:
            raise ValueError("Scenario.network_data must be a mapping with 'nodes' and 'links'")
        routes = tuple(self.routes)
        for i, route in enumerate(routes):
            if not isinstance(route, PedestrianRoute):
                raise ValueError(f"Scenario.routes[{i}] must be a PedestrianRoute, got {route!r}")
        object.__setattr__(self, "routes", routes)
        nodes = {str(node["id"]) for node in self.network_data["nodes"]}
        for i, route in enumerate(routes):
            for end in (route.origin, route.destination):
                if end not in nodes:
                    raise ValueError(f"Scenario.routes[{i}]: unknown node {end!r}")
        for name in ("n_vehicles", "route_links"):
            object.__setattr__(self, name, integer(getattr(self, name), f"Scenario.{name}", low=1))
        if self.n_vehicles > len(nodes):
            raise ValueError(
                f"Scenario.n_vehicles = {self.n_vehicles} exceeds the {len(nodes)} nodes"
            )
        for name, strict in (
            ("duration_s", True),
            ("horizon_s", True),
            ("walk_speed", True),
            ("wait_s", False),
            ("pickup_radius_m", False),
        ):
            value = _number(getattr(self, name), f"Scenario.{name}", low=0.0, strict=strict)
            object.__setattr__(self, name, value)
        if self.profile is not None:
            if not isinstance(self.profile, RateProfile):
                raise ValueError(
                    f"Scenario.profile must be a RateProfile or None, got {self.profile!r}"
                )
            if self.profile.breaks_s[-1] >= self.duration_s:
                raise ValueError(
                    f"Scenario.profile: its last break {self.profile.breaks_s[-1]} s is not "
                    f"before duration_s = {self.duration_s} (build it for this duration)"
                )

    def network(self) -> Network:
        """The scenario's network, walked at `walk_speed`, with its exploration routes.

        Returns
        -------
        Network
        """
        return Network.from_dict(
            self.network_data,
            speeds=Speeds(pedestrian=self.walk_speed),
            route_links=self.route_links,
        )


def random_routes_scenario(
    network_data: Mapping[str, Any],
    *,
    name: str = "custom",
    seed: int = 2017,
    customer_fraction: float = 0.5,
) -> Scenario:
    """The paper's demand on any network: ten random routes, three of them with customers.

    Ten routes with distinct origins, each at 1 pedestrian/min; three of the ten carry all
    the customers, each with customer fraction ``f = 0.5``; the other fields are the
    :class:`Scenario` defaults (5 vehicles, one hour, 5-minute horizons, 5-link routes,
    customers waiting 30 s for a vehicle within 20 m).

    Why ``f = 0.5``: the paper does not give the fraction.  With three customer routes at
    1 ped/min and ``f = 0.5`` there are 90 customers an hour, against 5 vehicles whose trips
    take about 1-3 minutes, so demand is within the fleet's capacity; yet one horizon brings
    7.5 customers on average to 3 nodes, which can exceed the free vehicles.  That is the
    regime the paper describes, where even the oracle incurs a horizon cost.

    Parameters
    ----------
    network_data : mapping
        Nodes and links in the shape of :meth:`app.engine.Network.from_dict`; at least 10
        nodes.
    name : str, default "custom"
        The scenario's name.
    seed : int, default 2017
        Seeds the routes: ``rng = numpy.random.default_rng(seed)`` draws the ten distinct
        origins (``rng.choice(n_nodes, 10, replace=False)``), then for each origin in turn a
        destination uniformly among the other nodes, then the three customer routes
        (``rng.choice(10, 3, replace=False)``).
    customer_fraction : float, default 0.5
        Customer fraction ``f`` of the three customer routes, in (0, 1]; 1.0 reads the
        paper's "three of the ten routes will have all customer arrivals" as every pedestrian
        there being a customer (a sensitivity case of the experiments).

    Returns
    -------
    Scenario

    Raises
    ------
    ValueError
        If `seed` is not a non-negative integer, `customer_fraction` is outside (0, 1], or
        the network has fewer than 10 nodes.
    """
    seed = integer(seed, "seed")
    if not 0.0 < real_number(customer_fraction, "customer_fraction") <= 1.0:
        raise ValueError(f"customer_fraction must be in (0, 1], got {customer_fraction!r}")
    ids = [str(node["id"]) for node in network_data["nodes"]]
    n = len(ids)
    if n < 10:
        raise ValueError(f"network_data needs at least 10 nodes for ten routes, got {n}")
    rng = np.random.default_rng(seed)
    origins = [int(o) for o in rng.choice(n, size=10, replace=False)]
    destinations = []
    for o in origins:
        d = int(rng.integers(n - 1))
        destinations.append(d + 1 if d >= o else d)
    customer_routes = {int(i) for i in rng.choice(10, size=3, replace=False)}
    routes = tuple(
        PedestrianRoute(
            ids[o],
            ids[d],
            gamma=1.0 / 60.0,
            customer_fraction=float(customer_fraction) if i in customer_routes else 0.0,
        )
        for i, (o, d) in enumerate(zip(origins, destinations, strict=True))
    )
    return Scenario(network_data=dict(network_data), routes=routes, name=name)


def paper_campus_scenario(
    *, seed: int = 2017, network_seed: int = 2017, customer_fraction: float = 0.5
) -> Scenario:
    """The paper's simulation on the synthetic ``paper-campus`` network.

    :func:`random_routes_scenario` (whose notes say why the customer fraction is 0.5) on
    :func:`app.scenarios.paper_campus_network_data`: ten routes with distinct origins at
    1 ped/min, three of them carrying all the customers at fraction 0.5; 5 vehicles, one hour,
    5-minute horizons, 5-link exploration routes, customers waiting 30 s for a vehicle within
    20 m.

    Parameters
    ----------
    seed : int, default 2017
        Seeds the routes, as :func:`random_routes_scenario` documents.
    network_seed : int, default 2017
        Seed of :func:`app.scenarios.paper_campus_network_data`.
    customer_fraction : float, default 0.5
        As :func:`random_routes_scenario` takes it.

    Returns
    -------
    Scenario

    Raises
    ------
    ValueError
        If a seed is not a non-negative integer or `customer_fraction` is outside (0, 1].

    Examples
    --------
    >>> s = paper_campus_scenario()
    >>> len(s.routes), len({r.origin for r in s.routes}), s.n_vehicles
    (10, 10, 5)
    >>> sorted(r.customer_fraction for r in s.routes)[-4:]
    [0.0, 0.5, 0.5, 0.5]
    """
    seed = integer(seed, "seed")
    data = paper_campus_network_data(network_seed)
    return random_routes_scenario(
        data, name="paper-campus", seed=seed, customer_fraction=customer_fraction
    )
