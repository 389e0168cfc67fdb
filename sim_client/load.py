"""Load test: many simulated shuttles at once against running ``hailfleet serve`` replicas.

Every shuttle is one asyncio task with a keep-alive connection of its own, on the tool's lean
HTTP/1.1 client (:mod:`sim_client._http1`: the tool shares the machine it measures).  It
registers, then at its own pace (exponential gaps, `rate_hz` batches and `fetch_rate_hz`
assignment reads a second on average) reports what it saw driving the served network: the
pedestrians who entered the link it just drove (Poisson, from a per-link rate drawn once per
run), sometimes the non-customers seen while waiting at a node, pickups and drop-offs, and its
status; its event time advances by the drive and wait times, its ``seq`` by one a batch.  When
its last read order was a route starting where it is, it drives that route; otherwise a random
out-link.  With several URLs (replicas of one service on one database), shuttle ``i`` talks
only to URL ``i mod n``; the network is read from the first.

Each shuttle waits for a response before its next request (a closed loop), so at most
`vehicles` requests are in flight, and a slow server lowers the achieved rate below the offered
``vehicles * (rate_hz + fetch_rate_hz)``.  The run stops at `duration_s` of wall time (requests
still in flight are abandoned, not counted) or after `max_requests` requests, whichever comes
first.

A request that fails with a transport read error (:class:`~sim_client._http1.ReadError`,
:class:`~sim_client._http1.RemoteProtocolError`: typically a keep-alive connection the server
closed as the request went out) is sent once more on a fresh connection; the retry is
counted and its latency is that of both attempts.  Retrying is safe: the service acknowledges
a batch sent again with the same ``seq`` and body without counting it twice, and reads change
nothing.

The summary has, per operation, the count, errors, retries, p50 / p99 / max latency and the
achieved rate against the offered one; errors by kind; the tool's own CPU time (so that a run
bound by the generator shows as such); given the server's process ids (same machine), the
server's CPU time from ``/proc``; and the seconds of the run whose paced requests had a p99
over 100 ms, with the slowest (:func:`slow_seconds`).
"""

from __future__ import annotations

import asyncio
import gc
import ipaddress
import json
import math
import os
import random
import time
from collections import Counter
from collections.abc import Sequence
from dataclasses import asdict, dataclass, field
from pathlib import Path
from typing import Any, cast

import httpx
import numpy as np

from app.engine import Network
from app.engine._validation import integer, positive_float
from app.vocabulary import VehicleState
from sim_client._http1 import (
    Connection,
    ReadError,
    RemoteProtocolError,
    Response,
    Target,
    TransportError,
    open_connection,
)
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

__all__ = [
    "LoadSummary",
    "OperationStats",
    "check_loopback",
    "run_load",
    "server_cpu_s",
    "slow_seconds",
]

Json = dict[str, Any]

OPERATIONS = ("network", "register", "report", "assignment")
_PACED = ("report", "assignment")

_NODE_WAIT_S = 30.0
_PICKUP_PROBABILITY = 0.05
_NODE_OBSERVATION_PROBABILITY = 0.3

_RETRIED = (ReadError, RemoteProtocolError)
# uvicorn closes a keep-alive connection after 5 s idle (its timeout_keep_alive).  A request
# sent on a connection just as the server closes it fails with ReadError or RemoteProtocolError
# (about 1 in 7,500 requests did with httpx's default expiry, also 5 s: a client that lags
# under load sees a connection as idle for less time than the server does).  Dropping idle
# connections well before the server does leaves the server's close to connections the client
# no longer uses; reconnecting costs little on loopback.
_KEEPALIVE_EXPIRY_S = 2.0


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


def _descendants(pids: Sequence[int]) -> set[int]:
    """`pids` and every live process below them (a scan of ``/proc``)."""
    children: dict[int, list[int]] = {}
    for entry in os.scandir("/proc"):
        if not entry.name.isdigit():
            continue
        try:
            stat = Path(entry.path, "stat").read_text()
        except OSError:
            continue  # exited during the scan
        ppid = int(stat.rsplit(")", 1)[1].split()[1])
        children.setdefault(ppid, []).append(int(entry.name))
    out: set[int] = set()
    todo = list(pids)
    while todo:
        pid = todo.pop()
        if pid not in out:
            out.add(pid)
            todo.extend(children.get(pid, ()))
    return out


