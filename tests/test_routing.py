"""DirectRoute: the same operation as an ordinary (strict JSON) route, answer for answer; and
the strict JSON check itself."""

from __future__ import annotations

import json
from typing import Annotated, Any

import pytest
from fastapi import APIRouter, Depends, FastAPI, Request, Response
from fastapi.exceptions import RequestValidationError
from fastapi.routing import APIRoute
from fastapi.security import HTTPAuthorizationCredentials, HTTPBearer
from fastapi.testclient import TestClient
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from app.errors import install_error_handlers
from app.observations.schemas import BatchCreate
from app.routing import DirectRoute, JsonRoute, refuse_loose_json

_bearer = HTTPBearer(auto_error=False)
Credentials = Annotated[HTTPAuthorizationCredentials | None, Depends(_bearer)]


async def echo(
    vehicle_id: str, body: BatchCreate, request: Request, credentials: Credentials
) -> Response:
    token = None if credentials is None else credentials.credentials
    out = {"vehicle": vehicle_id, "body": body.model_dump(), "token": token}
    return Response(json.dumps(out), media_type="application/json", headers={"x-m": request.method})


def _client(route_class: type[APIRoute]) -> TestClient:
    app = FastAPI()
    install_error_handlers(app)
    router = APIRouter(prefix="/v", route_class=route_class)
    router.post("/{vehicle_id}/obs")(echo)
    app.include_router(router)
    return TestClient(app)


PLAIN, DIRECT = _client(JsonRoute), _client(DirectRoute)

_item = st.fixed_dictionaries(
    {
        "link": st.sampled_from(["a->b", "", "x" * 200]),
        "pedestrians": st.one_of(st.integers(-2, 3), st.just("2"), st.none()),
        "window_s": st.one_of(st.floats(allow_nan=True), st.just(1.5)),
        "time": st.floats(-1.0, 5.0),
    }
)
_valid = st.fixed_dictionaries(
    {"seq": st.integers(1, 5), "event_time": st.floats(0.0, 10.0)},
    optional={"link_counts": st.lists(_item, max_size=3), "status": st.none()},
)
_bodies = st.one_of(
    _valid.map(lambda d: json.dumps(d).encode()),
    _valid.map(lambda d: json.dumps(d).encode()[:-1]),  # cut short
    st.binary(max_size=20),
    st.sampled_from(
        [
            b"",
            b"null",
            b"[]",
            b'"x"',
            b"\xc9\x16",
            b'{"seq": NaN}',
            b"{}",
            b"[" * 5000,
            b'{"seq": 1, "event_time": 2, "seq": 5}',
            b'{"seq": 1, "event_time": 2, "status": {"node": "a", "node": "b"}}',
            b'{"seq": "1", "event_time": 2}',
            b'{"seq": true, "event_time": 2}',
            b'{"seq": 1.0, "event_time": "2"}',
            b'{"seq": 1, "event_time": -Infinity}',
        ]
    ),
    st.recursive(
        st.none() | st.booleans() | st.integers() | st.text(max_size=5),
        lambda inner: st.lists(inner, max_size=3) | st.dictionaries(st.text(max_size=5), inner),
        max_leaves=6,
    ).map(lambda v: json.dumps(v).encode()),
)
_content_types = st.sampled_from(
    [
        None,
        "application/json",
        "application/json; charset=utf-8",
        "text/plain",
        "x+json",
        "application/vnd.hf+json",
    ]
)
_auth = st.sampled_from([None, "Bearer tok", "bearer tok", "Basic tok", "Bearer", ""])


def _ask(client: TestClient, body: bytes, content_type: str | None, auth: str | None) -> Any:
    headers = {}
    if content_type is not None:
        headers["content-type"] = content_type
    if auth is not None:
        headers["authorization"] = auth
    r = client.post("/v/veh-1/obs", content=body, headers=headers)
    return r.status_code, r.json()


@settings(max_examples=300, deadline=None, suppress_health_check=[HealthCheck.too_slow])
@given(body=_bodies, content_type=_content_types, auth=_auth)
def test_every_request_gets_the_answer_the_ordinary_route_gives(
    body: bytes, content_type: str | None, auth: str | None
) -> None:
    assert _ask(DIRECT, body, content_type, auth) == _ask(PLAIN, body, content_type, auth)


def test_a_body_nested_too_deep_for_json_loads_is_400_as_fastapi_answers_it() -> None:
    for body in (b"[" * 5000, b'{"seq": ' + b"[" * 5000):
        assert _ask(DIRECT, body, "application/json", None)[0] == 400
        assert _ask(DIRECT, body, "application/json", None) == _ask(
            PLAIN, body, "application/json", None
        )


