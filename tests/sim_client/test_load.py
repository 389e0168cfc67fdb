"""The load test against a real ``hailfleet serve`` process on loopback.

Faults are injected by :class:`FaultyProxy`, a proxy in front of the real server that relays
request by request and fails the ones its rules name: a reset (ReadError), a close before or
after the server answered (RemoteProtocolError), a 503 of its own, or a delay.
"""

from __future__ import annotations

import asyncio
import json
import math
import os
import random
import signal
import socket
import struct
import subprocess
import sys
import threading
import time
from collections.abc import Iterator
from dataclasses import dataclass
from pathlib import Path
from types import TracebackType

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from app.observations.schemas import BatchCreate
from app.scenarios import paper_campus_network_data
from sim_client import cli
from sim_client.load import (
    OPERATIONS,
    _poisson,
    _Shuttle,
    _World,
    check_loopback,
    run_load,
    server_cpu_s,
    slow_seconds,
)
from tests.conftest import ADMIN
from tests.e2e.server import Server, free_port, logged_batches

pytestmark = pytest.mark.timeout(120)


@dataclass
class Rule:
    """Fail the next `times` requests whose request line contains `match`, by `action`:
    ``"reset"`` (RST), ``"close"`` (FIN, the request not relayed), ``"drop_response"`` (relayed,
    then FIN instead of the answer) or ``"503"``; after `delay` seconds."""

    match: str
    action: str
    times: int = 1
    delay: float = 0.0


class FaultyProxy:
    """A loopback proxy to `upstream_port`, on a thread of its own, failing what `rules` name.

    ``connections`` holds the request lines of each client connection, in order of arrival;
    ``fired`` the (request line, connection index) of each failed request.
    """

    def __init__(self, upstream_port: int, rules: list[Rule]) -> None:
        self.upstream_port = upstream_port
        self.rules = rules
        self.connections: list[list[str]] = []
        self.fired: list[tuple[str, int]] = []
        self._loop = asyncio.new_event_loop()
        self._thread = threading.Thread(target=self._loop.run_forever, daemon=True)
        self._server: asyncio.Server | None = None

    @property
    def url(self) -> str:
        assert self._server is not None
        return f"http://127.0.0.1:{self._server.sockets[0].getsockname()[1]}"

    def __enter__(self) -> FaultyProxy:
        self._thread.start()
        start = asyncio.start_server(self._handle, "127.0.0.1", 0)
        self._server = asyncio.run_coroutine_threadsafe(start, self._loop).result(5.0)
        return self

    def __exit__(
        self,
        _type: type[BaseException] | None,
        _value: BaseException | None,
        _tb: TracebackType | None,
    ) -> None:
        async def stop() -> None:
            assert self._server is not None
            self._server.close()
            for task in asyncio.all_tasks() - {asyncio.current_task()}:
                task.cancel()

        asyncio.run_coroutine_threadsafe(stop(), self._loop).result(5.0)
        self._loop.call_soon_threadsafe(self._loop.stop)
        self._thread.join(5.0)

    def _rule(self, line: str) -> Rule | None:
        for rule in self.rules:
            if rule.times > 0 and rule.match in line:
                rule.times -= 1
                return rule
        return None

    async def _handle(self, reader: asyncio.StreamReader, writer: asyncio.StreamWriter) -> None:
        index = len(self.connections)
        lines: list[str] = []
        self.connections.append(lines)
        up_reader, up_writer = await asyncio.open_connection("127.0.0.1", self.upstream_port)
        drop = asyncio.Event()
        pump = asyncio.create_task(self._pump(up_reader, writer, drop))
        try:
            while True:
                try:
                    head = await reader.readuntil(b"\r\n\r\n")
                except (asyncio.IncompleteReadError, ConnectionError):
                    return
                length = 0
                for header in head.split(b"\r\n")[1:]:
                    name, _, value = header.partition(b":")
                    if name.strip().lower() == b"content-length":
                        length = int(value)
                body = await reader.readexactly(length) if length else b""
                line = head.split(b"\r\n", 1)[0].decode()
                lines.append(line)
                rule = self._rule(line)
                if rule is not None:
                    self.fired.append((line, index))
                    await asyncio.sleep(rule.delay)
                    if rule.action == "reset":
                        sock = writer.get_extra_info("socket")
                        sock.setsockopt(
                            socket.SOL_SOCKET, socket.SO_LINGER, struct.pack("ii", 1, 0)
                        )
                        writer.transport.abort()
                        return
                    if rule.action == "close":
                        return
                    if rule.action == "503":
                        writer.write(
                            b"HTTP/1.1 503 Service Unavailable\r\ncontent-length: 0\r\n\r\n"
                        )
                        continue
                    assert rule.action == "drop_response", rule
                    drop.set()
                up_writer.write(head + body)
        finally:
            pump.cancel()
            writer.close()
            up_writer.close()

    @staticmethod
    async def _pump(
        up_reader: asyncio.StreamReader, writer: asyncio.StreamWriter, drop: asyncio.Event
    ) -> None:
        while data := await up_reader.read(65536):
            if drop.is_set():  # the server answered: the client gets a closed connection
                writer.close()
                return
            writer.write(data)
            await writer.drain()


