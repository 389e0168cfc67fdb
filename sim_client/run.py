"""One simulated episode against the dispatcher, in process or over HTTP.

``hailfleet-sim run`` is :func:`run_episode`: with no URL the fleet plays against the service's
dispatcher in this process (:class:`~sim_client.transports.inprocess.InProcessTransport`); with
a URL it plays against a running ``hailfleet serve`` over HTTP and WebSocket, first loading the
scenario's network there unless told not to.  ``speed`` paces the episode against the wall
clock (:func:`sim_client.realtime.run_paced`); without it the episode runs as fast as it can.

Over HTTP everything that can be checked is checked before the first write
(:func:`check_service`): that the service answers, that it takes the token, and that its
planner, eta, horizon, prior and event-time clock suit the episode.  Only then is the network
loaded (``PUT /v1/network``, which replaces the service's network and unplaces every vehicle)
and the fleet registered; both refuse a token that is not the admin's before they write
anything.
"""

from __future__ import annotations

import os
import time
from collections.abc import Mapping
from dataclasses import dataclass
from typing import Any

import httpx
import numpy as np

from app.engine import PLANNERS, Prior
from app.settings import DEFAULT_PLANNER
from sim_client.options import DispatchOptions, show_progress
from sim_client.realtime import run_paced
from sim_client.scenarios import network_file_scenario
from sim_client.scenarios import scenario as make_scenario
from sim_client.transport import Transport
from sim_client.transports.http import HttpTransport, ServiceError
from sim_client.transports.inprocess import InProcessTransport
from sim_client.world import EpisodeResult, Scenario, World

__all__ = ["PLANNER_ALIASES", "ServiceState", "check_service", "load_network", "run_episode"]

PLANNER_ALIASES: dict[str, str] = {
    "cc": "chance_constrained",
    "ev": "expected_value",
    **{p: p for p in PLANNERS},
}

Json = dict[str, Any]

_TOKEN_HINT = "pass the service's HAILFLEET_ADMIN_TOKEN (--admin-token or $HAILFLEET_ADMIN_TOKEN)"


def _message(response: httpx.Response) -> str:
    try:
        body = response.json()
    except ValueError:
        body = None
    if isinstance(body, dict) and "message" in body:
        return str(body["message"])
    return response.text[:200].replace("\n", " ")


def _check_url(url: str) -> str:
    try:
        base = httpx.URL(url)
    except httpx.InvalidURL as exc:
        raise ValueError(f"url: not a URL: {url!r} ({exc})") from None
    if base.scheme not in ("http", "https") or not base.host:
        raise ValueError(
            f"url: {url!r} is not an http:// or https:// URL with a host "
            "(e.g. http://127.0.0.1:8000)"
        )
    return str(base).rstrip("/")


@dataclass(frozen=True)
class ServiceState:
    """What a running service reports before an episode writes anything to it.

    Attributes
    ----------
    url : str
        Its base URL, normalised.
    network : dict
        ``GET /v1/network``: the current network.
    plan : dict
        ``GET /v1/plan``: the current horizon's plan (planner, eta, horizon, prior).
    vehicles : list of dict
        ``GET /v1/vehicles``: the registered vehicles.
    """

    url: str
    network: Json
    plan: Json
    vehicles: list[Json]


