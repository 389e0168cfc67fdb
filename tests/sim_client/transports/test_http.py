"""HttpTransport against a real ``hailfleet serve`` process on loopback.

Transient failures are made by a small HTTP relay between the transport and the server that,
on cue, forwards a request and then drops the connection without the response (the batch
committed, the client never heard), or answers 503 itself.
"""

from __future__ import annotations

import socket
import threading
import time
from collections.abc import Iterator
from pathlib import Path
from typing import Any

import pytest

from sim_client.transports import HttpTransport, ServiceError
from tests.conftest import ADMIN
from tests.e2e.server import Server
from tests.sim_client.transports.conformance import mismatches

pytestmark = pytest.mark.timeout(120)

WAIT_S = 8.0


@pytest.fixture(scope="module")
def server(tmp_path_factory: pytest.TempPathFactory) -> Iterator[Server]:
    db = tmp_path_factory.mktemp("http-transport") / "hailfleet.db"
    with Server(f"sqlite:///{db}", admin_token=ADMIN) as srv:
        yield srv


@pytest.fixture
def transport(server: Server) -> Iterator[HttpTransport]:
    t = HttpTransport(server.url, admin_token=ADMIN, timeout=10.0)
    yield t
    t.close()


@pytest.fixture(scope="module")
def network(server: Server) -> dict[str, Any]:
    with HttpTransport(server.url, admin_token=ADMIN, websocket=False) as t:
        return t.network()


def _status(seq: int, node: str, t: float) -> dict[str, Any]:
    return {
        "seq": seq,
        "event_time": t,
        "status": {"node": node, "state": "free", "time": t},
    }


def _poll(transport: HttpTransport, done: Any) -> list[dict[str, Any]]:
    """Everything pushed until `done(received)` holds, for at most WAIT_S seconds."""
    received: list[dict[str, Any]] = []
    deadline = time.monotonic() + WAIT_S
    while time.monotonic() < deadline:
        received += transport.pushed()
        if done(received):
            break
        time.sleep(0.05)
    return received


def test_it_is_a_transport() -> None:
    assert mismatches(HttpTransport) == []


def test_network_plan_and_posteriors(transport: HttpTransport, network: dict[str, Any]) -> None:
    assert network["n_nodes"] == len(network["nodes"]) > 0
    assert network["n_links"] == len(network["links"]) > 0
    node_ids = {n["id"] for n in network["nodes"]}
    assert {lk["origin"] for lk in network["links"]} <= node_ids
    posteriors = transport.node_posteriors()
    assert [p["node"] for p in posteriors] == [n["id"] for n in network["nodes"]]
    plan = transport.plan()
    assert plan["horizon_end"] > plan["horizon_start"]
    assert set(plan["vehicles"]) <= node_ids


def test_register_report_and_assignment(transport: HttpTransport, network: dict[str, Any]) -> None:
    vid = transport.register("round-trip")
    link = network["links"][0]
    before = {p["node"]: p for p in transport.node_posteriors()}[link["destination"]]
    batch = {
        **_status(1, link["destination"], 40.0),
        "link_counts": [{"link": link["id"], "pedestrians": 4, "window_s": 20.0, "time": 39.0}],
        "node_observations": [
            {"node": link["destination"], "non_customers": 3, "window_s": 30.0, "time": 40.0}
        ],
    }
    ack = transport.report(vid, batch)
    assert ack == {"seq": 1, "duplicate": False, "observations": 3, "clock": ack["clock"]}
    assert ack["clock"] >= 40.0
    after = {p["node"]: p for p in transport.node_posteriors()}[link["destination"]]
    assert after["non_customers"] == before["non_customers"] + 3
    order = transport.assignment(vid)
    assert order["vehicle_id"] == vid
    assert order["kind"] in ("wait", "route")


def test_a_resent_report_is_a_duplicate(transport: HttpTransport, network: dict[str, Any]) -> None:
    vid = transport.register("resent")
    batch = _status(1, network["nodes"][1]["id"], 50.0)
    assert transport.report(vid, batch)["duplicate"] is False
    assert transport.report(vid, batch)["duplicate"] is True