def server_cpu_s(pids: Sequence[int]) -> float:
    """CPU seconds (user + system) used so far by processes `pids` and all their descendants.

    For each process of the tree, ``utime + stime + cutime + cstime`` of ``/proc/PID/stat``:
    its own time and that of its children that have exited and been waited for, so that a
    worker that exits during a measurement still counts.

    Parameters
    ----------
    pids : sequence of int
        Process ids on this machine (``hailfleet serve`` and its ``--workers``).

    Returns
    -------
    float
        Seconds.

    Raises
    ------
    ValueError
        If a process of `pids` does not exist (or ``/proc`` cannot be read).
    """
    for pid in pids:
        if not Path(f"/proc/{pid}/stat").exists():
            raise ValueError(f"server_pid: no process {pid} on this machine")
    ticks = 0
    for pid in _descendants(pids):
        try:
            fields = Path(f"/proc/{pid}/stat").read_text().rsplit(")", 1)[1].split()
        except OSError:
            continue
        # After the command: state ppid ... utime (11) stime (12) cutime (13) cstime (14).
        ticks += sum(int(v) for v in fields[11:15])
    return ticks / os.sysconf("SC_CLK_TCK")


def _nan_to_none(value: Any) -> Any:
    if isinstance(value, float) and not math.isfinite(value):
        return None
    if isinstance(value, dict):
        return {k: _nan_to_none(v) for k, v in value.items()}
    if isinstance(value, list | tuple):
        return [_nan_to_none(v) for v in value]
    return value


def _cell(value: float | None, spec: str, width: int) -> str:
    if value is None or not math.isfinite(value):
        return f"{'-':>{width}}"
    return f"{value:>{width}{spec}}"


@dataclass(frozen=True)
class OperationStats:
    """Latency and rate of one kind of request (every response, successful or not).

    Attributes
    ----------
    count : int
        Responses received (and transport failures).
    errors : int
        Of these, how many failed (a status >= 400 or no response, after any retry).
    p50_ms, p99_ms, max_ms : float
        Median, 99th percentile and largest latency in milliseconds (NaN if `count` is 0); a
        retried request's latency is that of both attempts.
    retries : int
        Requests sent a second time after a transport read error.
    achieved_per_s : float or None
        For the paced operations (``report``, ``assignment``): responses per second of a
        shuttle's driving time, times the shuttles started (None for the others).
    offered_per_s : float or None
        What the shuttles would send if every answer were instant: ``vehicles * rate`` (None
        for the one-off operations).
    """

    count: int
    errors: int
    p50_ms: float
    p99_ms: float
    max_ms: float
    retries: int
    achieved_per_s: float | None
    offered_per_s: float | None