def check_service(
    url: str, admin_token: str, *, plan: bool = True, timeout: float = 10.0
) -> ServiceState:
    """Read a service's state with `admin_token`, writing nothing.

    Parameters
    ----------
    url : str
        The service's base URL.
    admin_token : str
        The token to read with (reads take the admin's, and a viewer's or vehicle's).
    plan : bool, default True
        Also read the plan and the fleet (else :attr:`ServiceState.plan` is empty, and
        :attr:`ServiceState.vehicles` too).
    timeout : float, default 10.0
        Seconds for each request.

    Returns
    -------
    ServiceState

    Raises
    ------
    ValueError
        If `url` is not an HTTP URL, nothing answers there, it is not a healthy
        ``hailfleet serve``, or it refuses the token; the message says what to do.
    """
    base = _check_url(url)
    headers = {"Authorization": f"Bearer {admin_token}"}
    with httpx.Client(base_url=base, timeout=timeout, trust_env=False) as client:

        def get(path: str) -> Any:
            try:
                r = client.get(path, headers=headers)
            except httpx.TransportError as exc:
                reason = str(exc) or type(exc).__name__
                raise ValueError(
                    f"url: nothing answers at {base} ({reason}): start hailfleet serve there, "
                    "or give the --url it listens on"
                ) from None
            if r.status_code in (401, 403):
                raise ValueError(
                    f"admin-token: the service at {base} refused the token "
                    f"(HTTP {r.status_code}: {_message(r)}); {_TOKEN_HINT}"
                )
            if r.status_code != 200:
                raise ValueError(
                    f"url: GET {path} at {base} answered HTTP {r.status_code} ({_message(r)}); "
                    "is it a hailfleet serve?"
                )
            try:
                return r.json()
            except ValueError:
                raise ValueError(
                    f"url: GET {path} at {base} did not answer JSON; is it a hailfleet serve?"
                ) from None

        get("/healthz")
        network = get("/v1/network")
        if not plan:
            return ServiceState(base, network, {}, [])
        current, vehicles = get("/v1/plan"), get("/v1/vehicles")
    if not (
        isinstance(current, dict) and {"planner", "horizon_start", "horizon_end"} <= set(current)
    ):
        raise ValueError(f"url: GET /v1/plan at {base} is not a hailfleet plan")
    return ServiceState(base, network, current, vehicles if isinstance(vehicles, list) else [])


def load_network(url: str, admin_token: str, data: Mapping[str, Any], *, name: str) -> None:
    """Make `data` the current network of the service at `url` (``PUT /v1/network``).

    Raises
    ------
    ValueError
        If the service refuses the token (it writes nothing then) or the network.
    ServiceError
        If the service cannot be reached or fails.
    """
    body = {"name": name, "nodes": data["nodes"], "links": data["links"]}
    headers = {"Authorization": f"Bearer {admin_token}"}
    try:
        with httpx.Client(base_url=url, timeout=30.0, trust_env=False) as client:
            r = client.put("/v1/network", json=body, headers=headers)
    except httpx.TransportError as exc:
        raise ServiceError(f"PUT /v1/network at {url}: {exc or type(exc).__name__}") from None
    if r.status_code in (401, 403):
        raise ValueError(
            f"admin-token: the service at {url} refused to load the network with this token "
            f"(HTTP {r.status_code}: {_message(r)}; nothing was changed); {_TOKEN_HINT}"
        )
    if 400 <= r.status_code < 500:
        raise ValueError(
            f"network: the service at {url} refused {name!r} (HTTP {r.status_code}: {_message(r)})"
        )
    if r.status_code != 200:
        raise ServiceError(f"PUT /v1/network at {url}: HTTP {r.status_code}: {_message(r)}")