@pytest.fixture(scope="module")
def server(tmp_path_factory: pytest.TempPathFactory) -> Iterator[Server]:
    db = tmp_path_factory.mktemp("load") / "hailfleet.db"
    with Server(f"sqlite:///{db}", admin_token=ADMIN) as srv:
        yield srv


def test_twenty_vehicles_for_three_seconds(server: Server) -> None:
    before = len(logged_batches(server.database_url))
    summary = run_load(
        server.url,
        vehicles=20,
        duration_s=3.0,
        admin_token=ADMIN,
        rng=np.random.default_rng(4),
    )
    assert summary.errors == {}, summary.format()
    assert summary.stopped_by == "duration"
    assert summary.registered == 20
    ops = summary.operations
    assert ops["register"].count == 20
    assert ops["report"].count > 0
    assert ops["assignment"].count > 0
    assert summary.requests == sum(op.count for op in ops.values())
    assert summary.connections == 21
    assert 0 <= summary.in_flight <= 20
    assert summary.requests_per_s > 0
    assert 0 < ops["report"].p50_ms <= ops["report"].p99_ms
    assert 1 <= summary.timed_seconds <= 4 and 0 <= summary.slow_seconds <= summary.timed_seconds
    assert 1 <= len(summary.slowest_seconds) <= 3
    assert "seconds with p99 of reports and reads over 100 ms" in summary.format()
    # Every acknowledged report is in the service's event log once; at most one a vehicle was
    # in flight at the stop (committed perhaps, never acknowledged).
    logged = logged_batches(server.database_url)
    assert ops["report"].count <= len(logged) - before <= ops["report"].count + 20
    assert all(rows == 1 for rows, _body in logged.values())


def test_the_request_budget_stops_the_run(server: Server) -> None:
    summary = run_load(
        server.url,
        vehicles=4,
        duration_s=60.0,
        admin_token=ADMIN,
        rng=np.random.default_rng(5),
        rate_hz=20.0,
        fetch_rate_hz=20.0,
        max_requests=40,
        connections=2,
    )
    assert summary.stopped_by == "max_requests"
    assert summary.errors == {}
    assert summary.connections == 2
    # Each shuttle waits for its answer before its next request, so at most one request per
    # shuttle is unanswered at the stop (issued ones may still wait for one of the 2 connections).
    assert summary.in_flight <= 4
    assert summary.requests + summary.in_flight == 40


def test_the_command_prints_the_figures(
    server: Server, capsys: pytest.CaptureFixture[str], monkeypatch: pytest.MonkeyPatch
) -> None:
    monkeypatch.setenv("HAILFLEET_ADMIN_TOKEN", ADMIN)
    argv = ["load", "--url", server.url, "--vehicles", "3", "--duration", "20"]
    assert cli.main([*argv, "--rate", "10", "--max-requests", "25"]) == 0
    out = capsys.readouterr().out
    assert "3/3 vehicles registered" in out
    assert "stopped by max_requests" in out
    for op in ("register", "report", "p50 ms", "p99 ms"):
        assert op in out


