"""The scenarios the simulated fleet can play, by name.

``paper-campus`` is :func:`sim_client.world.paper_campus_scenario`.  ``mit-tech-square`` puts
the same demand (ten routes with distinct origins at 1 ped/min, three of them carrying all the
customers at fraction 0.5; 5 vehicles, one hour, 5-minute horizons, 5-link routes) on the real
network imported from OpenStreetMap (:func:`app.scenarios.mit_tech_square_network_data`).
Either can be played over another duration, with another fleet size and with a time-varying
rate profile (:data:`sim_client.world.PROFILES`).

Any other network (a file as ``PUT /v1/network`` takes it: ``hailfleet network import-osm``'s
output, ``hailfleet-sim network generate``'s, or one written by hand) is played by
:func:`network_file_scenario` with the same demand rule,
:func:`sim_client.world.random_routes_scenario`: ten routes with distinct origins drawn from the
scenario seed, each at 1 pedestrian/min, three of them carrying the customers.
"""

from __future__ import annotations

import dataclasses
import json
import math
import os
from collections.abc import Callable, Mapping
from pathlib import Path
from typing import Any

from app.scenarios import mit_tech_square_network_data
from sim_client.world import Scenario, paper_campus_scenario, random_routes_scenario
from sim_client.world import profile as rate_profile

__all__ = ["SCENARIOS", "network_file_scenario", "read_network_file", "scenario"]

_MIN_NODES = 10
"""Nodes the demand rule needs: ten routes with distinct origins."""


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
    n_vehicles: int | None = None,
) -> Scenario:
    """The scenario called `name` (one of :data:`SCENARIOS`), its routes drawn from `seed`,
    its three customer routes at `customer_fraction`.

    `duration_s` (default: the scenario's own, one hour) replaces the episode's length, and
    `profile` (one of :data:`sim_client.world.PROFILES`) is built for that final duration by
    :func:`sim_client.world.profile`; ``"constant"`` leaves :attr:`Scenario.profile` at
    ``None``, the paper's world.  `n_vehicles` (default: the scenario's own, 5) replaces the
    fleet size, at most the network's nodes (vehicles start on distinct nodes).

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
    >>> scenario("paper-campus", n_vehicles=12, duration_s=600).n_vehicles
    12
    """
    try:
        factory = SCENARIOS[name]
    except KeyError:
        raise ValueError(f"scenario must be one of {sorted(SCENARIOS)}, got {name!r}") from None
    out = factory(seed=seed, customer_fraction=customer_fraction)
    return _adjusted(out, profile=profile, duration_s=duration_s, n_vehicles=n_vehicles)


def _adjusted(
    out: Scenario, *, profile: str, duration_s: float | None, n_vehicles: int | None
) -> Scenario:
    if duration_s is not None:
        if (
            isinstance(duration_s, bool)
            or not isinstance(duration_s, int | float)
            or not math.isfinite(duration_s)
            or duration_s <= 0
        ):
            raise ValueError(
                f"duration_s (--duration) must be a positive number of simulated seconds, "
                f"got {duration_s!r}"
            )
        out = dataclasses.replace(out, duration_s=float(duration_s))
    if n_vehicles is not None:
        nodes = len(out.network_data["nodes"])
        if isinstance(n_vehicles, bool) or not isinstance(n_vehicles, int) or n_vehicles < 1:
            raise ValueError(f"n_vehicles (--vehicles) must be an integer >= 1, got {n_vehicles!r}")
        if n_vehicles > nodes:
            raise ValueError(
                f"n_vehicles (--vehicles) = {n_vehicles} exceeds the {nodes} nodes of "
                f"{out.name}: every vehicle starts on a node of its own, so give {nodes} or fewer"
            )
        out = dataclasses.replace(out, n_vehicles=n_vehicles)
    rates = rate_profile(profile, out.duration_s)
    if not rates.is_constant:
        out = dataclasses.replace(out, profile=rates)
    return out