def _problem(
    state: ServiceState,
    name: str,
    opts: DispatchOptions,
    sc: Scenario,
    expected: Prior,
    *,
    load: bool,
) -> str | None:
    """Why the service at `state` cannot play `sc` with planner `name`; None if it can."""
    url, plan = state.url, state.plan
    if plan["planner"] != name:
        return (
            f"planner: the service at {url} plans with {plan['planner']!r}, not {name!r} "
            "(set HAILFLEET_PLANNER there, or give --planner "
            f"{plan['planner']})"
        )
    if name == "chance_constrained" and plan.get("eta") != opts.eta:
        return (
            f"eta: the service at {url} plans with eta {plan.get('eta')}, not {opts.eta} "
            "(set HAILFLEET_ETA there, or give --eta)"
        )
    horizon = float(plan["horizon_end"]) - float(plan["horizon_start"])
    if horizon != sc.horizon_s:
        return (
            f"horizon: the service at {url} plans horizons of {horizon:g} s, the scenario "
            f"{sc.horizon_s:g} s (set HAILFLEET_HORIZON_S there)"
        )
    if float(plan["horizon_start"]) > 0:
        return (
            f"url: the service at {url} is already in horizon {plan.get('horizon')} (event "
            f"time {plan['horizon_start']:g} s or later); an episode starts at 0, so give it a "
            "fresh database"
        )
    p = plan.get("prior")
    if not isinstance(p, dict):
        return f"prior: the service at {url} does not report its prior (an older version)"
    served = Prior(p["link_alpha"], p["link_beta"], p["fraction_a"], p["fraction_b"])
    if served == expected:
        return None
    if load and opts.prior_link_alpha is None:
        # The service may derive its prior by the same rule: on its current network it must
        # then be the rule's prior of that network, and after the load the scenario's.
        from app.engine import Network

        try:
            current = Network.from_dict(state.network, route_links=sc.route_links)
        except ValueError:
            current = None
        if current is not None and served == opts.prior(current, sc.horizon_s):
            return None
    return (
        f"prior: the service at {url} plans with {served}, not {expected} (set "
        "HAILFLEET_PRIOR_* there; unset, the prior is derived from HAILFLEET_ETA, which must "
        "then match --eta)"
    )


def _build_scenario(
    scenario: str | None,
    network: str | os.PathLike[str] | None,
    *,
    seed: int,
    customer_fraction: float,
    duration_s: float | None,
    vehicles: int | None,
) -> Scenario:
    if network is not None:
        if scenario is not None:
            raise ValueError(
                "network: give either a scenario or a network file (--scenario or --network), "
                "not both"
            )
        return network_file_scenario(
            network,
            seed=seed,
            customer_fraction=customer_fraction,
            duration_s=duration_s,
            n_vehicles=vehicles,
        )
    return make_scenario(
        "paper-campus" if scenario is None else scenario,
        seed=seed,
        customer_fraction=customer_fraction,
        duration_s=duration_s,
        n_vehicles=vehicles,
    )


def _clock(seconds: float) -> str:
    s = max(0, round(seconds))
    return f"{s // 3600}:{s % 3600 // 60:02d}:{s % 60:02d}"


def _play(
    world: World,
    transport: Transport,
    *,
    speed: float | None,
    until: float | None,
    progress: bool,
) -> EpisodeResult:
    """Run `world`, as fast as possible or paced, with a bar of simulated time on stderr
    (when it is a terminal)."""
    if not (progress and show_progress(False)):
        if speed is None:
            return world.run(transport, until=until)
        return run_paced(world, transport, speed=speed, until=until)
    from rich.console import Console
    from rich.progress import BarColumn, Progress, TextColumn, TimeElapsedColumn

    bar = Progress(
        TextColumn("[progress.description]{task.description}"),
        BarColumn(),
        TextColumn("{task.fields[sim]} simulated"),
        TimeElapsedColumn(),
        console=Console(stderr=True),
        redirect_stdout=False,
        redirect_stderr=False,
        transient=True,
    )

    sc = world.scenario
    end = (sc.duration_s if until is None else float(until)) + sc.wait_s
    with bar:
        task = bar.add_task(sc.name, total=end, sim="")

        def show() -> None:
            bar.update(task, completed=world.now, sim=f"{_clock(world.now)} / {_clock(end)}")

        if speed is None:
            world.start(transport, until=until)
            # The events run in the same order whether stepped at once or in slices.
            t = 0.0
            while not world.finished:
                t = min(t + sc.horizon_s / 5.0, world.end_time)
                world.step_until(t)
                show()
            return world.result()

        def sleep(seconds: float) -> None:
            show()
            time.sleep(seconds)

        return run_paced(world, transport, speed=speed, until=until, sleep=sleep)