def test_errors_name_the_field(transport: HttpTransport, network: dict[str, Any]) -> None:
    vid = transport.register("errors")
    node = network["nodes"][0]["id"]
    with pytest.raises(ServiceError, match=r"pickups\[0\]\.node") as invalid:
        transport.report(
            vid, {"seq": 1, "event_time": 5.0, "pickups": [{"node": "nowhere", "time": 5.0}]}
        )
    assert (invalid.value.status, invalid.value.field) == (422, "pickups[0].node")
    assert "nowhere" in str(invalid.value)
    transport.report(vid, _status(2, node, 6.0))
    with pytest.raises(ServiceError, match="different body") as conflict:
        transport.report(vid, _status(2, node, 7.0))
    assert (conflict.value.status, conflict.value.field) == (409, "seq")
    with pytest.raises(ValueError, match="vehicle_id"):
        transport.report("v-not-mine", _status(1, node, 1.0))


def test_bad_admin_token_is_refused(server: Server) -> None:
    with (
        HttpTransport(server.url, admin_token="wrong", websocket=False) as t,
        pytest.raises(ServiceError, match="401") as refused,
    ):
        t.register("nobody")
    assert refused.value.code == "unauthorized"


def test_pushed_delivers_the_change_a_report_makes(
    transport: HttpTransport, network: dict[str, Any]
) -> None:
    vid = transport.register("pushed")
    first = _poll(transport, lambda got: any(o["vehicle_id"] == vid for o in got))
    assert [o["kind"] for o in first if o["vehicle_id"] == vid] == ["idle"]
    transport.report(vid, _status(1, network["nodes"][2]["id"], 60.0))
    got = _poll(transport, lambda got: any(o["kind"] != "idle" for o in got))
    mine = [o for o in got if o["vehicle_id"] == vid]
    assert mine, "no assignment was pushed after the report"
    versions = [o["version"] for o in mine]
    assert len(set(versions)) == len(versions), "an order was delivered twice"
    assert mine[-1] == transport.assignment(vid)


def test_without_websocket_nothing_is_pushed(server: Server, network: dict[str, Any]) -> None:
    with HttpTransport(server.url, admin_token=ADMIN, websocket=False) as t:
        vid = t.register("quiet")
        t.report(vid, _status(1, network["nodes"][3]["id"], 70.0))
        assert t.assignment(vid)["kind"] in ("wait", "route")
        assert t.pushed() == []


def test_closed_transport_is_unusable(server: Server) -> None:
    t = HttpTransport(server.url, admin_token=ADMIN)
    t.register("closing")
    t.close()
    t.close()
    with pytest.raises(RuntimeError, match="closed"):
        t.plan()


@pytest.mark.parametrize(
    ("kwargs", "name"),
    [
        ({"url": "ftp://127.0.0.1"}, "url"),
        ({"url": "not a url"}, "url"),
        ({"admin_token": ""}, "admin_token"),
        ({"timeout": 0.0}, "timeout"),
        ({"retries": -1}, "retries"),
    ],
)
def test_arguments_are_validated(kwargs: dict[str, Any], name: str) -> None:
    args: dict[str, Any] = {"url": "http://127.0.0.1:1", "admin_token": "t", **kwargs}
    url = args.pop("url")
    with pytest.raises(ValueError, match=name):
        HttpTransport(url, **args)


# -- transient failures ----------------------------------------------------------------------


def _read_message(sock: socket.socket, buffer: bytearray) -> bytes | None:
    """One HTTP/1.1 message with a Content-Length body from `sock` (None when it closed)."""
    while b"\r\n\r\n" not in buffer:
        chunk = sock.recv(65536)
        if not chunk:
            return None
        buffer += chunk
    head, _, _rest = bytes(buffer).partition(b"\r\n\r\n")
    length = 0
    for line in head.split(b"\r\n")[1:]:
        key, _, value = line.partition(b":")
        if key.strip().lower() == b"content-length":
            length = int(value)
    total = len(head) + 4 + length
    while len(buffer) < total:
        chunk = sock.recv(65536)
        if not chunk:
            return None
        buffer += chunk
    message = bytes(buffer[:total])
    del buffer[:total]
    return message


