"""The scenarios the simulated fleet can play, by name.

``paper-campus`` is :func:`sim_client.world.paper_campus_scenario`.  ``mit-tech-square`` puts
the same demand (ten routes with distinct origins at 1 ped/min, three of them carrying all the
customers at fraction 0.5; 5 vehicles, one hour, 5-minute horizons, 5-link routes) on the real
network imported from OpenStreetMap (:func:`app.scenarios.mit_tech_square_network_data`).
Either can be played over another duration and with a time-varying rate profile
(:data:`sim_client.world.PROFILES`).
"""

from __future__ import annotations

import dataclasses
from collections.abc import Callable

from app.scenarios import mit_tech_square_network_data
from sim_client.world import Scenario, paper_campus_scenario, random_routes_scenario
from sim_client.world import profile as rate_profile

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


def scenario(
    name: str,
    *,
    seed: int = 2017,
    customer_fraction: float = 0.5,
    profile: str = "constant",
    duration_s: float | None = None,
) -> Scenario:
    """The scenario called `name` (one of :data:`SCENARIOS`), its routes drawn from `seed`,
    its three customer routes at `customer_fraction`.

    `duration_s` (default: the scenario's own, one hour) replaces the episode's length, and
    `profile` (one of :data:`sim_client.world.PROFILES`) is built for that final duration by
    :func:`sim_client.world.profile`; ``"constant"`` leaves :attr:`Scenario.profile` at
    ``None``, the paper's world.

    Raises
    ------
    ValueError
        If `name` or `profile` is unknown (the message names the choices), or an argument is
        out of range.

    Examples
    --------
    >>> scenario("mit-tech-square").name
    'mit-tech-square'
    >>> s = scenario("paper-campus", profile="diurnal", duration_s=4 * 3600.0)
    >>> s.duration_s, s.profile.name, s.profile.breaks_s[1]
    (14400.0, 'diurnal', 900.0)
    """
    try:
        factory = SCENARIOS[name]
    except KeyError:
        raise ValueError(f"scenario must be one of {sorted(SCENARIOS)}, got {name!r}") from None
    out = factory(seed=seed, customer_fraction=customer_fraction)
    if duration_s is not None:
        out = dataclasses.replace(out, duration_s=duration_s)
    rates = rate_profile(profile, out.duration_s)
    if not rates.is_constant:
        out = dataclasses.replace(out, profile=rates)
    return out