@dataclass(frozen=True)
class LoadSummary:
    """What a load test measured.

    Attributes
    ----------
    url : str
        The first target (where the network was read).
    urls : tuple of str
        Every target; shuttle ``i`` talks to ``urls[i % len(urls)]``.
    vehicles : int
        Shuttles started; `registered` of them registered.
    registered : int
        Shuttles whose registration succeeded.
    elapsed_s : float
        Wall time from the first request to the stop.
    connections : int
        The size of the client's connection pool (so the most requests in flight at once).
    requests : int
        Requests completed (with a response or a transport failure), each retry included in
        its request.
    in_flight : int
        Requests sent but still unanswered at the stop (abandoned, in no other figure).
    requests_per_s : float
        ``requests / elapsed_s``.
    operations : dict of str to OperationStats
        By operation: ``network``, ``register``, ``report``, ``assignment`` (all four).
    errors : dict of str to int
        Failures by HTTP status (``"503"``) or exception name (``"ReadTimeout"``).
    stopped_by : str
        ``"duration"``, ``"max_requests"``, or ``"error"`` (the network could not be read or
        no shuttle registered).
    rate_hz, fetch_rate_hz : float
        The pace of each shuttle: batches and assignment reads a second.
    driving_s : float
        Mean time a registered shuttle drove (from its registration to the stop); the
        achieved rates are per second of it.
    offered_per_s : float
        ``vehicles * (rate_hz + fetch_rate_hz)``.
    achieved_per_s : float
        Reports and assignment reads answered per second of driving, times `vehicles`.
    client_cpu_s : float
        CPU time of this process (``time.process_time``) over the run.
    start_lag_p99_ms : float
        99th percentile of how late a paced request started after the end of its wait (the
        tool's event-loop lag; NaN if none waited).
    server_pids : tuple of int
        The server processes measured (with their descendants); empty if none given.
    server_cpu_s : float or None
        Their CPU time over the run; None without `server_pids`, or if one exited during it.
    slow_seconds, timed_seconds : int
        Of the run's seconds in which paced requests (reports and assignment reads) began,
        how many had a p99 latency over 100 ms, and how many there were
        (:func:`slow_seconds`): a cold start, a stall or a run slow throughout.
    slowest_seconds : tuple of (int, float)
        The three seconds with the highest p99 of paced requests, ``(second, p99 ms)``,
        seconds counted from the first paced request.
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
    urls: tuple[str, ...]
    rate_hz: float
    fetch_rate_hz: float
    driving_s: float
    offered_per_s: float
    achieved_per_s: float
    client_cpu_s: float
    start_lag_p99_ms: float
    server_pids: tuple[int, ...] = ()
    server_cpu_s: float | None = None
    slow_seconds: int = 0
    timed_seconds: int = 0
    slowest_seconds: tuple[tuple[int, float], ...] = ()

    @property
    def error_count(self) -> int:
        """Failed requests of any kind."""
        return sum(self.errors.values())

    @property
    def retries(self) -> int:
        """Requests retried after a transport read error, over all operations."""
        return sum(op.retries for op in self.operations.values())

    def _per(self, cpu_s: float | None) -> tuple[float | None, float | None]:
        if cpu_s is None:
            return None, None
        cores = cpu_s / self.elapsed_s if self.elapsed_s > 0 else math.nan
        per_request = 1000.0 * cpu_s / self.requests if self.requests else math.nan
        return cores, per_request

    @property
    def client_cores(self) -> float:
        """The tool's CPU time over the wall time (1.0: one core, the most it can use)."""
        return cast(float, self._per(self.client_cpu_s)[0])

    @property
    def client_cpu_ms_per_request(self) -> float:
        """The tool's CPU milliseconds per completed request."""
        return cast(float, self._per(self.client_cpu_s)[1])

    @property
    def server_cores(self) -> float | None:
        """The server's CPU time over the wall time (None without `server_pids`)."""
        return self._per(self.server_cpu_s)[0]

    @property
    def server_cpu_ms_per_request(self) -> float | None:
        """The server's CPU milliseconds per completed request (None without `server_pids`)."""
        return self._per(self.server_cpu_s)[1]

    def to_dict(self) -> Json:
        """The figures as JSON-ready data (NaN as None), derived figures included.

        Returns
        -------
        dict
            Every attribute (`operations` as a dict of dicts), plus ``error_count``,
            ``retries``, ``client_cores``, ``client_cpu_ms_per_request``, ``server_cores`` and
            ``server_cpu_ms_per_request``.
        """
        out = asdict(self)
        out.update(
            error_count=self.error_count,
            retries=self.retries,
            client_cores=self.client_cores,
            client_cpu_ms_per_request=self.client_cpu_ms_per_request,
            server_cores=self.server_cores,
            server_cpu_ms_per_request=self.server_cpu_ms_per_request,
        )
        return cast(Json, _nan_to_none(out))

    def write_json(self, path: str | os.PathLike[str]) -> None:
        """Write :meth:`to_dict` to `path` as JSON."""
        Path(path).write_text(json.dumps(self.to_dict(), indent=1) + "\n")

    def format(self) -> str:
        """A human-readable table of the figures."""
        targets = ", ".join(self.urls)
        share = self.achieved_per_s / self.offered_per_s if self.offered_per_s else math.nan
        lines = [
            f"load: {self.registered}/{self.vehicles} vehicles registered, "
            f"{self.elapsed_s:.1f} s against {targets} (stopped by {self.stopped_by})",
            f"requests: {self.requests} ({self.requests_per_s:.1f}/s) on up to "
            f"{self.connections} connections, errors: {self.error_count}, "
            f"retried: {self.retries}, unanswered at the stop: {self.in_flight}",
            f"rate: achieved {self.achieved_per_s:.1f}/s of {self.offered_per_s:.1f}/s offered "
            f"({share:.0%}; {self.vehicles} x ({self.rate_hz:g} + {self.fetch_rate_hz:g})/s), "
            f"per second of driving ({self.driving_s:.1f} s a shuttle)",
            f"{'operation':<12}{'count':>8}{'errors':>8}{'retries':>8}{'p50 ms':>9}"
            f"{'p99 ms':>9}{'max ms':>9}{'achieved/s':>12}{'offered/s':>11}",
        ]
        for name, op in self.operations.items():
            lines.append(
                f"{name:<12}{op.count:>8}{op.errors:>8}{op.retries:>8}"
                f"{_cell(op.p50_ms, '.1f', 9)}{_cell(op.p99_ms, '.1f', 9)}"
                f"{_cell(op.max_ms, '.1f', 9)}"
                f"{_cell(op.achieved_per_s, '.1f', 12)}{_cell(op.offered_per_s, '.1f', 11)}"
            )
        if self.errors:
            lines.append(
                "errors by kind: " + ", ".join(f"{k}: {v}" for k, v in sorted(self.errors.items()))
            )
        if self.server_cpu_s is not None:
            pids = ", ".join(str(p) for p in self.server_pids)
            lines.append(
                f"server CPU (pids {pids} and children): {self.server_cpu_s:.2f} s, "
                f"{self.server_cores:.2f} cores, {self.server_cpu_ms_per_request:.2f} ms a request"
            )
        lines.append(
            f"load tool CPU: {self.client_cpu_s:.2f} s, {self.client_cores:.2f} cores, "
            f"{self.client_cpu_ms_per_request:.2f} ms a request; paced requests started "
            f"{_cell(self.start_lag_p99_ms, '.1f', 0)} ms late (p99)"
        )
        if self.timed_seconds:
            worst = ", ".join(f"{t} s: {ms:.0f} ms" for t, ms in self.slowest_seconds)
            lines.append(
                f"seconds with p99 of reports and reads over 100 ms: {self.slow_seconds} of "
                f"{self.timed_seconds}; the slowest: {worst}"
            )
        if self.client_cores > 0.8:
            lines.append("the load tool was near a full core: its figures may be bound by it")
        return "\n".join(lines)


