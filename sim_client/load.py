"""Load test: many simulated shuttles at once against a running ``hailfleet serve`` (loopback only).

Every shuttle is one asyncio task sharing one keep-alive :class:`httpx.AsyncClient`.  It
registers, then at its own pace (exponential gaps, `rate_hz` batches and `fetch_rate_hz`
assignment reads a second on average) reports what it saw driving the served network: the
pedestrians who entered the link it just drove (Poisson, from a per-link rate drawn once per
run), sometimes the non-customers seen while waiting at a node, pickups and drop-offs, and its
status; its event time advances by the drive and wait times, its ``seq`` by one a batch.  When
its last read order was a route starting where it is, it drives that route; otherwise a random
out-link.

Each shuttle waits for a response before its next request (a closed loop), so at most
`vehicles` requests are in flight.  The run stops at `duration_s` of wall time (requests still
in flight are abandoned, not counted) or after `max_requests` requests, whichever comes first.
"""

from __future__ import annotations

import asyncio
import ipaddress
import time
from collections import Counter
from dataclasses import dataclass, field
from typing import Any, cast

import httpx
import numpy as np

from app.engine import Network
from app.engine._validation import integer, positive_float
from app.vocabulary import VehicleState
from sim_client.world._sensors import (
    Batch,
    Dropoff,
    NodeObservation,
    Pickup,
    batch,
    dropoff,
    link_count,
    node_observation,
    pickup,
    status,
)

__all__ = ["LoadSummary", "OperationStats", "check_loopback", "run_load"]

Json = dict[str, Any]

_NODE_WAIT_S = 30.0
_PICKUP_PROBABILITY = 0.05
_NODE_OBSERVATION_PROBABILITY = 0.3


def check_loopback(url: str) -> str:
    """`url` without a trailing slash, if its host is a loopback address.

    Parameters
    ----------
    url : str
        An ``http://`` or ``https://`` URL.

    Returns
    -------
    str
        The URL, normalized.

    Raises
    ------
    ValueError
        If `url` is not an HTTP URL or its host is not ``localhost``, in 127.0.0.0/8 or ``::1``.

    Examples
    --------
    >>> check_loopback("http://127.0.0.1:8000/")
    'http://127.0.0.1:8000'
    >>> check_loopback("http://example.com")  # doctest: +ELLIPSIS
    Traceback (most recent call last):
    ...
    ValueError: url: the load test targets only loopback hosts (...), not 'example.com'
    """
    try:
        parsed = httpx.URL(url)
    except (httpx.InvalidURL, TypeError) as exc:
        raise ValueError(f"url: not a URL: {url!r} ({exc})") from None
    if parsed.scheme not in ("http", "https") or not parsed.host:
        raise ValueError(f"url: must be an http:// or https:// URL with a host, got {url!r}")
    host = parsed.host
    try:
        loopback = host == "localhost" or ipaddress.ip_address(host).is_loopback
    except ValueError:
        loopback = False
    if not loopback:
        raise ValueError(
            "url: the load test targets only loopback hosts (localhost, 127.0.0.0/8, ::1), "
            f"not {host!r}"
        )
    return str(parsed).rstrip("/")


@dataclass(frozen=True)
class OperationStats:
    """Latency of one kind of request (every response, successful or not).

    Attributes
    ----------
    count : int
        Responses received (and transport failures).
    errors : int
        Of these, how many failed (a status >= 400 or no response).
    p50_ms, p99_ms : float
        Median and 99th percentile latency in milliseconds (NaN if `count` is 0).
    """

    count: int
    errors: int
    p50_ms: float
    p99_ms: float