def read_network_file(path: str | os.PathLike[str]) -> dict[str, Any]:
    """Read a network file as ``PUT /v1/network`` takes it, checked as the service checks it.

    The body is validated by the service's own schema (:class:`app.network.schemas.NetworkCreate`:
    string ids, positive lengths, ``"street"`` or ``"path"`` links, no other fields) and the
    network by the engine (:meth:`app.engine.Network.from_dict`: known nodes, no repeated
    links, strongly connected...), so a file that plays here also loads into a service.

    Parameters
    ----------
    path : path
        A JSON file: ``{"name" (optional), "nodes": [{"id", "x", "y"}, ...], "links":
        [{"id" (optional), "origin", "destination", "length", "kind"}, ...]}``.

    Returns
    -------
    dict
        ``name`` (the file's, or its stem), ``nodes`` and ``links``.

    Raises
    ------
    ValueError
        If the file is missing or unreadable, is not JSON, or is not a valid network; the
        message names the file and, for a bad network, the first bad item.
    """
    from pydantic import ValidationError

    from app.engine import Network
    from app.network.schemas import NetworkCreate

    file = Path(path)
    try:
        text = file.read_text(encoding="utf-8")
    except FileNotFoundError:
        raise ValueError(f"network: no such file: {file}") from None
    except (OSError, UnicodeDecodeError) as exc:
        raise ValueError(f"network: cannot read {file}: {exc}") from None
    try:
        data = json.loads(text)
    except json.JSONDecodeError as exc:
        raise ValueError(f"network: {file} is not JSON: {exc}") from None
    if not isinstance(data, Mapping):
        raise ValueError(
            f"network: {file} is not a network: a JSON object with nodes and links expected"
        )
    body = {"name": file.stem, **data}
    try:
        checked = NetworkCreate.model_validate(body).model_dump(exclude_none=True)
    except ValidationError as exc:
        first = exc.errors()[0]
        where = ".".join(str(part) for part in first["loc"]) or "body"
        more = exc.error_count() - 1
        also = f" (and {more} more problem{'s' if more > 1 else ''})" if more else ""
        raise ValueError(
            f"network: {file} is not a network: {where}: {first['msg']}{also}"
        ) from None
    try:
        Network.from_dict(checked)
    except ValueError as exc:
        raise ValueError(f"network: {file} is not a valid network: {exc}") from None
    return checked


def network_file_scenario(
    path: str | os.PathLike[str],
    *,
    seed: int = 2017,
    customer_fraction: float = 0.5,
    profile: str = "constant",
    duration_s: float | None = None,
    n_vehicles: int | None = None,
) -> Scenario:
    """The paper's demand on the network in the file at `path` (:func:`read_network_file`).

    The rule of :func:`sim_client.world.random_routes_scenario`: ten routes with distinct
    origins drawn from `seed` (each destination uniform among the other nodes), each at 1
    pedestrian/min, three of them carrying all the customers at `customer_fraction`; 5
    vehicles unless `n_vehicles` says otherwise, one hour unless `duration_s` does, 5-minute
    horizons and 5-link exploration routes.  The scenario is named after the file's ``name``.

    Parameters
    ----------
    path : path
        The network file.
    seed, customer_fraction, profile, duration_s, n_vehicles
        As :func:`scenario` takes them.

    Returns
    -------
    Scenario

    Raises
    ------
    ValueError
        If the file is not a valid network (see :func:`read_network_file`), has fewer than
        10 nodes, or an argument is out of range.
    """
    data = read_network_file(path)
    nodes = len(data["nodes"])
    if nodes < _MIN_NODES:
        raise ValueError(
            f"network: {Path(path)} has {nodes} nodes; the demand rule draws ten routes with "
            f"distinct origins, so it needs at least {_MIN_NODES}"
        )
    name = str(data.pop("name"))
    out = random_routes_scenario(data, name=name, seed=seed, customer_fraction=customer_fraction)
    return _adjusted(out, profile=profile, duration_s=duration_s, n_vehicles=n_vehicles)