class _Exhausted(Exception):
    """The request budget is spent."""


@dataclass
class _Recorder:
    max_requests: int
    issued: int = 0
    registered: int = 0
    seconds: dict[str, list[float]] = field(default_factory=lambda: {op: [] for op in OPERATIONS})
    # When each paced request (report, assignment read) began, and how long it took.
    paced: list[tuple[float, float]] = field(default_factory=list)
    op_errors: Counter[str] = field(default_factory=Counter)
    op_retries: Counter[str] = field(default_factory=Counter)
    errors: Counter[str] = field(default_factory=Counter)
    lag: list[float] = field(default_factory=list)
    driving_since: list[float] = field(default_factory=list)
    exhausted: asyncio.Event = field(default_factory=asyncio.Event)

    def take(self) -> None:
        if self.issued >= self.max_requests:
            self.exhausted.set()
            raise _Exhausted
        self.issued += 1

    def record(self, op: str, start: float) -> None:
        took = time.perf_counter() - start
        self.seconds[op].append(took)
        if op in _PACED:
            self.paced.append((start, took))

    def fail(self, op: str, error: str) -> None:
        self.op_errors[op] += 1
        self.errors[error] += 1

    def requests(self) -> int:
        return sum(len(v) for v in self.seconds.values())

    def operations(self, driving_s: float, offered: dict[str, float]) -> dict[str, OperationStats]:
        out = {}
        for op, values in self.seconds.items():
            ms = 1000.0 * np.asarray(values, dtype=float)
            achieved = None
            if op in offered:
                achieved = len(values) / driving_s if driving_s > 0 else 0.0
            out[op] = OperationStats(
                count=ms.size,
                errors=self.op_errors[op],
                p50_ms=float(np.percentile(ms, 50)) if ms.size else math.nan,
                p99_ms=float(np.percentile(ms, 99)) if ms.size else math.nan,
                max_ms=float(ms.max()) if ms.size else math.nan,
                retries=self.op_retries[op],
                achieved_per_s=achieved,
                offered_per_s=offered.get(op),
            )
        return out