def test_errors_are_counted_by_status(server: Server) -> None:
    summary = run_load(
        server.url,
        vehicles=2,
        duration_s=10.0,
        admin_token="not-the-admin-token",
        rng=np.random.default_rng(6),
    )
    assert summary.errors == {"401": 1}  # reading the network, before any registration
    assert summary.registered == 0
    assert summary.stopped_by == "error"
    # No registration: NaN latencies, which the JSON form spells null.
    data = json.loads(json.dumps(summary.to_dict(), allow_nan=False))
    assert data["operations"]["register"] == {
        "count": 0,
        "errors": 0,
        "p50_ms": None,
        "p99_ms": None,
        "max_ms": None,
        "retries": 0,
        "achieved_per_s": None,
        "offered_per_s": None,
    }
    assert data["operations"]["network"]["errors"] == 1


@pytest.mark.parametrize(
    "url",
    ["http://10.0.0.1:8000", "http://example.com", "http://localhost.example.com", "ftp://::1"],
)
def test_non_loopback_urls_are_refused(url: str, capsys: pytest.CaptureFixture[str]) -> None:
    assert cli.main(["load", "--url", url, "--admin-token", "t", "--duration", "1"]) == 2
    assert "url:" in capsys.readouterr().err


@pytest.mark.parametrize(
    "url", ["http://127.0.0.1:8000/", "http://127.3.4.5", "http://localhost:1", "http://[::1]:8080"]
)
def test_loopback_urls_are_accepted(url: str) -> None:
    assert check_loopback(url) == url.rstrip("/")


def test_a_missing_admin_token_is_refused(
    capsys: pytest.CaptureFixture[str], monkeypatch: pytest.MonkeyPatch
) -> None:
    monkeypatch.delenv("HAILFLEET_ADMIN_TOKEN", raising=False)
    assert cli.main(["load", "--url", "http://127.0.0.1:1"]) == 2
    assert "admin-token" in capsys.readouterr().err


@pytest.mark.parametrize(
    ("name", "value"),
    [
        ("vehicles", 0),
        ("duration_s", -1.0),
        ("rate_hz", float("nan")),
        ("max_requests", 1.5),
        ("connections", 0),
    ],
)
def test_arguments_are_validated(name: str, value: object) -> None:
    kwargs: dict[str, object] = {
        "vehicles": 1,
        "duration_s": 1.0,
        "admin_token": "t",
        "rng": np.random.default_rng(0),
        name: value,
    }
    with pytest.raises(ValueError, match=name):
        run_load("http://127.0.0.1:1", **kwargs)  # type: ignore[arg-type]


def test_the_shuttles_drive_the_served_network() -> None:
    """Offline: batches a server accepts, links that continue where the shuttle is."""
    world = _World.from_network(paper_campus_network_data(), np.random.default_rng(1))
    net = world.network
    shuttle = _Shuttle(world, random.Random(2), node=0, clock=0.0)
    kinds: set[str] = set()
    for seq in range(1, 301):
        before, clock = shuttle.node, shuttle.clock
        body = shuttle.next_batch()
        BatchCreate.model_validate(body)
        assert body["seq"] == seq
        (count,) = body["link_counts"]
        link = net.link_index(count["link"])
        assert int(net.link_origin[link]) == before
        assert count["window_s"] == round(float(net.link_time[link]), 3)
        assert count["time"] == round(clock + float(net.link_time[link]), 3)
        assert body["status"]["node"] == net.node_ids[shuttle.node]
        assert body["event_time"] == body["status"]["time"] == shuttle.clock
        kinds.update(k for k in ("node_observations", "pickups", "dropoffs") if body[k])
    assert kinds == {"node_observations", "pickups", "dropoffs"}
    # An order's route is followed only if it starts where the shuttle is.
    here = net.out_links(shuttle.node)[0]
    elsewhere = next(i for i in range(net.n_links) if net.link_origin[i] != shuttle.node)
    shuttle.follow({"kind": "route", "route": [net.link_ids[elsewhere]]})
    assert shuttle.planned == []
    shuttle.follow({"kind": "route", "route": [net.link_ids[here], "not-a-link"]})
    assert shuttle.planned == [here]
    assert shuttle.next_batch()["link_counts"][0]["link"] == net.link_ids[here]


