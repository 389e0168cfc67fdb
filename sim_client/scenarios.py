"""The scenarios the simulated fleet can play, by name.

``paper-campus`` is :func:`sim_client.world.paper_campus_scenario`.  ``mit-tech-square`` puts
the same demand (ten routes with distinct origins at 1 ped/min, three of them carrying all the
customers at fraction 0.5; 5 vehicles, one hour, 5-minute horizons, 5-link routes) on the real
network imported from OpenStreetMap (:func:`app.scenarios.mit_tech_square_network_data`).
"""

from __future__ import annotations

from collections.abc import Callable

from app.scenarios import mit_tech_square_network_data
from sim_client.world import Scenario, paper_campus_scenario, random_routes_scenario

__all__ = ["SCENARIOS", "scenario"]


def _mit_tech_square(*, seed: int = 2017, customer_fraction: float = 0.5) -> Scenario:
    return random_routes_scenario(
        mit_tech_square_network_data(),
        name="mit-tech-square",
        seed=seed,
        customer_fraction=customer_fraction,
    )


def _paper_campus(*, seed: int = 2017, customer_fraction: float = 0.5) -> Scenario:
    return paper_campus_scenario(seed=seed, customer_fraction=customer_fraction)


SCENARIOS: dict[str, Callable[..., Scenario]] = {
    "paper-campus": _paper_campus,
    "mit-tech-square": _mit_tech_square,
}


def scenario(name: str, *, seed: int = 2017, customer_fraction: float = 0.5) -> Scenario:
    """The scenario called `name` (one of :data:`SCENARIOS`), its routes drawn from `seed`,
    its three customer routes at `customer_fraction`.

    Examples
    --------
    >>> scenario("mit-tech-square").name
    'mit-tech-square'
    """
    try:
        factory = SCENARIOS[name]
    except KeyError:
        raise ValueError(f"scenario must be one of {sorted(SCENARIOS)}, got {name!r}") from None
    return factory(seed=seed, customer_fraction=customer_fraction)