class _Clients:
    """The tool's connections: `n` keep-alive slots, shuttle ``i`` on slot ``i % n``
    (:mod:`sim_client._http1`); and fresh connections for retries, each closed after its one
    request.

    A slot holds one connection and sends one request at a time on it (shuttles that share a
    slot queue for it).  A connection idle for ``_KEEPALIVE_EXPIRY_S`` is replaced before it
    is used, as is one to another server than the request's.
    """

    def __init__(self, n: int, *, timeout: float) -> None:
        self._timeout = timeout
        self._connections: list[Connection | None] = [None] * n
        self._authority: list[str] = [""] * n
        self._used = [0.0] * n
        self._locks = [asyncio.Lock() for _ in range(n)]

    async def request(
        self, slot: int, method: str, target: Target, headers: bytes, body: bytes | None
    ) -> Response:
        """One request on the connection of `slot` (opened if it has none it can use)."""
        async with self._locks[slot]:
            loop = asyncio.get_running_loop()
            conn = self._connections[slot]
            if (
                conn is None
                or not conn.reusable
                or self._authority[slot] != target.authority
                or loop.time() - self._used[slot] > _KEEPALIVE_EXPIRY_S
            ):
                if conn is not None:
                    conn.close()
                self._connections[slot] = None
                conn = await open_connection(target, timeout=self._timeout)
                self._connections[slot], self._authority[slot] = conn, target.authority
            try:
                return await conn.request(
                    method, target, headers=headers, body=body, timeout=self._timeout
                )
            finally:
                self._used[slot] = loop.time()

    async def fresh(
        self, method: str, target: Target, headers: bytes, body: bytes | None
    ) -> Response:
        """One request on a new connection, closed afterwards."""
        conn = await open_connection(target, timeout=self._timeout)
        try:
            return await conn.request(
                method, target, headers=headers, body=body, timeout=self._timeout
            )
        finally:
            conn.close()

    def close(self) -> None:
        """Close every connection."""
        for conn in self._connections:
            if conn is not None:
                conn.close()
        self._connections = [None] * len(self._connections)


def _bearer(token: str) -> bytes:
    """The header line that carries `token`."""
    return f"Authorization: Bearer {token}\r\n".encode()


async def _call(
    clients: _Clients,
    rec: _Recorder,
    op: str,
    method: str,
    target: Target,
    *,
    headers: bytes,
    slot: int,
    body: Json | None = None,
    parse: bool = True,
) -> Any:
    """One request on the connection of `slot`, timed; its JSON (True if not `parse`) on
    success, None otherwise."""
    rec.take()
    payload = None if body is None else json.dumps(body).encode()
    start = time.perf_counter()
    try:
        try:
            response = await clients.request(slot, method, target, headers, payload)
        except _RETRIED:
            # A registration sent twice may register an extra vehicle, which no shuttle uses.
            rec.op_retries[op] += 1
            response = await clients.fresh(method, target, headers, payload)
    except TransportError as exc:
        rec.record(op, start)
        rec.fail(op, type(exc).__name__)
        return None
    rec.record(op, start)
    if response.status_code >= 400:
        rec.fail(op, str(response.status_code))
        return None
    return response.json() if parse else True


def _poisson(r: random.Random, lam: float) -> int:
    """A Poisson(`lam`) draw: Knuth's product of uniforms, in steps of mean <= 30 (additivity).

    A few microseconds for the small means of the sensors, against some for a numpy scalar
    draw.
    """
    k = 0
    while lam > 0.0:
        step = min(lam, 30.0)
        lam -= step
        limit = math.exp(-step)
        p = r.random()
        while p > limit:
            k += 1
            p *= r.random()
    return k


@dataclass(frozen=True)
class _World:
    """The served network as the shuttles drive it, and the pedestrian rates they count.

    The network's arrays are copied into Python lists once, so a shuttle's step is plain
    Python (numpy's per-call overhead exceeds the work on a scalar).
    """

    network: Network
    link_rate: list[float]
    node_rate: list[float]
    out_links: list[list[int]]
    link_time: list[float]
    link_window: list[float]
    link_origin: list[int]
    link_destination: list[int]
    link_ids: tuple[str, ...]
    node_ids: tuple[str, ...]
    link_index: dict[str, int]

    @classmethod
    def from_network(cls, data: Json, rng: np.random.Generator) -> _World:
        """The network of a ``NetworkPublic`` body, and rates drawn from `rng`."""
        net = Network.from_dict(data)
        link_time = [float(t) for t in net.link_time]
        return cls(
            network=net,
            link_rate=rng.gamma(1.0, 1.0 / 60.0, net.n_links).tolist(),
            node_rate=rng.gamma(1.0, 1.0 / 60.0, net.n_nodes).tolist(),
            out_links=[net.out_links(n).tolist() for n in range(net.n_nodes)],
            link_time=link_time,
            link_window=[round(t, 3) for t in link_time],
            link_origin=net.link_origin.tolist(),
            link_destination=net.link_destination.tolist(),
            link_ids=net.link_ids,
            node_ids=net.node_ids,
            link_index={lid: i for i, lid in enumerate(net.link_ids)},
        )