def test_a_read_error_is_retried_once_on_a_fresh_connection(server: Server) -> None:
    """A reset assignment read and a report whose answer was lost both succeed when retried.

    The report had been stored: its retry, with the same seq and body, is acknowledged again
    and logged once.
    """
    rules = [
        Rule("/assignment", "reset", delay=0.3),
        Rule("/observations", "drop_response"),
    ]
    with FaultyProxy(server.port, rules) as proxy:
        summary = run_load(
            proxy.url,
            vehicles=5,
            duration_s=3.0,
            admin_token=ADMIN,
            rng=np.random.default_rng(7),
            rate_hz=4.0,
            fetch_rate_hz=4.0,
        )
    assert summary.errors == {}, summary.format()
    ops = summary.operations
    assert (ops["assignment"].retries, ops["report"].retries, summary.retries) == (1, 1, 2)
    assert ops["register"].retries == ops["network"].retries == 0
    # Each retry went out on a new connection, which carried only it.
    assert len(proxy.fired) == 2
    for line, index in proxy.fired:
        assert [line] in proxy.connections[index + 1 :], (line, proxy.connections)
    # The retried read's latency is that of both attempts, the failed one included.
    assert ops["assignment"].max_ms >= 300.0 > ops["assignment"].p50_ms
    out = summary.format()
    assert "retried: 2" in out
    assert summary.to_dict()["retries"] == 2
    assert summary.to_dict()["operations"]["report"]["retries"] == 1
    logged = logged_batches(server.database_url)
    assert all(rows == 1 for rows, _body in logged.values())


def test_errors_are_counted_by_kind(server: Server) -> None:
    """A 503, a read error that recurs on the retry, and a replica that is down."""
    rules = [
        Rule("/observations", "503"),
        Rule("/assignment", "reset", times=2),
    ]
    with FaultyProxy(server.port, rules) as proxy:
        summary = run_load(
            [proxy.url, f"http://127.0.0.1:{free_port()}"],  # shuttle 1: nothing listens
            vehicles=2,
            duration_s=20.0,
            admin_token=ADMIN,
            rng=np.random.default_rng(8),
            rate_hz=10.0,
            fetch_rate_hz=10.0,
            max_requests=30,
        )
    assert summary.errors == {"503": 1, "ReadError": 1, "ConnectError": 1}, summary.format()
    assert summary.error_count == 3
    assert summary.registered == 1
    ops = summary.operations
    assert (ops["register"].errors, ops["report"].errors, ops["assignment"].errors) == (1, 1, 1)
    assert (ops["assignment"].retries, summary.retries) == (1, 1)
    assert "errors by kind: 503: 1, ConnectError: 1, ReadError: 1" in summary.format()
    assert len(summary.urls) == 2
    for op in OPERATIONS:
        stats = ops[op]
        assert stats.count > 0
        assert 0 < stats.p50_ms <= stats.p99_ms <= stats.max_ms, (op, stats)


