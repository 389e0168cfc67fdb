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
from tests.conftest import ADMIN, register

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


_TOKENS = {"none": None, "admin": _ADMIN, "v1": "t1", "v2": "t2", "stranger": "t9"}

# (access, path vehicle, token) -> (error class or None, message); written out, not derived.
_EXPECTED: dict[tuple[Access, str | None, str], tuple[type | None, str | None]] = {
    ("admin", None, "none"): (Unauthorized, "an admin bearer token is required"),
    ("admin", None, "admin"): (None, None),
    ("admin", None, "v1"): (Unauthorized, "wrong admin token"),
    ("admin", None, "v2"): (Unauthorized, "wrong admin token"),
    ("admin", None, "stranger"): (Unauthorized, "wrong admin token"),
    ("read", None, "none"): (Unauthorized, "a bearer token is required to read"),
    ("read", None, "admin"): (None, None),
    ("read", None, "v1"): (None, None),
    ("read", None, "v2"): (None, None),
    ("read", None, "stranger"): (Unauthorized, "wrong token"),
    ("vehicle", "v1", "none"): (Unauthorized, "the vehicle's bearer token is required"),
    ("vehicle", "v1", "admin"): (Unauthorized, "wrong vehicle token"),
    ("vehicle", "v1", "v1"): (None, None),
    ("vehicle", "v1", "v2"): (Forbidden, "this token belongs to another vehicle, not 'v1'"),
    ("vehicle", "v1", "stranger"): (Unauthorized, "wrong vehicle token"),
    ("vehicle", "v7", "none"): (Unauthorized, "the vehicle's bearer token is required"),
    ("vehicle", "v7", "admin"): (NotFound, "no vehicle 'v7'"),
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
        _TOKENS[who], access, admin_token=_ADMIN, lookup=_Fleet(), vehicle_id=vehicle_id
    )
    if kind is None:
        assert error is None
    else:
        assert type(error) is kind
        assert error is not None and error.message == message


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


def test_rest_and_websocket_give_the_same_reasons(client: TestClient) -> None:
    """The assignment GET and its WebSocket refuse each kind of token with one message."""
    vid, auth = register(client)
    other, other_auth = register(client, "other")
    cases = {
        "none": {},
        "stranger": {"Authorization": "Bearer nope"},
        "other": other_auth,
        "admin": {"Authorization": f"Bearer {ADMIN}"},
    }
    refused = 0
    for (who, headers), path_vehicle in itertools.product(cases.items(), (vid, "ghost")):
        rest = client.get(f"/v1/vehicles/{path_vehicle}/assignment", headers=headers)
        assert rest.status_code in (401, 403, 404), (who, path_vehicle)
        refused += 1
        with (
            pytest.raises(WebSocketDisconnect) as closed,
            client.websocket_connect(
                f"/v1/vehicles/{path_vehicle}/assignments", headers=headers
            ) as ws,
        ):
            ws.receive_text()
        assert closed.value.code == 1008, (who, path_vehicle)
        assert closed.value.reason == rest.json()["message"], (who, path_vehicle)
    assert refused == 8
    assert client.get(f"/v1/vehicles/{vid}/assignment", headers=auth).is_success
    assert client.get(f"/v1/vehicles/{other}/assignment", headers=other_auth).is_success