@dataclass
class _Shuttle:
    """One simulated vehicle's state between its batches (`node` is a node index)."""

    world: _World
    rng: random.Random
    node: int
    clock: float
    seq: int = 0
    serving_links: int = 0
    planned: list[int] = field(default_factory=list)

    def follow(self, order: Json | None) -> None:
        """Drive the route of `order` next if it starts where the shuttle is."""
        if not order or order.get("kind") != "route" or not order.get("route"):
            return
        index = self.world.link_index
        route = [index[link_id] for link_id in order["route"] if link_id in index]
        if route and self.world.link_origin[route[0]] == self.node:
            self.planned = route

    def next_batch(self) -> Batch:
        """Drive one link (and sometimes wait at its end); the batch that reports it."""
        w, r = self.world, self.rng
        self.seq += 1
        link = self.planned.pop(0) if self.planned else r.choice(w.out_links[self.node])
        window = w.link_time[link]
        self.clock = round(self.clock + window, 3)
        self.node = w.link_destination[link]
        node_id = w.node_ids[self.node]
        seen_on_link = _poisson(r, w.link_rate[link] * window)
        counts = [link_count(w.link_ids[link], seen_on_link, w.link_window[link], self.clock)]
        dropoffs: list[Dropoff] = []
        pickups: list[Pickup] = []
        observations: list[NodeObservation] = []
        if self.serving_links > 0:
            self.serving_links -= 1
            if self.serving_links == 0:
                dropoffs.append(dropoff(node_id, self.clock))
        elif r.random() < _PICKUP_PROBABILITY:
            self.serving_links = r.randint(1, 4)
            self.planned = []
            pickups.append(pickup(node_id, self.clock))
        elif r.random() < _NODE_OBSERVATION_PROBABILITY:
            self.clock = round(self.clock + _NODE_WAIT_S, 3)
            seen = _poisson(r, w.node_rate[self.node] * _NODE_WAIT_S)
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
    base: str,
    slot: int,
    clients: _Clients,
    rec: _Recorder,
    world: _World,
    r: random.Random,
    *,
    admin: bytes,
    rate_hz: float,
    fetch_rate_hz: float,
) -> bool:
    """One shuttle until cancelled or out of budget; whether it registered."""
    try:
        created = await _call(
            clients,
            rec,
            "register",
            "POST",
            Target.of(f"{base}/v1/vehicles"),
            headers=admin,
            slot=slot,
            body={"name": f"load-{index}"},
        )
        if created is None:
            return False
        rec.registered += 1
        rec.driving_since.append(time.perf_counter())
        vid = created["id"]
        auth = _bearer(created["token"])
        report_url = Target.of(f"{base}/v1/vehicles/{vid}/observations")
        assignment_url = Target.of(f"{base}/v1/vehicles/{vid}/assignment")
        shuttle = _Shuttle(
            world, r, node=r.randrange(len(world.node_ids)), clock=r.uniform(0.0, 60.0)
        )
        loop = asyncio.get_running_loop()
        next_report = loop.time() + r.expovariate(rate_hz)
        next_fetch = loop.time() + r.expovariate(fetch_rate_hz)
        while True:
            due = min(next_report, next_fetch)
            delay = due - loop.time()
            if delay > 0:
                await asyncio.sleep(delay)
                rec.lag.append(loop.time() - due)
            if next_report <= next_fetch:
                await _call(
                    clients,
                    rec,
                    "report",
                    "POST",
                    report_url,
                    headers=auth,
                    slot=slot,
                    body=cast(Json, shuttle.next_batch()),
                    parse=False,
                )
                next_report = max(next_report, loop.time()) + r.expovariate(rate_hz)
            else:
                order = await _call(
                    clients, rec, "assignment", "GET", assignment_url, headers=auth, slot=slot
                )
                shuttle.follow(order)
                next_fetch = max(next_fetch, loop.time()) + r.expovariate(fetch_rate_hz)
    except _Exhausted:
        return True


async def _wait_for_stop(tasks: list[asyncio.Task[bool]], rec: _Recorder, deadline: float) -> str:
    """Wait for the deadline, the end of the budget or the end of every shuttle; which."""
    exhausted = asyncio.create_task(rec.exhausted.wait())
    pending: set[asyncio.Task[Any]] = {exhausted, *tasks}
    try:
        while len(pending) > 1:
            remaining = deadline - time.perf_counter()
            if remaining <= 0:
                return "duration"
            done, pending = await asyncio.wait(
                pending, timeout=remaining, return_when=asyncio.FIRST_COMPLETED
            )
            if exhausted in done:
                return "max_requests"
            for task in done:
                task.result()  # a shuttle that failed with a bug fails the run
        return "error"  # every shuttle ended: none could register
    finally:
        exhausted.cancel()
        await asyncio.gather(exhausted, return_exceptions=True)