def test_a_valid_body_binds_every_parameter() -> None:
    body = json.dumps({"seq": 1, "event_time": 2.0}).encode()
    status, out = _ask(DIRECT, body, "application/json", "Bearer tok")
    assert status == 200
    assert out["vehicle"] == "veh-1" and out["token"] == "tok"
    assert out["body"]["seq"] == 1 and out["body"]["link_counts"] == []


def test_the_operation_is_documented_as_the_ordinary_route() -> None:
    assert DIRECT.app.openapi() == PLAIN.app.openapi()  # type: ignore[attr-defined]


def test_an_endpoint_it_cannot_bind_is_refused_when_the_route_is_made() -> None:
    async def query(limit: int) -> Response:
        return Response()

    def blocking(vehicle_id: str) -> Response:
        return Response()

    router = APIRouter(route_class=DirectRoute)
    with pytest.raises(TypeError, match="limit"):
        router.post("/{vehicle_id}")(query)
    with pytest.raises(TypeError, match="async"):
        router.post("/{vehicle_id}")(blocking)


def test_an_endpoint_that_returns_no_response_is_an_error() -> None:
    async def plain(vehicle_id: str) -> dict[str, str]:
        return {"id": vehicle_id}

    app = FastAPI()
    app.include_router(APIRouter(route_class=DirectRoute))
    app.router.routes.append(DirectRoute("/{vehicle_id}", plain, methods=["POST"]))
    with pytest.raises(TypeError, match="Response"):
        TestClient(app).post("/x")


# -- strict JSON -------------------------------------------------------------------------


def _loose_trees(depth: int = 3) -> st.SearchStrategy[object]:
    """JSON values whose objects are member lists (keys may repeat) and whose leaves may be
    NaN or an infinity (as their JSON tokens)."""
    leaf = st.one_of(
        st.integers(-5, 5),
        st.text(max_size=3),
        st.none(),
        st.sampled_from(["__NaN__", "__Infinity__", "__-Infinity__"]),
    )
    keys = st.sampled_from(["a", "b", "c", "seq"])
    return st.recursive(
        leaf,
        lambda inner: (
            st.lists(inner, max_size=3)
            | st.lists(st.tuples(keys, inner), max_size=3).map(lambda m: ("obj", m))
        ),
        max_leaves=8,
    )


def _dump(value: object) -> str:
    if isinstance(value, tuple):
        members = value[1]
        return "{" + ", ".join(f"{json.dumps(k)}: {_dump(v)}" for k, v in members) + "}"
    if isinstance(value, list):
        return "[" + ", ".join(_dump(v) for v in value) + "]"
    if isinstance(value, str) and value.startswith("__") and value.endswith("__"):
        return value[2:-2]
    return json.dumps(value)


def _expected(value: object, path: tuple[object, ...]) -> tuple[tuple[object, ...], str] | None:
    """The first offender in document order, read off the generated tree (not parsed)."""
    if isinstance(value, str) and value.startswith("__") and value.endswith("__"):
        return path, "finite_number"
    if isinstance(value, tuple):
        seen: set[str] = set()
        for key, member in value[1]:
            if key in seen:
                return (*path, key), "duplicate_key"
            seen.add(key)
            found = _expected(member, (*path, key))
            if found is not None:
                return found
    elif isinstance(value, list):
        for i, item in enumerate(value):
            found = _expected(item, (*path, i))
            if found is not None:
                return found
    return None


@settings(max_examples=400, deadline=None)
@given(tree=_loose_trees())
def test_the_first_loose_member_is_named_and_strict_json_passes(tree: object) -> None:
    text = _dump(tree).encode()
    expected = _expected(tree, ())
    if expected is None:
        refuse_loose_json(text)
        return
    with pytest.raises(RequestValidationError) as caught:
        refuse_loose_json(text)
    (error,) = caught.value.errors()
    assert (tuple(error["loc"]), error["type"]) == (("body", *expected[0]), expected[1])


def test_strict_json_refuses_a_repeated_key_naming_it_on_both_routes() -> None:
    body = b'{"seq": 501066, "event_time": 1, "seq": 1066}'
    for client in (PLAIN, DIRECT):
        status, out = _ask(client, body, "application/json", None)
        assert status == 422
        assert out["field"] == "seq" and "twice" in out["message"]


def test_what_is_not_json_is_left_to_the_parser() -> None:
    for body in (b"{bad", b"\xc9\x16", b"[" * 5000, b""):
        refuse_loose_json(body)


@pytest.mark.parametrize("content_type", [None, "text/plain", "application/x-www-form-urlencoded"])
def test_a_body_that_is_not_sent_as_json_is_refused_naming_the_header(
    content_type: str | None,
) -> None:
    body = json.dumps({"seq": 1, "event_time": 2.0}).encode()
    for client in (PLAIN, DIRECT):
        status, out = _ask(client, body, content_type, None)
        assert status == 422
        assert out["field"] == "body" and "Content-Type: application/json" in out["message"]
