"""One simulated episode against the dispatcher, in process or over HTTP.

``hailfleet-sim run`` is :func:`run_episode`: with no URL the fleet plays against the service's
dispatcher in this process (:class:`~sim_client.transports.inprocess.InProcessTransport`); with
a URL it plays against a running ``hailfleet serve`` over HTTP and WebSocket, first loading the
scenario's network there unless told not to.  ``speed`` paces the episode against the wall
clock (:func:`sim_client.realtime.run_paced`); without it the episode runs as fast as it can.
"""

from __future__ import annotations

from collections.abc import Mapping
from typing import Any

import httpx
import numpy as np

from app.engine import PLANNERS, Prior
from app.settings import DEFAULT_PLANNER
from sim_client.options import DispatchOptions
from sim_client.realtime import run_paced
from sim_client.scenarios import scenario as make_scenario
from sim_client.transport import Transport
from sim_client.transports.http import HttpTransport
from sim_client.transports.inprocess import InProcessTransport
from sim_client.world import EpisodeResult, World

__all__ = ["PLANNER_ALIASES", "load_network", "run_episode"]

PLANNER_ALIASES: dict[str, str] = {
    "cc": "chance_constrained",
    "ev": "expected_value",
    **{p: p for p in PLANNERS},
}


def load_network(url: str, admin_token: str, data: Mapping[str, Any], *, name: str) -> None:
    """Make `data` the current network of the service at `url` (``PUT /v1/network``)."""
    body = {"name": name, "nodes": data["nodes"], "links": data["links"]}
    with httpx.Client(base_url=url, timeout=30.0, trust_env=False) as client:
        r = client.put("/v1/network", json=body, headers={"Authorization": f"Bearer {admin_token}"})
    if r.status_code != 200:
        raise RuntimeError(f"PUT /v1/network: {r.status_code} {r.text[:300]}")


def run_episode(
    *,
    scenario: str = "paper-campus",
    planner: str = DEFAULT_PLANNER,
    options: DispatchOptions | None = None,
    seed: int = 0,
    scenario_seed: int = 2017,
    url: str | None = None,
    admin_token: str | None = None,
    load: bool = True,
    speed: float | None = None,
    until: float | None = None,
    customer_fraction: float = 0.5,
) -> EpisodeResult:
    """Play one episode of `scenario` and return its result.

    Parameters
    ----------
    scenario : str, default "paper-campus"
        A name of :data:`sim_client.scenarios.SCENARIOS`.
    planner : str, default :data:`app.settings.DEFAULT_PLANNER`
        In process: the planner (any of :data:`app.engine.PLANNERS`, or "cc", "ev").  Over
        HTTP the service's own planner is used; a different one here is an error.
    options : DispatchOptions, optional
        Eta, the prior and the sensors (defaults: eta 0.9, the exploring prior, the paper's
        sensors).  In process they set the dispatcher; over HTTP the service's own are used
        (a different eta is an error) and the prior it reports is the stationary counter's.
    seed : int, default 0
        Seeds the world (pedestrians, starting nodes).
    scenario_seed : int, default 2017
        Seeds the scenario's routes.
    url : str, optional
        A running ``hailfleet serve``; in process when omitted.
    admin_token : str, optional
        The service's admin token (required with `url`).
    load : bool, default True
        With `url`: load the scenario's network into the service first.
    speed : float, optional
        Simulated seconds per wall-clock second; as fast as possible when omitted.
    until : float, optional
        Stop at this simulated time instead of the scenario's end.
    customer_fraction : float, default 0.5
        Customer fraction of the scenario's three customer routes.

    Returns
    -------
    EpisodeResult

    Raises
    ------
    ValueError
        If an argument is invalid, or over HTTP the service plans with another planner.
    """
    if planner not in PLANNER_ALIASES:
        raise ValueError(f"planner must be one of {sorted(PLANNER_ALIASES)}, got {planner!r}")
    name = PLANNER_ALIASES[planner]
    opts = DispatchOptions() if options is None else options
    sc = make_scenario(scenario, seed=scenario_seed, customer_fraction=customer_fraction)
    transport: Transport
    net = sc.network()
    if url is None:
        prior = opts.prior(net, sc.horizon_s)
        world = World(
            sc,
            rng=np.random.default_rng(seed),
            prior=prior,
            waiting_link_counts=opts.waiting_link_counts,
        )
        transport = InProcessTransport(
            sc.network_data,
            planner=name,
            eta=opts.eta,
            horizon_s=sc.horizon_s,
            route_links=sc.route_links,
            true_counts=world.true_customer_counts if name == "oracle" else None,
            settings={**opts.settings(net, sc.horizon_s), "planner_seed": seed},
        )
    else:
        if not admin_token:
            raise ValueError("admin_token is required to drive a service over HTTP")
        if load:
            load_network(url, admin_token, sc.network_data, name=sc.name)
        transport = HttpTransport(url, admin_token=admin_token)
        plan = transport.plan()
        problem = None
        if plan["planner"] != name:
            problem = (
                f"planner: the service at {url} plans with {plan['planner']!r}, not {name!r} "
                "(set HAILFLEET_PLANNER there)"
            )
        elif name == "chance_constrained" and plan["eta"] != opts.eta:
            problem = f"eta: the service at {url} plans with eta {plan['eta']}, not {opts.eta}"
        elif plan["horizon_end"] - plan["horizon_start"] != sc.horizon_s:
            problem = (
                f"horizon: the service at {url} plans horizons of "
                f"{plan['horizon_end'] - plan['horizon_start']:g} s, the scenario "
                f"{sc.horizon_s:g} s (set HAILFLEET_HORIZON_S there)"
            )
        elif plan["horizon_start"] > 0:
            problem = (
                f"url: the service at {url} is already at event time {plan['horizon_start']:g} "
                "s; an episode starts at 0, so give it a fresh database"
            )
        p = plan.get("prior")
        if problem is None and not isinstance(p, dict):
            problem = f"prior: the service at {url} does not report its prior (an older version)"
        served = (
            Prior(p["link_alpha"], p["link_beta"], p["fraction_a"], p["fraction_b"])
            if isinstance(p, dict)
            else Prior()
        )
        if problem is None and served != opts.prior(net, sc.horizon_s):
            problem = (
                f"prior: the service at {url} plans with {served}, not "
                f"{opts.prior(net, sc.horizon_s)} (set HAILFLEET_PRIOR_* there; unset, the "
                "prior is derived from HAILFLEET_ETA, which must then match --eta)"
            )
        if problem is not None:
            transport.close()
            raise ValueError(problem)
        world = World(
            sc,
            rng=np.random.default_rng(seed),
            prior=served,
            waiting_link_counts=opts.waiting_link_counts,
        )
    try:
        if speed is None:
            return world.run(transport, until=until)
        return run_paced(world, transport, speed=speed, until=until)
    finally:
        transport.close()