@dataclass(frozen=True)
class LoadSummary:
    """What a load test measured.

    Attributes
    ----------
    url : str
        The target.
    vehicles : int
        Shuttles started; `registered` of them registered.
    registered : int
        Shuttles whose registration succeeded.
    elapsed_s : float
        Wall time from the first request to the stop.
    connections : int
        The size of the client's connection pool (so the most requests in flight at once).
    requests : int
        Requests completed (with a response or a transport failure).
    in_flight : int
        Requests sent but still unanswered at the stop (abandoned, in no other figure).
    requests_per_s : float
        ``requests / elapsed_s``.
    operations : dict of str to OperationStats
        By operation: ``network``, ``register``, ``report``, ``assignment``.
    errors : dict of str to int
        Failures by HTTP status (``"503"``) or exception name (``"ReadTimeout"``).
    stopped_by : str
        ``"duration"``, ``"max_requests"``, or ``"error"`` (the network could not be read).
    """

    url: str
    vehicles: int
    registered: int
    elapsed_s: float
    connections: int
    requests: int
    in_flight: int
    requests_per_s: float
    operations: dict[str, OperationStats]
    errors: dict[str, int]
    stopped_by: str

    @property
    def error_count(self) -> int:
        """Failed requests of any kind."""
        return sum(self.errors.values())

    def format(self) -> str:
        """A human-readable table of the figures."""
        lines = [
            f"load: {self.registered}/{self.vehicles} vehicles registered, "
            f"{self.elapsed_s:.1f} s against {self.url} (stopped by {self.stopped_by})",
            f"requests: {self.requests} ({self.requests_per_s:.1f}/s) on up to "
            f"{self.connections} connections, errors: {self.error_count}, "
            f"unanswered at the stop: {self.in_flight}",
            f"{'operation':<12}{'count':>8}{'per s':>9}{'errors':>8}{'p50 ms':>9}{'p99 ms':>9}",
        ]
        for name, op in self.operations.items():
            rate = op.count / self.elapsed_s if self.elapsed_s > 0 else 0.0
            lines.append(
                f"{name:<12}{op.count:>8}{rate:>9.1f}{op.errors:>8}"
                f"{op.p50_ms:>9.1f}{op.p99_ms:>9.1f}"
            )
        if self.errors:
            lines.append(
                "errors by status: "
                + ", ".join(f"{k}: {v}" for k, v in sorted(self.errors.items()))
            )
        return "\n".join(lines)


class _Exhausted(Exception):
    """The request budget is spent."""


@dataclass
class _Recorder:
    max_requests: int
    issued: int = 0
    registered: int = 0
    latencies: dict[str, list[float]] = field(default_factory=dict)
    op_errors: Counter[str] = field(default_factory=Counter)
    errors: Counter[str] = field(default_factory=Counter)
    exhausted: asyncio.Event = field(default_factory=asyncio.Event)

    def take(self) -> None:
        if self.issued >= self.max_requests:
            self.exhausted.set()
            raise _Exhausted
        self.issued += 1

    def record(self, op: str, seconds: float, error: str | None) -> None:
        self.latencies.setdefault(op, []).append(1000.0 * seconds)
        if error is not None:
            self.op_errors[op] += 1
            self.errors[error] += 1

    def operations(self) -> dict[str, OperationStats]:
        out = {}
        for op, values in self.latencies.items():
            a = np.asarray(values)
            out[op] = OperationStats(
                count=a.size,
                errors=self.op_errors[op],
                p50_ms=float(np.percentile(a, 50)) if a.size else float("nan"),
                p99_ms=float(np.percentile(a, 99)) if a.size else float("nan"),
            )
        return out


async def _call(
    client: httpx.AsyncClient,
    rec: _Recorder,
    op: str,
    method: str,
    path: str,
    *,
    headers: dict[str, str],
    body: Json | None = None,
) -> Any:
    """One request, timed; its JSON on success, None (recorded as an error) otherwise."""
    rec.take()
    start = time.perf_counter()
    try:
        response = await client.request(method, path, headers=headers, json=body)
    except httpx.HTTPError as exc:
        rec.record(op, time.perf_counter() - start, type(exc).__name__)
        return None
    rec.record(
        op,
        time.perf_counter() - start,
        str(response.status_code) if response.status_code >= 400 else None,
    )
    return response.json() if response.status_code < 400 else None


@dataclass(frozen=True)
class _World:
    """The served network as the shuttles drive it, and the pedestrian rates they count."""

    network: Network
    link_rate: list[float]
    node_rate: list[float]

    @classmethod
    def from_network(cls, data: Json, rng: np.random.Generator) -> _World:
        """The network of a ``NetworkPublic`` body, and rates drawn from `rng`."""
        net = Network.from_dict(data)
        link_rate = rng.gamma(1.0, 1.0 / 60.0, net.n_links).tolist()
        node_rate = rng.gamma(1.0, 1.0 / 60.0, net.n_nodes).tolist()
        return cls(network=net, link_rate=link_rate, node_rate=node_rate)


