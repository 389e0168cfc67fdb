"""``app.auth.refusal``: every access, every kind of token, against a table written out by hand;
and the REST and WebSocket answers are that one decision."""

from __future__ import annotations

import itertools

import pytest
from fastapi.testclient import TestClient
from hypothesis import given
from hypothesis import strategies as st
from starlette.websockets import WebSocketDisconnect

from app.auth import Access, hash_token, new_token, refusal, token_matches
from app.errors import Forbidden, NotFound, Unauthorized
from tests.conftest import ADMIN, VIEW, register

_ADMIN = "the-admin-token"


class _Fleet:
    """Two vehicles, v1 and v2, with tokens t1 and t2; counts the reads."""

    def __init__(self) -> None:
        self.digests = {"v1": hash_token("t1"), "v2": hash_token("t2")}
        self.reads = 0

    def token_hash(self, vehicle_id: str) -> str | None:
        self.reads += 1
        return self.digests.get(vehicle_id)

    def token_owner(self, token_hash: str) -> str | None:
        self.reads += 1
        return next((v for v, d in self.digests.items() if d == token_hash), None)


_VIEWER = "the-viewer-token"
_TOKENS = {
    "none": None,
    "admin": _ADMIN,
    "viewer": _VIEWER,
    "v1": "t1",
    "v2": "t2",
    "stranger": "t9",
}

_REQUIRED = {
    "admin": "an admin bearer token is required",
    "read": "a bearer token is required to read",
    "vehicle": "the vehicle's bearer token is required",
}
_VIEWER_ADMIN = "a viewer token may only read; this operation needs the admin token"
_VIEWER_VEHICLE = "a viewer token may only read; this operation needs the vehicle's own token"
_VEHICLE_ADMIN = "a vehicle's token may not do this; it needs the admin token"

# (access, path vehicle, token) -> (error class or None, message); written out, not derived.
# 401: no token or an unknown one.  403: a known token without the right.
_EXPECTED: dict[tuple[Access, str | None, str], tuple[type | None, str | None]] = {
    ("admin", None, "none"): (Unauthorized, _REQUIRED["admin"]),
    ("admin", None, "admin"): (None, None),
    ("admin", None, "viewer"): (Forbidden, _VIEWER_ADMIN),
    ("admin", None, "v1"): (Forbidden, _VEHICLE_ADMIN),
    ("admin", None, "v2"): (Forbidden, _VEHICLE_ADMIN),
    ("admin", None, "stranger"): (Unauthorized, "wrong admin token"),
    ("read", None, "none"): (Unauthorized, _REQUIRED["read"]),
    ("read", None, "admin"): (None, None),
    ("read", None, "viewer"): (None, None),
    ("read", None, "v1"): (None, None),
    ("read", None, "v2"): (None, None),
    ("read", None, "stranger"): (Unauthorized, "wrong token"),
    ("vehicle", "v1", "none"): (Unauthorized, _REQUIRED["vehicle"]),
    ("vehicle", "v1", "admin"): (
        Forbidden,
        "the admin token may not act as vehicle 'v1'; use its token",
    ),
    ("vehicle", "v1", "viewer"): (Forbidden, _VIEWER_VEHICLE),
    ("vehicle", "v1", "v1"): (None, None),
    ("vehicle", "v1", "v2"): (Forbidden, "this token belongs to another vehicle, not 'v1'"),
    ("vehicle", "v1", "stranger"): (Unauthorized, "wrong vehicle token"),
    ("vehicle", "v7", "none"): (Unauthorized, _REQUIRED["vehicle"]),
    ("vehicle", "v7", "admin"): (NotFound, "no vehicle 'v7'"),
    ("vehicle", "v7", "viewer"): (Forbidden, _VIEWER_VEHICLE),
    ("vehicle", "v7", "v1"): (Forbidden, "this token belongs to another vehicle, not 'v7'"),
    ("vehicle", "v7", "stranger"): (Unauthorized, "wrong vehicle token"),
    ("vehicle", "v7", "v2"): (Forbidden, "this token belongs to another vehicle, not 'v7'"),
}


@pytest.mark.parametrize(("access", "vehicle_id", "who"), sorted(_EXPECTED, key=str))
def test_each_access_and_token_is_decided_as_written(
    access: Access, vehicle_id: str | None, who: str
) -> None:
    kind, message = _EXPECTED[(access, vehicle_id, who)]
    error = refusal(
        _TOKENS[who],
        access,
        admin_token=_ADMIN,
        viewer_token=_VIEWER,
        lookup=_Fleet(),
        vehicle_id=vehicle_id,
    )
    if kind is None:
        assert error is None
    else:
        assert type(error) is kind
        assert error is not None and error.message == message


def test_without_a_viewer_token_the_viewer_is_a_stranger() -> None:
    error = refusal(_VIEWER, "read", admin_token=_ADMIN, lookup=_Fleet())
    assert type(error) is Unauthorized


def test_the_admin_and_the_viewer_read_without_a_lookup() -> None:
    fleet = _Fleet()
    for token in (_ADMIN, _VIEWER):
        assert (
            refusal(token, "read", admin_token=_ADMIN, viewer_token=_VIEWER, lookup=fleet) is None
        )
    assert refusal(_ADMIN, "admin", admin_token=_ADMIN) is None
    assert fleet.reads == 0