_UNAVAILABLE = (
    b"HTTP/1.1 503 Service Unavailable\r\nContent-Type: application/json\r\n"
    b'Content-Length: 20\r\n\r\n{"error":"restart"}\n'
)


class FlakyRelay:
    """A relay on loopback; each request takes the next fault in `faults`, if any.

    ``"drop"``: forward the request, read the server's response, close the client's
    connection without it.  ``"503"``: answer 503 without forwarding.
    """

    def __init__(self, upstream_port: int) -> None:
        self.upstream_port = upstream_port
        self.faults: list[str] = []
        self.forwarded: list[bytes] = []
        self.lock = threading.Lock()
        self.listener = socket.create_server(("127.0.0.1", 0))
        self.listener.settimeout(0.2)
        self.port = self.listener.getsockname()[1]
        self.stopping = threading.Event()
        self.thread = threading.Thread(target=self._accept, daemon=True)
        self.thread.start()

    @property
    def url(self) -> str:
        return f"http://127.0.0.1:{self.port}"

    def _accept(self) -> None:
        while not self.stopping.is_set():
            try:
                client, _ = self.listener.accept()
            except TimeoutError:
                continue
            threading.Thread(target=self._serve, args=(client,), daemon=True).start()

    def _serve(self, client: socket.socket) -> None:
        client.settimeout(10.0)
        with client, socket.create_connection(("127.0.0.1", self.upstream_port), 10.0) as up:
            inbox, upbox = bytearray(), bytearray()
            while (request := _read_message(client, inbox)) is not None:
                with self.lock:
                    fault = self.faults.pop(0) if self.faults else None
                if fault == "503":
                    client.sendall(_UNAVAILABLE)
                    continue
                with self.lock:
                    self.forwarded.append(request)
                up.sendall(request)
                response = _read_message(up, upbox)
                if response is None or fault == "drop":
                    return
                client.sendall(response)

    def close(self) -> None:
        self.stopping.set()
        self.thread.join(5.0)
        self.listener.close()


@pytest.fixture
def relay(server: Server) -> Iterator[FlakyRelay]:
    r = FlakyRelay(server.port)
    yield r
    r.close()


def test_transient_failures_are_retried_with_the_same_body(
    relay: FlakyRelay, network: dict[str, Any]
) -> None:
    with HttpTransport(relay.url, admin_token=ADMIN, websocket=False, backoff_s=0.01) as t:
        vid = t.register("flaky")
        batch = _status(1, network["nodes"][4]["id"], 80.0)
        relay.faults = ["drop", "503"]
        ack = t.report(vid, batch)
        # The dropped attempt committed; the retry is acknowledged as its duplicate.
        assert ack["duplicate"] is True
        assert relay.faults == []
        posts = [r for r in relay.forwarded if r.startswith(b"POST /v1/vehicles/" + vid.encode())]
        assert len(posts) == 2
        assert posts[0].partition(b"\r\n\r\n")[2] == posts[1].partition(b"\r\n\r\n")[2]
        assert t.report(vid, _status(2, network["nodes"][4]["id"], 81.0))["duplicate"] is False


def test_retries_give_up_with_a_clear_error() -> None:
    with socket.create_server(("127.0.0.1", 0)) as placeholder:
        port = placeholder.getsockname()[1]
    with (
        HttpTransport(
            f"http://127.0.0.1:{port}", admin_token=ADMIN, retries=2, backoff_s=0.01
        ) as t,
        pytest.raises(ServiceError, match="gave up after 3 attempts"),
    ):
        t.plan()


def test_a_run_refuses_a_service_with_another_prior_or_horizon(tmp_path: Path) -> None:
    from sim_client.options import DispatchOptions
    from sim_client.run import run_episode

    with Server(f"sqlite:///{tmp_path / 'prior.db'}", admin_token=ADMIN) as srv:
        flat = DispatchOptions(prior_link_alpha=1.0)
        with pytest.raises(ValueError, match=r"prior: the service .* HAILFLEET_PRIOR_"):
            run_episode(url=srv.url, admin_token=ADMIN, options=flat, load=False)
        # The service's default is the rule's prior: the same options run.
        result = run_episode(url=srv.url, admin_token=ADMIN, load=False, until=30.0)
        assert result.customers == result.served + result.walked
