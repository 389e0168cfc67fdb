"""The WebSockets: assignments pushed to a shuttle, plan and posteriors pushed to dashboards.

``WebSocketTestSession.receive`` waits forever, so every receive here goes through
:func:`_receive`, which gives up after a deadline: a missing message fails the test instead of
hanging it.
"""

from __future__ import annotations

import json
import time
from collections.abc import Callable, Iterator
from typing import Any, cast

import anyio
import pytest
from fastapi import FastAPI
from fastapi.testclient import TestClient
from starlette.testclient import WebSocketTestSession
from starlette.types import Message

from app.main import create_app
from app.streams.endpoints import POLL_INTERVAL_S
from app.streams.service import BEARER_PROTOCOL, read_state
from tests.conftest import ADMIN, VIEW, make_settings, register

TIMEOUT_S = 10.0


def _raw(ws: WebSocketTestSession, timeout: float) -> Message:
    """The next message the app sent, or `TimeoutError` after `timeout` seconds.

    Reads the session's message stream through its portal under a deadline (the session's own
    ``receive`` has none).
    """

    async def receive() -> Message:
        with anyio.fail_after(timeout):
            message: Message = await ws._send_rx.receive()
            return message

    return ws.portal.call(receive)


def _receive(ws: WebSocketTestSession, timeout: float = TIMEOUT_S) -> dict[str, Any]:
    message = _raw(ws, timeout)
    assert message["type"] == "websocket.send", message
    body: dict[str, Any] = json.loads(message["text"])
    return body


def _receive_until(
    ws: WebSocketTestSession,
    done: Callable[[dict[str, Any]], bool],
    timeout: float = TIMEOUT_S,
) -> dict[str, Any]:
    """The first message for which `done` holds, within `timeout` seconds."""
    deadline = time.monotonic() + timeout
    while True:
        body = _receive(ws, max(0.01, deadline - time.monotonic()))
        if done(body):
            return body


def _closed(ws: WebSocketTestSession) -> Message:
    message = _raw(ws, TIMEOUT_S)
    assert message["type"] == "websocket.close", message
    return message


def _nothing_within(ws: WebSocketTestSession, seconds: float) -> None:
    with pytest.raises(TimeoutError):
        _raw(ws, seconds)


def _ids(client: TestClient) -> tuple[list[str], list[str]]:
    net = client.get("/v1/network").json()
    return [n["id"] for n in net["nodes"]], [link["id"] for link in net["links"]]


def _post(client: TestClient, vid: str, auth: dict[str, str], body: dict[str, Any]) -> None:
    r = client.post(f"/v1/vehicles/{vid}/observations", json=body, headers=auth)
    assert r.status_code == 200, r.text


def _placed(client: TestClient, node: str) -> tuple[str, dict[str, str]]:
    """A registered vehicle, free at `node`."""
    vid, auth = register(client)
    status = {"node": node, "state": "free", "time": 1.0}
    _post(client, vid, auth, {"seq": 1, "event_time": 1.0, "status": status})
    return vid, auth


def test_a_vehicle_gets_its_order_on_connect_and_again_when_it_changes(
    client: TestClient,
) -> None:
    nodes, links = _ids(client)
    vid, auth = _placed(client, nodes[0])
    with client.websocket_connect(f"/v1/vehicles/{vid}/assignments", headers=auth) as ws:
        first = _receive(ws)
        assert first == client.get(f"/v1/vehicles/{vid}/assignment", headers=auth).json()
        assert first["vehicle_id"] == vid
        assert first["kind"] in ("wait", "route")
        # A batch that moves neither the fleet nor the horizon pushes nothing.
        count = {"link": links[0], "pedestrians": 2, "window_s": 10.0, "time": 2.0}
        _post(client, vid, auth, {"seq": 2, "event_time": 2.0, "link_counts": [count]})
        _nothing_within(ws, 0.7)
        _post(
            client,
            vid,
            auth,
            {"seq": 3, "event_time": 3.0, "pickups": [{"node": nodes[0], "time": 3.0}]},
        )
        served = _receive(ws)
        assert served["kind"] == "serve"
        assert served["version"] > first["version"]
        assert served == client.get(f"/v1/vehicles/{vid}/assignment", headers=auth).json()
        _nothing_within(ws, 0.5)