def test_open_reads_need_no_token_and_no_read() -> None:
    fleet = _Fleet()
    for token in _TOKENS.values():
        assert refusal(token, "read", admin_token=_ADMIN, lookup=fleet, open_reads=True) is None
    assert fleet.reads == 0
    # ... and open reads open nothing else.
    assert refusal(None, "admin", admin_token=_ADMIN, open_reads=True) is not None


def test_a_vehicle_with_its_own_token_costs_one_read() -> None:
    fleet = _Fleet()
    assert refusal("t1", "vehicle", admin_token=_ADMIN, lookup=fleet, vehicle_id="v1") is None
    assert fleet.reads == 1


def test_a_lookup_is_required_where_the_decision_reads() -> None:
    with pytest.raises(ValueError, match="lookup"):
        refusal("t1", "vehicle", admin_token=_ADMIN, vehicle_id="v1")
    with pytest.raises(ValueError, match="vehicle_id"):
        refusal("t1", "vehicle", admin_token=_ADMIN, lookup=_Fleet())


@given(st.text(min_size=1, max_size=60), st.text(min_size=1, max_size=60))
def test_a_token_matches_only_its_own_digest(a: str, b: str) -> None:
    assert token_matches(a, hash_token(a))
    assert token_matches(b, hash_token(a)) == (a == b)


def test_new_tokens_differ() -> None:
    tokens = {new_token() for _ in range(50)}
    assert len(tokens) == 50 and all(len(t) >= 40 for t in tokens)


def test_rest_and_websocket_give_the_same_answers(client: TestClient) -> None:
    """The assignment GET and its WebSocket refuse each kind of token alike: the close code is
    4000 plus the REST status, the reason the REST message."""
    vid, auth = register(client)
    other, other_auth = register(client, "other")
    cases = {
        "none": {},
        "stranger": {"Authorization": "Bearer nope"},
        "other": other_auth,
        "admin": {"Authorization": f"Bearer {ADMIN}"},
        "viewer": VIEW,
    }
    expected = {
        ("none", True): 401,
        ("none", False): 401,
        ("stranger", True): 401,
        ("stranger", False): 401,
        ("other", True): 403,
        ("other", False): 403,
        ("admin", True): 403,
        ("admin", False): 404,
        ("viewer", True): 403,
        ("viewer", False): 403,
    }
    for (who, headers), known in itertools.product(cases.items(), (True, False)):
        path_vehicle = vid if known else "ghost"
        rest = client.get(
            f"/v1/vehicles/{path_vehicle}/assignment",
            headers=headers or {"Authorization": ""},
        )
        assert rest.status_code == expected[(who, known)], (who, known, rest.text)
        with (
            pytest.raises(WebSocketDisconnect) as closed,
            client.websocket_connect(
                f"/v1/vehicles/{path_vehicle}/assignments", headers=dict(headers)
            ) as ws,
        ):
            ws.receive_text()
        assert closed.value.code == 4000 + rest.status_code, (who, known)
        assert closed.value.reason == rest.json()["message"], (who, known)
    assert client.get(f"/v1/vehicles/{vid}/assignment", headers=auth).is_success
    assert client.get(f"/v1/vehicles/{other}/assignment", headers=other_auth).is_success


@pytest.mark.parametrize(
    ("who", "status"),
    [("none", 401), ("stranger", 401), ("vehicle", 403), ("viewer", 403), ("admin", 201)],
)
def test_the_admin_operations_answer_by_role(client: TestClient, who: str, status: int) -> None:
    _vid, auth = register(client)
    headers = {
        "none": {},
        "stranger": {"Authorization": "Bearer nope"},
        "vehicle": auth,
        "viewer": VIEW,
        "admin": {"Authorization": f"Bearer {ADMIN}"},
    }[who]
    before = client.get("/v1/vehicles").json()
    r = client.post("/v1/vehicles", json={"name": "x"}, headers=headers)
    assert r.status_code == status, r.text
    net = client.get("/v1/network").json()
    body = {"name": "again", "nodes": net["nodes"], "links": net["links"]}
    r = client.put("/v1/network", json=body, headers=headers)
    assert r.status_code == (200 if who == "admin" else status), r.text
    if status >= 400:
        assert client.get("/v1/vehicles").json() == before
        assert client.get("/v1/network").json()["id"] == net["id"]
        assert r.json()["error"] == ("unauthorized" if status == 401 else "forbidden")
        assert ("www-authenticate" in r.headers) == (status == 401)


@pytest.mark.parametrize(
    ("who", "status"), [("none", 401), ("stranger", 401), ("vehicle", 200), ("viewer", 200)]
)
def test_the_reads_answer_by_role_on_rest_and_the_stream(
    client: TestClient, who: str, status: int
) -> None:
    _vid, auth = register(client)
    headers = {
        "none": {"Authorization": ""},
        "stranger": {"Authorization": "Bearer nope"},
        "vehicle": auth,
        "viewer": VIEW,
    }[who]
    assert client.get("/v1/plan", headers=headers).status_code == status
    ws_headers = {k: v for k, v in headers.items() if v}
    with client.websocket_connect("/v1/stream", headers=ws_headers) as ws:
        if status == 200:
            assert ws.receive_json()["type"] == "snapshot"
            return
        with pytest.raises(WebSocketDisconnect) as closed:
            ws.receive_text()
    assert closed.value.code == 4401
