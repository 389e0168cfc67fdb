"""The scenarios the simulated fleet can play, by name.

``paper-campus`` is :func:`sim_client.world.paper_campus_scenario`.  ``mit-tech-square`` puts
the same demand (ten routes with distinct origins at 1 ped/min, three of them carrying all the
customers at fraction 0.5; 5 vehicles, one hour, 5-minute horizons, 5-link routes) on the real
network imported from OpenStreetMap (:func:`app.scenarios.mit_tech_square_network_data`).
"""

from __future__ import annotations

from collections.abc import Callable, Mapping
from typing import Any

import numpy as np

from app.scenarios import mit_tech_square_network_data
from sim_client.world import PedestrianRoute, Scenario, paper_campus_scenario

__all__ = ["SCENARIOS", "random_routes_scenario", "scenario"]


def random_routes_scenario(network_data: Mapping[str, Any], *, name: str, seed: int) -> Scenario:
    """The paper's demand on any network: ten random routes, three with customers.

    The routes are drawn exactly as :func:`sim_client.world.paper_campus_scenario` documents
    (distinct origins, a destination uniformly among the other nodes, three customer routes),
    from ``numpy.random.default_rng(seed)``.

    Parameters
    ----------
    network_data : mapping
        Nodes and links, as ``Network.from_dict`` takes them; at least 10 nodes.
    name : str
        The scenario's name.
    seed : int
        Seeds the routes, ``>= 0``.

    Returns
    -------
    Scenario

    Raises
    ------
    ValueError
        If `seed` is negative or the network has fewer than 10 nodes.
    """
    if isinstance(seed, bool) or not isinstance(seed, (int, np.integer)) or seed < 0:
        raise ValueError(f"seed must be a non-negative integer, got {seed!r}")
    ids = [str(node["id"]) for node in network_data["nodes"]]
    n = len(ids)
    if n < 10:
        raise ValueError(f"network_data needs at least 10 nodes for ten routes, got {n}")
    rng = np.random.default_rng(int(seed))
    origins = [int(o) for o in rng.choice(n, size=10, replace=False)]
    destinations = []
    for o in origins:
        d = int(rng.integers(n - 1))
        destinations.append(d + 1 if d >= o else d)
    customers = {int(i) for i in rng.choice(10, size=3, replace=False)}
    routes = tuple(
        PedestrianRoute(
            ids[o], ids[d], gamma=1.0 / 60.0, customer_fraction=0.5 if i in customers else 0.0
        )
        for i, (o, d) in enumerate(zip(origins, destinations, strict=True))
    )
    return Scenario(network_data=dict(network_data), routes=routes, name=name)


def _mit_tech_square(*, seed: int = 2017) -> Scenario:
    return random_routes_scenario(mit_tech_square_network_data(), name="mit-tech-square", seed=seed)


def _paper_campus(*, seed: int = 2017) -> Scenario:
    return paper_campus_scenario(seed=seed)


SCENARIOS: dict[str, Callable[..., Scenario]] = {
    "paper-campus": _paper_campus,
    "mit-tech-square": _mit_tech_square,
}


def scenario(name: str, *, seed: int = 2017) -> Scenario:
    """The scenario called `name` (one of :data:`SCENARIOS`), its routes drawn from `seed`.

    Examples
    --------
    >>> scenario("mit-tech-square").name
    'mit-tech-square'
    """
    try:
        factory = SCENARIOS[name]
    except KeyError:
        raise ValueError(f"scenario must be one of {sorted(SCENARIOS)}, got {name!r}") from None
    return factory(seed=seed)