def test_cpu_figures_and_json(
    server: Server,
    tmp_path: Path,
    capsys: pytest.CaptureFixture[str],
    monkeypatch: pytest.MonkeyPatch,
) -> None:
    assert server.process is not None
    pid = server.process.pid
    monkeypatch.setenv("HAILFLEET_ADMIN_TOKEN", ADMIN)
    out_path = tmp_path / "load.json"
    argv = ["load", "--url", server.url, "--vehicles", "3", "--duration", "20", "--rate", "10"]
    argv += ["--fetch-rate", "10", "--max-requests", "80", "--server-pid", str(pid)]
    assert cli.main([*argv, "--json", str(out_path)]) == 0
    out = capsys.readouterr().out
    assert f"server CPU (pids {pid} and children):" in out
    assert "load tool CPU:" in out
    data = json.loads(out_path.read_text())
    assert data["server_pids"] == [pid]
    assert data["stopped_by"] == "max_requests"
    # The server spends well over a millisecond a request: over 80 ms, 8 clock ticks.
    assert data["server_cpu_s"] > 0
    assert math.isclose(data["server_cores"], data["server_cpu_s"] / data["elapsed_s"])
    assert math.isclose(
        data["server_cpu_ms_per_request"], 1000 * data["server_cpu_s"] / data["requests"]
    )
    assert data["client_cpu_s"] > 0
    assert data["client_cores"] == pytest.approx(data["client_cpu_s"] / data["elapsed_s"])
    assert set(data["operations"]) == set(OPERATIONS)
    report = data["operations"]["report"]
    assert report["offered_per_s"] == 30.0
    assert report["p50_ms"] <= report["p99_ms"] <= report["max_ms"]
    assert data["offered_per_s"] == 60.0
    assert data["error_count"] == 0


def test_a_server_pid_must_exist() -> None:
    missing = int(Path("/proc/sys/kernel/pid_max").read_text()) + 1
    with pytest.raises(ValueError, match="server_pid"):
        run_load(
            "http://127.0.0.1:1",
            vehicles=1,
            duration_s=1.0,
            admin_token="t",
            rng=np.random.default_rng(0),
            server_pids=[missing],
        )


def test_server_cpu_counts_the_children() -> None:
    """A shell whose child burns 0.3 s of CPU: the shell's own time is nearly nil."""
    burn = "import time\nt = time.process_time()\nwhile time.process_time() - t < 0.3: pass\n"
    burn += "time.sleep(30)"
    shell = subprocess.Popen(
        ["sh", "-c", '"$0" -c "$1"; true', sys.executable, burn], start_new_session=True
    )
    try:
        deadline = time.monotonic() + 10.0
        while (cpu := server_cpu_s([shell.pid])) < 0.3 and time.monotonic() < deadline:
            time.sleep(0.05)
        assert cpu >= 0.3
    finally:
        os.killpg(shell.pid, signal.SIGKILL)
        shell.wait(5.0)


def test_poisson_draws_have_the_poisson_mean_and_variance() -> None:
    r = random.Random(3)
    for lam in (0.0, 0.4, 7.0, 75.0):
        draws = np.array([_poisson(r, lam) for _ in range(4000)])
        assert abs(draws.mean() - lam) <= 4 * math.sqrt(lam / 4000) + 1e-12, lam
        assert draws.var() == pytest.approx(lam, rel=0.15, abs=1e-12), lam


@settings(max_examples=200, deadline=None)
@given(
    st.lists(st.tuples(st.floats(0.0, 30.0), st.floats(0.0, 2.0)), min_size=0, max_size=60),
    st.floats(1.0, 500.0),
)
def test_slow_seconds_are_the_seconds_whose_p99_is_over_the_bound(
    timed: list[tuple[float, float]], over_ms: float
) -> None:
    """Against a reference that buckets the requests one by one."""
    slow, seconds, slowest = slow_seconds(timed, over_ms=over_ms)
    if not timed:
        assert (slow, seconds, slowest) == (0, 0, ())
        return
    first = min(start for start, _took in timed)
    buckets: dict[int, list[float]] = {}
    for start, took in timed:
        buckets.setdefault(math.floor(start - first), []).append(1000.0 * took)
    p99 = {t: float(np.percentile(v, 99)) for t, v in buckets.items()}
    assert seconds == len(buckets)
    assert slow == sum(ms > over_ms for ms in p99.values())
    assert len(slowest) == min(3, len(buckets))
    assert [ms for _t, ms in slowest] == sorted((round(v, 1) for v in p99.values()), reverse=True)[
        : len(slowest)
    ]
    assert all(round(p99[t], 1) == ms for t, ms in slowest)