def run_episode(
    *,
    scenario: str | None = None,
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
    network: str | os.PathLike[str] | None = None,
    vehicles: int | None = None,
    duration_s: float | None = None,
    progress: bool = False,
) -> EpisodeResult:
    """Play one episode of `scenario` (or of the network in the file `network`) and return
    its result.

    Parameters
    ----------
    scenario : str, optional
        A name of :data:`sim_client.scenarios.SCENARIOS`; "paper-campus" unless `network` is
        given.
    planner : str, default :data:`app.settings.DEFAULT_PLANNER`
        In process: the planner (any of :data:`app.engine.PLANNERS`, or "cc", "ev").  Over
        HTTP the service's own planner is used; a different one here is an error.
    options : DispatchOptions, optional
        Eta, the prior and the sensors (defaults: eta 0.9, the exploring prior, the paper's
        sensors).  In process they set the dispatcher; over HTTP the service's own are used
        (a different eta or prior is an error).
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
        Play only the first `until` simulated seconds of the episode, ``0 < until <=
        duration`` (the same pedestrians): customers arrive until then, and the episode ends
        when the last of them has been served or walked (default: the whole duration).
    customer_fraction : float, default 0.5
        Customer fraction of the scenario's three customer routes.
    network : path, optional
        A network file as ``PUT /v1/network`` takes it, played with the paper's demand rule
        (:func:`sim_client.scenarios.network_file_scenario`) instead of a named scenario.
    vehicles : int, optional
        Fleet size (default: the scenario's, 5), at most the network's nodes.
    duration_s : float, optional
        Episode length in simulated seconds (default: the scenario's, 3600).
    progress : bool, default False
        Show a bar of simulated time on stderr (when it is a terminal).

    Returns
    -------
    EpisodeResult

    Raises
    ------
    ValueError
        If an argument is invalid, or over HTTP the service cannot be reached, refuses the
        token or does not suit the episode (its planner, eta, horizon, prior or clock); all
        of that is found before the service is written to.
    ServiceError
        If the service fails during the episode.
    """
    if planner not in PLANNER_ALIASES:
        raise ValueError(f"planner must be one of {sorted(PLANNER_ALIASES)}, got {planner!r}")
    name = PLANNER_ALIASES[planner]
    opts = DispatchOptions() if options is None else options
    if speed is not None:
        from app.engine._validation import positive_float

        positive_float(speed, "speed")
    sc = _build_scenario(
        scenario,
        network,
        seed=scenario_seed,
        customer_fraction=customer_fraction,
        duration_s=duration_s,
        vehicles=vehicles,
    )
    if until is not None and not (isinstance(until, int | float) and 0.0 < until <= sc.duration_s):
        raise ValueError(
            f"until must be a simulated time in (0, {sc.duration_s:g}], the episode's "
            f"duration, got {until!r}"
        )
    net = sc.network()
    expected = opts.prior(net, sc.horizon_s)
    world = World(
        sc,
        rng=np.random.default_rng(seed),
        prior=expected,
        waiting_link_counts=opts.waiting_link_counts,
    )
    transport: Transport
    if url is None:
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
            raise ValueError("admin_token is required to drive a service over HTTP: " + _TOKEN_HINT)
        # Everything the service can tell before it is written to.
        state = check_service(url, admin_token)
        problem = _problem(state, name, opts, sc, expected, load=load)
        if problem is not None:
            raise ValueError(problem)
        # The first writes; a token that is not the admin's is refused before either writes.
        if load:
            load_network(state.url, admin_token, sc.network_data, name=sc.name)
        transport = HttpTransport(state.url, admin_token=admin_token)
        if load:
            p = transport.plan().get("prior")
            now = (
                Prior(p["link_alpha"], p["link_beta"], p["fraction_a"], p["fraction_b"])
                if isinstance(p, dict)
                else None
            )
            if now != expected:
                transport.close()
                raise ValueError(
                    f"prior: the service at {state.url} plans with {now} on {sc.name!r} (loaded), "
                    f"not {expected} (set HAILFLEET_PRIOR_* there)"
                )
    try:
        return _play(world, transport, speed=speed, until=until, progress=progress)
    except ServiceError as exc:
        if exc.status in (401, 403):  # registering with a token that is not the admin's
            raise ValueError(f"admin-token: {exc}; {_TOKEN_HINT}") from None
        raise
    finally:
        transport.close()