async def _cancel(tasks: list[asyncio.Task[bool]]) -> None:
    for task in tasks:
        task.cancel()
    await asyncio.gather(*tasks, return_exceptions=True)


async def _load(
    urls: tuple[str, ...],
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
    server_pids: tuple[int, ...],
) -> LoadSummary:
    rec = _Recorder(max_requests)
    admin = _bearer(admin_token)
    server0 = server_cpu_s(server_pids) if server_pids else None
    cpu0 = time.process_time()
    started = time.perf_counter()
    deadline = started + duration_s
    tasks: list[asyncio.Task[bool]] = []
    clients = _Clients(connections, timeout=timeout)
    try:
        try:
            net = await asyncio.wait_for(
                _call(
                    clients,
                    rec,
                    "network",
                    "GET",
                    Target.of(f"{urls[0]}/v1/network"),
                    headers=admin,
                    slot=vehicles % connections,
                ),
                duration_s,
            )
        except (_Exhausted, TimeoutError):
            net = None
        if net is None:
            stopped_by = "error"
        else:
            world = _World.from_network(net, rng)
            # A full collection would walk the start-up heap (numpy, scipy, the engine:
            # some 100,000 objects), stalling every shuttle for up to 0.2 s.
            gc.freeze()
            tasks = [
                asyncio.create_task(
                    _drive(
                        i,
                        urls[i % len(urls)],
                        i % connections,
                        clients,
                        rec,
                        world,
                        random.Random(int(child.integers(2**63))),
                        admin=admin,
                        rate_hz=rate_hz,
                        fetch_rate_hz=fetch_rate_hz,
                    )
                )
                for i, child in enumerate(rng.spawn(vehicles))
            ]
            stopped_by = await _wait_for_stop(tasks, rec, deadline)
        stopped = time.perf_counter()
        cpu1 = time.process_time()
        try:
            server1 = server_cpu_s(server_pids) if server_pids else None
        except ValueError:  # a server exited during the run: its time is unknown
            server1 = None
    finally:
        await _cancel(tasks)
        clients.close()
        gc.unfreeze()
    elapsed = stopped - started
    requests = rec.requests()
    driving = [stopped - t for t in rec.driving_since]
    driving_s = float(np.mean(driving)) if driving else 0.0
    offered = {"report": vehicles * rate_hz, "assignment": vehicles * fetch_rate_hz}
    operations = rec.operations(driving_s, offered)
    paced = sum(operations[op].count for op in _PACED)
    lag_ms = 1000.0 * np.asarray(rec.lag, dtype=float)
    slow, timed, slowest = slow_seconds(rec.paced)
    return LoadSummary(
        url=urls[0],
        vehicles=vehicles,
        registered=rec.registered,
        elapsed_s=elapsed,
        connections=connections,
        requests=requests,
        in_flight=rec.issued - requests,
        requests_per_s=requests / elapsed if elapsed > 0 else 0.0,
        operations=operations,
        errors=dict(rec.errors),
        stopped_by=stopped_by,
        urls=urls,
        rate_hz=rate_hz,
        fetch_rate_hz=fetch_rate_hz,
        driving_s=driving_s,
        offered_per_s=sum(offered.values()),
        achieved_per_s=paced / driving_s if driving_s > 0 else 0.0,
        client_cpu_s=cpu1 - cpu0,
        start_lag_p99_ms=float(np.percentile(lag_ms, 99)) if lag_ms.size else math.nan,
        server_pids=server_pids,
        server_cpu_s=None if server0 is None or server1 is None else server1 - server0,
        slow_seconds=slow,
        timed_seconds=timed,
        slowest_seconds=slowest,
    )