@dataclass
class _Shuttle:
    """One simulated vehicle's state between its batches (`node` is a node index)."""

    world: _World
    rng: np.random.Generator
    node: int
    clock: float
    seq: int = 0
    serving_links: int = 0
    planned: list[int] = field(default_factory=list)

    def follow(self, order: Json | None) -> None:
        """Drive the route of `order` next if it starts where the shuttle is."""
        if not order or order.get("kind") != "route" or not order.get("route"):
            return
        net = self.world.network
        route = []
        for link_id in order["route"]:
            try:
                route.append(net.link_index(link_id))
            except ValueError:
                continue  # a link of another network: skipped
        if route and int(net.link_origin[route[0]]) == self.node:
            self.planned = route

    def next_batch(self) -> Batch:
        """Drive one link (and sometimes wait at its end); the batch that reports it."""
        w, rng = self.world, self.rng
        net = w.network
        self.seq += 1
        link = self.planned.pop(0) if self.planned else int(rng.choice(net.out_links(self.node)))
        window = float(net.link_time[link])
        start = self.clock
        self.clock = round(start + window, 3)
        self.node = int(net.link_destination[link])
        node_id = net.node_ids[self.node]
        seen_on_link = int(rng.poisson(w.link_rate[link] * window))
        counts = [link_count(net.link_ids[link], seen_on_link, round(window, 3), self.clock)]
        dropoffs: list[Dropoff] = []
        pickups: list[Pickup] = []
        observations: list[NodeObservation] = []
        if self.serving_links > 0:
            self.serving_links -= 1
            if self.serving_links == 0:
                dropoffs.append(dropoff(node_id, self.clock))
        elif rng.random() < _PICKUP_PROBABILITY:
            self.serving_links = int(rng.integers(1, 5))
            self.planned = []
            pickups.append(pickup(node_id, self.clock))
        elif rng.random() < _NODE_OBSERVATION_PROBABILITY:
            self.clock = round(self.clock + _NODE_WAIT_S, 3)
            seen = int(rng.poisson(w.node_rate[self.node] * _NODE_WAIT_S))
            observations.append(node_observation(node_id, seen, _NODE_WAIT_S, self.clock))
        state: VehicleState = "serving" if self.serving_links > 0 else "free"
        return batch(
            self.seq,
            self.clock,
            link_counts=counts,
            node_observations=observations,
            pickups=pickups,
            dropoffs=dropoffs,
            status=status(node_id, state, self.clock),
        )


async def _drive(
    index: int,
    client: httpx.AsyncClient,
    rec: _Recorder,
    world: _World,
    rng: np.random.Generator,
    *,
    admin: dict[str, str],
    rate_hz: float,
    fetch_rate_hz: float,
) -> bool:
    """One shuttle until cancelled or out of budget; whether it registered."""
    try:
        created = await _call(
            client,
            rec,
            "register",
            "POST",
            "/v1/vehicles",
            headers=admin,
            body={"name": f"load-{index}"},
        )
        if created is None:
            return False
        rec.registered += 1
        vid = created["id"]
        auth = {"Authorization": f"Bearer {created['token']}"}
        node = int(rng.choice(world.network.n_nodes))
        shuttle = _Shuttle(world, rng, node=node, clock=float(rng.uniform(0.0, 60.0)))
        loop = asyncio.get_running_loop()
        next_report = loop.time() + rng.exponential(1.0 / rate_hz)
        next_fetch = loop.time() + rng.exponential(1.0 / fetch_rate_hz)
        while True:
            delay = min(next_report, next_fetch) - loop.time()
            if delay > 0:
                await asyncio.sleep(delay)
            if next_report <= next_fetch:
                await _call(
                    client,
                    rec,
                    "report",
                    "POST",
                    f"/v1/vehicles/{vid}/observations",
                    headers=auth,
                    body=cast(Json, shuttle.next_batch()),
                )
                next_report = max(next_report, loop.time()) + rng.exponential(1.0 / rate_hz)
            else:
                order = await _call(
                    client,
                    rec,
                    "assignment",
                    "GET",
                    f"/v1/vehicles/{vid}/assignment",
                    headers=auth,
                )
                shuttle.follow(order)
                next_fetch = max(next_fetch, loop.time()) + rng.exponential(1.0 / fetch_rate_hz)
    except _Exhausted:
        return True


async def _until_stopped(tasks: list[asyncio.Task[bool]], rec: _Recorder, deadline: float) -> str:
    """Wait for the deadline or the end of the budget, then cancel `tasks`; what stopped."""
    exhausted = asyncio.create_task(rec.exhausted.wait())
    pending: set[asyncio.Task[Any]] = {exhausted, *tasks}
    stopped_by = "duration"
    try:
        while len(pending) > 1:
            remaining = deadline - time.perf_counter()
            if remaining <= 0:
                break
            done, pending = await asyncio.wait(
                pending, timeout=remaining, return_when=asyncio.FIRST_COMPLETED
            )
            if exhausted in done:
                stopped_by = "max_requests"
                break
            for task in done:
                task.result()  # a shuttle that failed with a bug fails the run
        else:
            stopped_by = "error"  # every shuttle ended: none could register
    finally:
        for task in [exhausted, *tasks]:
            task.cancel()
        await asyncio.gather(exhausted, *tasks, return_exceptions=True)
    return stopped_by