def test_the_token_may_come_in_the_query(client: TestClient) -> None:
    nodes, _links = _ids(client)
    vid, auth = _placed(client, nodes[1])
    token = auth["Authorization"].removeprefix("Bearer ")
    with client.websocket_connect(f"/v1/vehicles/{vid}/assignments?token={token}") as ws:
        assert _receive(ws)["vehicle_id"] == vid


def test_a_new_horizon_pushes_a_new_order(client: TestClient) -> None:
    nodes, _links = _ids(client)
    vid, auth = _placed(client, nodes[2])
    horizon_s = 300.0
    with client.websocket_connect(f"/v1/vehicles/{vid}/assignments", headers=auth) as ws:
        first = _receive(ws)
        assert first["horizon"] == 0
        # Another vehicle joins; once both report from the next horizon the clock (the
        # second-latest vehicle's time) is in it.
        other, other_auth = register(client, "other")
        status = {"node": nodes[3], "state": "free", "time": horizon_s + 1}
        body = {"seq": 1, "event_time": horizon_s + 1, "status": status}
        _post(client, other, other_auth, body)
        status = {"node": nodes[2], "state": "free", "time": horizon_s + 2}
        _post(client, vid, auth, {"seq": 2, "event_time": horizon_s + 2, "status": status})
        later = _receive_until(ws, lambda b: b["horizon"] == 1)
        assert later["version"] > first["version"]


def test_loading_a_network_pushes_the_cleared_order(
    client: TestClient, admin: dict[str, str]
) -> None:
    nodes, _links = _ids(client)
    vid, auth = _placed(client, nodes[0])
    with client.websocket_connect(f"/v1/vehicles/{vid}/assignments", headers=auth) as ws:
        first = _receive(ws)
        assert first["kind"] in ("wait", "route")
        net = client.get("/v1/network").json()
        body = {"name": "again", "nodes": net["nodes"], "links": net["links"]}
        assert client.put("/v1/network", json=body, headers=admin).status_code == 200
        # The orders are cleared and their versions start again: pushed all the same.
        cleared = _receive(ws)
        assert cleared["kind"] == "idle"
        assert cleared == client.get(f"/v1/vehicles/{vid}/assignment", headers=auth).json()


@pytest.mark.parametrize(
    ("how", "code"),
    [
        ("missing", 4401),
        ("wrong", 4401),
        ("other vehicle", 4403),
        ("admin", 4403),
        ("viewer", 4403),
        ("not bearer", 4401),
        ("wrong query", 4401),
        ("wrong subprotocol", 4401),
    ],
)
def test_a_refused_token_is_closed_with_its_rest_status(
    client: TestClient, how: str, code: int
) -> None:
    vid, auth = register(client)
    _other, other_auth = register(client, "other")
    headers = {
        "missing": {},
        "wrong": {"Authorization": "Bearer nope"},
        "other vehicle": other_auth,
        "admin": {"Authorization": f"Bearer {ADMIN}"},
        "viewer": dict(VIEW),
        "not bearer": {"Authorization": auth["Authorization"].replace("Bearer", "Basic")},
        "wrong query": {},
        "wrong subprotocol": {},
    }[how]
    query = "?token=nope" if how == "wrong query" else ""
    protocols = [BEARER_PROTOCOL, "nope"] if how == "wrong subprotocol" else None
    with client.websocket_connect(
        f"/v1/vehicles/{vid}/assignments{query}", headers=headers, subprotocols=protocols
    ) as ws:
        message = _closed(ws)
    assert message["code"] == code
    assert message["reason"]


def test_the_token_may_come_as_a_subprotocol(client: TestClient) -> None:
    vid, auth = register(client)
    token = auth["Authorization"].removeprefix("Bearer ")
    with client.websocket_connect(
        f"/v1/vehicles/{vid}/assignments", subprotocols=[BEARER_PROTOCOL, token]
    ) as ws:
        assert ws.accepted_subprotocol == BEARER_PROTOCOL
        assert _receive(ws)["vehicle_id"] == vid
    viewer = VIEW["Authorization"].removeprefix("Bearer ")
    with client.websocket_connect("/v1/stream", subprotocols=[BEARER_PROTOCOL, viewer]) as ws:
        assert ws.accepted_subprotocol == BEARER_PROTOCOL
        assert _receive(ws)["type"] == "snapshot"