def slow_seconds(
    timed: Sequence[tuple[float, float]], *, over_ms: float = 100.0, worst: int = 3
) -> tuple[int, int, tuple[tuple[int, float], ...]]:
    """Requests by the second they began in: how many seconds had a p99 over `over_ms`.

    Parameters
    ----------
    timed : sequence of (float, float)
        Each request's start and latency, in seconds (starts on any one clock).
    over_ms : float, default 100.0
        The p99 a second must exceed to count as slow, in milliseconds.
    worst : int, default 3
        How many of the slowest seconds to return.

    Returns
    -------
    slow, seconds : int
        Seconds whose p99 exceeded `over_ms`; seconds in which any request began.
    slowest : tuple of (int, float)
        The `worst` seconds with the highest p99, as ``(second, p99 ms)`` from the first
        request's second, highest first.

    Examples
    --------
    >>> slow_seconds([(10.0, 0.01), (10.5, 0.02), (11.2, 0.3), (13.9, 0.05)])
    (1, 3, ((1, 300.0), (3, 50.0), (0, 19.9)))
    """
    if not timed:
        return 0, 0, ()
    table = np.asarray(timed, dtype=float)
    second = np.floor(table[:, 0] - table[:, 0].min()).astype(np.intp)
    p99 = {
        int(t): float(np.percentile(1000.0 * table[second == t, 1], 99)) for t in np.unique(second)
    }
    ranked = sorted(p99.items(), key=lambda item: (-item[1], item[0]))
    slow = sum(1 for ms in p99.values() if ms > over_ms)
    return slow, len(p99), tuple((t, round(ms, 1)) for t, ms in ranked[:worst])


def run_load(
    url: str | Sequence[str],
    *,
    vehicles: int,
    duration_s: float,
    admin_token: str,
    rng: np.random.Generator,
    rate_hz: float = 1.0,
    fetch_rate_hz: float = 0.5,
    max_requests: int = 1_000_000,
    timeout: float = 30.0,
    connections: int | None = None,
    server_pids: Sequence[int] = (),
) -> LoadSummary:
    """Run a load test of `vehicles` shuttles against the service at `url`.

    Parameters
    ----------
    url : str or sequence of str
        The service, on loopback hosts only; several URLs (replicas on one database) share the
        shuttles, shuttle ``i`` talking to ``url[i % len(url)]``.
    vehicles : int
        Shuttles to run at once (each registers a new vehicle).
    duration_s : float
        Wall time to run for, in seconds.
    admin_token : str
        The service's admin token (to read the network and register the shuttles).
    rng : numpy.random.Generator
        The randomness of the pedestrian rates, the routes, the counts and the paces.
    rate_hz : float, default 1.0
        Batches a second per shuttle, on average.
    fetch_rate_hz : float, default 0.5
        Assignment reads a second per shuttle, on average.
    max_requests : int, default 1_000_000
        Stop after this many requests in all.
    timeout : float, default 30.0
        Seconds for each request.
    connections : int, optional
        Cap the client's keep-alive connections, and so the requests in flight at once:
        shuttle ``i`` uses connection ``i % connections``, queueing behind the other shuttles
        on it (the wait counts in the latency).  Default: one per shuttle, as if each were on
        its own, and one to read the network.
    server_pids : sequence of int, default ()
        Process ids of the servers (on this machine): their CPU time, and their descendants',
        is measured over the run.

    Returns
    -------
    LoadSummary
        Request rates, latency per operation, errors, retries and CPU time.

    Raises
    ------
    ValueError
        If a URL is not on a loopback host, a server process does not exist, or an argument
        is out of range (named).
    """
    urls = (url,) if isinstance(url, str) else tuple(url)
    if not urls:
        raise ValueError("url: at least one is required")
    urls = tuple(check_loopback(u) for u in urls)
    vehicles = integer(vehicles, "vehicles", low=1)
    max_requests = integer(max_requests, "max_requests", low=1)
    duration_s = positive_float(duration_s, "duration_s")
    rate_hz = positive_float(rate_hz, "rate_hz")
    fetch_rate_hz = positive_float(fetch_rate_hz, "fetch_rate_hz")
    timeout = positive_float(timeout, "timeout")
    connections = (
        vehicles + 1 if connections is None else integer(connections, "connections", low=1)
    )
    pids = tuple(integer(p, "server_pid", low=1) for p in server_pids)
    if pids:
        server_cpu_s(pids)  # every process exists
    if not isinstance(admin_token, str) or not admin_token:
        raise ValueError("admin_token must be a non-empty string")
    if not isinstance(rng, np.random.Generator):
        raise ValueError(f"rng must be a numpy.random.Generator, got {type(rng).__name__}")
    return asyncio.run(
        _load(
            urls,
            vehicles=vehicles,
            duration_s=duration_s,
            admin_token=admin_token,
            rng=rng,
            rate_hz=rate_hz,
            fetch_rate_hz=fetch_rate_hz,
            max_requests=max_requests,
            timeout=timeout,
            connections=connections,
            server_pids=pids,
        )
    )