async def _load(
    url: str,
    *,
    vehicles: int,
    duration_s: float,
    admin_token: str,
    rng: np.random.Generator,
    rate_hz: float,
    fetch_rate_hz: float,
    max_requests: int,
    timeout: float,
    connections: int,
) -> LoadSummary:
    rec = _Recorder(max_requests)
    admin = {"Authorization": f"Bearer {admin_token}"}
    limits = httpx.Limits(max_connections=connections, max_keepalive_connections=connections)
    started = time.perf_counter()
    deadline = started + duration_s
    async with httpx.AsyncClient(
        base_url=url, timeout=timeout, limits=limits, trust_env=False
    ) as client:
        try:
            net = await asyncio.wait_for(
                _call(client, rec, "network", "GET", "/v1/network", headers=admin), duration_s
            )
        except (_Exhausted, TimeoutError):
            net = None
        if net is None:
            stopped_by = "error"
        else:
            world = _World.from_network(net, rng)
            tasks = [
                asyncio.create_task(
                    _drive(
                        i,
                        client,
                        rec,
                        world,
                        child,
                        admin=admin,
                        rate_hz=rate_hz,
                        fetch_rate_hz=fetch_rate_hz,
                    )
                )
                for i, child in enumerate(rng.spawn(vehicles))
            ]
            stopped_by = await _until_stopped(tasks, rec, deadline)
    elapsed = time.perf_counter() - started
    requests = sum(len(v) for v in rec.latencies.values())
    return LoadSummary(
        url=url,
        vehicles=vehicles,
        registered=rec.registered,
        elapsed_s=elapsed,
        connections=connections,
        requests=requests,
        in_flight=rec.issued - requests,
        requests_per_s=requests / elapsed if elapsed > 0 else 0.0,
        operations=rec.operations(),
        errors=dict(rec.errors),
        stopped_by=stopped_by,
    )


def run_load(
    url: str,
    *,
    vehicles: int,
    duration_s: float,
    admin_token: str,
    rng: np.random.Generator,
    rate_hz: float = 1.0,
    fetch_rate_hz: float = 0.5,
    max_requests: int = 100_000,
    timeout: float = 30.0,
    connections: int | None = None,
) -> LoadSummary:
    """Run a load test of `vehicles` shuttles against the service at `url`.

    Parameters
    ----------
    url : str
        The service, on a loopback host only.
    vehicles : int
        Shuttles to run at once (each registers a new vehicle).
    duration_s : float
        Wall time to run for, in seconds.
    admin_token : str
        The service's admin token (to register the shuttles).
    rng : numpy.random.Generator
        The randomness of the pedestrian rates, the routes, the counts and the paces.
    rate_hz : float, default 1.0
        Batches a second per shuttle, on average.
    fetch_rate_hz : float, default 0.5
        Assignment reads a second per shuttle, on average.
    max_requests : int, default 100_000
        Stop after this many requests in all.
    timeout : float, default 30.0
        Seconds for each request.
    connections : int, optional
        Cap the client's connection pool, and so the requests in flight at once (the
        shuttles queue for a connection; the wait counts in the latency).  Default: one per
        shuttle, as if each were on its own.

    Returns
    -------
    LoadSummary
        Request rate, latency per operation and errors.

    Raises
    ------
    ValueError
        If `url` is not on a loopback host, or an argument is out of range (named).
    """
    url = check_loopback(url)
    vehicles = integer(vehicles, "vehicles", low=1)
    max_requests = integer(max_requests, "max_requests", low=1)
    duration_s = positive_float(duration_s, "duration_s")
    rate_hz = positive_float(rate_hz, "rate_hz")
    fetch_rate_hz = positive_float(fetch_rate_hz, "fetch_rate_hz")
    timeout = positive_float(timeout, "timeout")
    connections = (
        vehicles + 1 if connections is None else integer(connections, "connections", low=1)
    )
    if not isinstance(admin_token, str) or not admin_token:
        raise ValueError("admin_token must be a non-empty string")
    if not isinstance(rng, np.random.Generator):
        raise ValueError(f"rng must be a numpy.random.Generator, got {type(rng).__name__}")
    return asyncio.run(
        _load(
            url,
            vehicles=vehicles,
            duration_s=duration_s,
            admin_token=admin_token,
            rng=rng,
            rate_hz=rate_hz,
            fetch_rate_hz=fetch_rate_hz,
            max_requests=max_requests,
            timeout=timeout,
            connections=connections,
        )
    )