def test_an_unknown_vehicle_is_closed_with_not_found(client: TestClient) -> None:
    admin = {"Authorization": f"Bearer {ADMIN}"}
    with client.websocket_connect("/v1/vehicles/vnope/assignments", headers=admin) as ws:
        message = _closed(ws)
    assert (message["code"], message["reason"]) == (4404, "no vehicle 'vnope'")
    long_id = "v" + "\u00e9" * 100  # the reason is cut to the 123 bytes a close frame holds
    with client.websocket_connect(f"/v1/vehicles/{long_id}/assignments", headers=admin) as ws:
        message = _closed(ws)
    assert message["code"] == 4404
    assert message["reason"].startswith("no vehicle 'v\u00e9")
    assert 120 <= len(message["reason"].encode()) <= 123


def test_a_nul_in_the_vehicle_id_is_refused_not_an_error(client: TestClient) -> None:
    _vid, auth = register(client)
    with client.websocket_connect("/v1/vehicles/v%00x/assignments", headers=auth) as ws:
        message = _closed(ws)
    assert message["code"] == 4403


def test_the_dashboard_stream_sends_a_snapshot_then_updates(client: TestClient) -> None:
    nodes, links = _ids(client)
    vid, auth = register(client)
    with client.websocket_connect("/v1/stream", headers=dict(VIEW)) as ws:
        snap = _receive(ws)
        assert snap["type"] == "snapshot"
        assert set(snap) == {"type", "revision", "clock", "plan", "nodes", "links"}
        assert snap["plan"] == client.get("/v1/plan").json()
        assert snap["nodes"] == client.get("/v1/posteriors/nodes").json()
        assert snap["links"] == client.get("/v1/posteriors/links").json()
        count = {"link": links[0], "pedestrians": 4, "window_s": 20.0, "time": 42.0}
        status = {"node": nodes[0], "state": "free", "time": 42.0}
        body = {"seq": 1, "event_time": 42.0, "link_counts": [count], "status": status}
        _post(client, vid, auth, body)
        update = _receive_until(ws, lambda b: b["clock"] == 42.0)
        assert update["type"] == "update"
        assert update["revision"] > snap["revision"]
        assert set(update) == set(snap)
        link = next(row for row in update["links"] if row["link"] == links[0])
        assert (link["pedestrians"], link["observed_s"]) == (4, 20.0)
        assert update["links"] == client.get("/v1/posteriors/links").json()


def test_the_dashboard_stream_coalesces_bursts(client: TestClient) -> None:
    _nodes, links = _ids(client)
    vid, auth = register(client)
    with client.websocket_connect("/v1/stream", headers=dict(VIEW)) as ws:
        _receive(ws)
        start = time.monotonic()
        for seq in range(1, 21):
            count = {"link": links[0], "pedestrians": 1, "window_s": 1.0, "time": float(seq)}
            _post(client, vid, auth, {"seq": seq, "event_time": float(seq), "link_counts": [count]})
        final = read_state(cast(FastAPI, client.app).state.runtime).revision
        # A message made while batches were arriving may report the revision it started from
        # (its content being newer); the stream then sends again, until the last revision.
        received = [_receive(ws)]
        while received[-1]["revision"] < final:
            received.append(_receive(ws))
        elapsed = time.monotonic() - start
        # At most one message per poll interval, however many batches arrived.
        assert len(received) <= elapsed / POLL_INTERVAL_S + 2
        assert received[-1]["clock"] == 20.0
        row = next(r for r in received[-1]["links"] if r["link"] == links[0])
        assert row["pedestrians"] == 20
        _nothing_within(ws, 0.5)


def test_the_dashboard_stream_needs_a_token(client: TestClient) -> None:
    with client.websocket_connect("/v1/stream") as ws:
        assert _closed(ws)["code"] == 4401
    with client.websocket_connect("/v1/stream?token=nope") as ws:
        assert _closed(ws)["code"] == 4401
    _vid, auth = register(client)
    with client.websocket_connect("/v1/stream", headers=auth) as ws:
        assert _receive(ws)["type"] == "snapshot"
    with client.websocket_connect(f"/v1/stream?token={ADMIN}") as ws:
        assert _receive(ws)["type"] == "snapshot"


@pytest.fixture
def open_reads(database_url: str) -> Iterator[TestClient]:
    settings = make_settings(database_url, open_reads=True)
    with TestClient(create_app(settings, migrate_on_start=False)) as c:
        yield c


def test_with_open_reads_the_dashboard_stream_needs_no_token(open_reads: TestClient) -> None:
    with open_reads.websocket_connect("/v1/stream") as ws:
        assert _receive(ws)["type"] == "snapshot"
