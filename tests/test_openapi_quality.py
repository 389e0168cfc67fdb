"""The OpenAPI document is complete and true, walked whole (closed reads and open reads alike):

* every operation has a summary of its own (not FastAPI's, made from the function's name), a
  description, and an example of each body it takes and answers; every schema a description
  and an example; every example fits its schema, and the request examples are accepted;
* the error body's ``error`` is the enum of the codes the service answers with;
* a 422 is listed exactly where an input can be invalid, and where none is listed, none comes;
* ``servers`` says where the operations are.

A new operation or schema without these fails here.
"""

from __future__ import annotations

import copy
import json
from collections.abc import Iterator
from typing import Any
from urllib.parse import urljoin

import jsonschema_rs
import pytest
from fastapi import FastAPI
from fastapi.routing import APIRoute, iter_route_contexts
from fastapi.testclient import TestClient

from app.errors import (
    Conflict,
    ErrorCode,
    Forbidden,
    Invalid,
    NotFound,
    TooLarge,
    Unauthorized,
    Unavailable,
    status_of,
)
from app.main import SERVERS, create_app
from app.observations.schemas import BATCH_EXAMPLES
from tests.conftest import ADMIN, make_settings, register

REF = "#/components/schemas/"
METHODS = ("get", "put", "post", "patch", "delete")

# The body each status's error carries (the domain errors' classes, as the handler maps them).
CODE_OF_STATUS = {
    status_of(cls("example")): cls.code
    for cls in (Invalid, NotFound, Conflict, Unauthorized, Forbidden, TooLarge, Unavailable)
}


def _app(open_reads: bool) -> FastAPI:
    return create_app(make_settings("sqlite://", open_reads=open_reads), migrate_on_start=False)


@pytest.fixture(params=[False, True], ids=["closed-reads", "open-reads"])
def app(request: pytest.FixtureRequest) -> FastAPI:
    """The app (no database touched: the document needs none)."""
    return _app(request.param)


@pytest.fixture
def spec(app: FastAPI) -> dict[str, Any]:
    """The document as a client reads it (plain JSON)."""
    document: dict[str, Any] = json.loads(json.dumps(app.openapi()))
    return document


def _operations(spec: dict[str, Any]) -> Iterator[tuple[str, dict[str, Any]]]:
    for path, item in spec["paths"].items():
        for method, op in item.items():
            if method in METHODS:
                yield f"{method.upper()} {path}", op


def _resolve(spec: dict[str, Any], schema: dict[str, Any]) -> dict[str, Any]:
    while "$ref" in schema:
        schema = spec["components"]["schemas"][schema["$ref"].removeprefix(REF)]
    return schema


def _schema_example(spec: dict[str, Any], schema: dict[str, Any]) -> bool:
    """Whether `schema` shows an example: its own, its items' (an array), or its $ref's."""
    schema = _resolve(spec, schema)
    if schema.get("examples") or "example" in schema:
        return True
    return schema.get("type") == "array" and _schema_example(spec, schema.get("items", {}))


def _media_examples(media: dict[str, Any]) -> list[Any]:
    found = [media["example"]] if "example" in media else []
    return found + [e["value"] for e in media.get("examples", {}).values()]


def _validator(spec: dict[str, Any], schema: dict[str, Any]) -> Any:
    """A JSON Schema 2020-12 validator of `schema`, its $refs resolved in the document."""
    return jsonschema_rs.Draft202012Validator(
        {**copy.deepcopy(schema), "components": spec["components"]}
    )


def _check(spec: dict[str, Any], schema: dict[str, Any], example: Any, where: str) -> None:
    errors = [e.message for e in _validator(spec, schema).iter_errors(example)]
    assert errors == [], (where, example, errors)


# -- (1) summaries, descriptions, examples --------------------------------------------------


def test_every_operation_has_a_summary_of_its_own_and_a_description(
    app: FastAPI, spec: dict[str, Any]
) -> None:
    routes = [
        (context.original_route, context.path_format)
        for context in iter_route_contexts(list(app.routes))
        if isinstance(context.original_route, APIRoute) and context.original_route.include_in_schema
    ]
    assert len(routes) >= 15
    for route, path in routes:
        # Unset, FastAPI makes one of the function's name ("Read Fleet"): it says nothing.
        assert route.summary and route.summary.strip(), path
        for method in route.methods:
            op = spec["paths"][path][method.lower()]
            assert op["summary"] == route.summary
            assert op.get("description", "").strip(), (method, path)
            assert op.get("tags"), (method, path)


def test_every_operation_shows_an_example_of_each_body(spec: dict[str, Any]) -> None:
    for label, op in _operations(spec):
        bodies = [("request", op["requestBody"])] if "requestBody" in op else []
        bodies += [(status, response) for status, response in op["responses"].items()]
        assert any(status.startswith("2") for status, _ in bodies), label
        for status, body in bodies:
            for media_type, media in body.get("content", {}).items():
                shown = _media_examples(media) or _schema_example(spec, media.get("schema", {}))
                assert shown, (label, status, media_type)
        for parameter in op.get("parameters", []):
            assert parameter.get("description") or parameter["in"] == "path", (label, parameter)


def test_every_schema_has_a_description_and_an_example(spec: dict[str, Any]) -> None:
    schemas = spec["components"]["schemas"]
    assert {"ErrorBody", "ErrorCode", "BatchCreate", "NetworkCreate"} <= set(schemas)
    for name, schema in schemas.items():
        assert schema.get("description", "").strip(), name
        assert schema.get("examples"), name


def test_every_example_fits_its_schema(spec: dict[str, Any]) -> None:
    checked = 0
    for name, schema in spec["components"]["schemas"].items():
        for example in schema.get("examples", []):
            _check(spec, {"$ref": REF + name}, example, name)
            checked += 1
    for label, op in _operations(spec):
        bodies = [("request", op["requestBody"])] if "requestBody" in op else []
        for status, body in [*bodies, *op["responses"].items()]:
            for media in body.get("content", {}).values():
                for example in _media_examples(media):
                    _check(spec, media.get("schema", {}), example, f"{label} {status}")
                    checked += 1
        for parameter in op.get("parameters", []):
            for example in parameter["schema"].get("examples", []):
                _check(spec, parameter["schema"], example, f"{label} {parameter['name']}")
                checked += 1
    assert checked >= 40


def test_the_example_requests_are_accepted(sqlite_url: str) -> None:
    """The examples a reader copies work: as written, on the default network (the batches, in
    order, then the network, which replaces it)."""
    spec = _app(False).openapi()
    with TestClient(create_app(make_settings(sqlite_url), migrate_on_start=False)) as client:
        vehicle_id, auth = register(client)
        examples = [e["value"] for e in BATCH_EXAMPLES.values()]
        observations = spec["paths"]["/v1/vehicles/{vehicle_id}/observations"]["post"]
        media = observations["requestBody"]["content"]["application/json"]
        assert [e["value"] for e in media["examples"].values()] == examples
        for batch in examples:
            r = client.post(f"/v1/vehicles/{vehicle_id}/observations", json=batch, headers=auth)
            assert r.status_code == 200, r.text
            assert r.json()["duplicate"] is False
        admin = {"Authorization": f"Bearer {ADMIN}"}
        for path, method, status in (("/v1/vehicles", "post", 201), ("/v1/network", "put", 200)):
            body = spec["paths"][path][method]["requestBody"]["content"]["application/json"]
            schema = _resolve(spec, body["schema"])
            for example in schema["examples"]:
                r = client.request(method, path, json=example, headers=admin)
                assert r.status_code == status, (path, r.text)
        network = client.get("/v1/network", headers=admin).json()
    example = _resolve(spec, {"$ref": REF + "NetworkPublic"})["examples"][0]
    assert {k: v for k, v in network.items() if k != "id"} == {
        k: v for k, v in example.items() if k != "id"
    }


# -- (2) the error codes --------------------------------------------------------------------


def test_the_error_body_names_its_code_from_an_enum(spec: dict[str, Any]) -> None:
    schemas = spec["components"]["schemas"]
    assert schemas["ErrorBody"]["properties"]["error"]["$ref"] == REF + "ErrorCode"
    assert schemas["ErrorCode"]["type"] == "string"
    assert schemas["ErrorCode"]["enum"] == [code.value for code in ErrorCode]


def test_every_error_response_shows_the_code_of_its_status(spec: dict[str, Any]) -> None:
    for label, op in _operations(spec):
        for status, response in op["responses"].items():
            if int(status) < 400:
                continue
            media = response["content"]["application/json"]
            assert media["schema"] == {"$ref": REF + "ErrorBody"}, (label, status)
            examples = _media_examples(media)
            assert examples, (label, status)
            for example in examples:
                assert example["error"] == CODE_OF_STATUS[int(status)], (label, status)


# -- (3) 422 where, and only where, an input can be invalid ---------------------------------


def _plain_string_in_path(parameter: dict[str, Any]) -> bool:
    schema = parameter["schema"]
    constrained = {"minLength", "maxLength", "pattern", "format", "enum", "const"} & set(schema)
    return parameter["in"] == "path" and schema.get("type") == "string" and not constrained


def _may_be_invalid(op: dict[str, Any]) -> bool:
    """A body, or any parameter but a plain string in the path (always there, any string)."""
    parameters = op.get("parameters", [])
    return "requestBody" in op or not all(_plain_string_in_path(p) for p in parameters)


def test_422_is_listed_exactly_where_an_input_can_be_invalid(spec: dict[str, Any]) -> None:
    listed = {label for label, op in _operations(spec) if "422" in op["responses"]}
    can = {label for label, op in _operations(spec) if _may_be_invalid(op)}
    assert listed == can
    assert {
        "GET /v1/nodes/{node_id}/forecast",
        "GET /v1/dashboard/hails",
        "PUT /v1/network",
        "POST /v1/vehicles",
        "POST /v1/vehicles/{vehicle_id}/observations",
    } <= listed
    assert "GET /v1/vehicles/{vehicle_id}/assignment" not in listed
    assert not {"HTTPValidationError", "ValidationError"} & set(spec["components"]["schemas"])


_JUNK_QUERY = {"limit": "x", "max_count": "-1", "seq": "NaN", "": "", "a": "\x00"}
_JUNK_HEADERS = [
    {"Authorization": "Bearer"},
    {"Authorization": "Basic Zm9vOmJhcg==", "Content-Type": "application/json"},
    {"Content-Type": "text/plain", "Accept": "image/png"},
]
_JUNK_BODIES = [b"", b'{"seq": NaN, "seq": 1', b"\xc9\x16"]


@pytest.mark.parametrize("open_reads", [False, True], ids=["closed-reads", "open-reads"])
def test_an_operation_without_a_422_never_answers_one(sqlite_url: str, open_reads: bool) -> None:
    """Junk query strings, headers and bodies, with and without every kind of token, to every
    operation whose document lists no 422: never a 422."""
    settings = make_settings(sqlite_url, open_reads=open_reads)
    with TestClient(create_app(settings, migrate_on_start=False)) as client:
        vehicle_id, vehicle = register(client)
        tokens = [{}, vehicle, {"Authorization": f"Bearer {ADMIN}"}]
        quiet = [
            label
            for label, op in _operations(client.get("/openapi.json").json())
            if "422" not in op["responses"]
        ]
        assert "GET /v1/vehicles/{vehicle_id}/assignment" in quiet and len(quiet) >= 9
        for label in quiet:
            method, path = label.split(" ")
            for target in {path.replace("{vehicle_id}", v) for v in (vehicle_id, "nobody", "%00")}:
                for headers in [*tokens, *_JUNK_HEADERS]:
                    for body in _JUNK_BODIES:
                        r = client.request(
                            method, target, params=_JUNK_QUERY, headers=headers, content=body
                        )
                        assert r.status_code != 422, (label, target, headers, body, r.text)
                        assert r.status_code < 500, (label, r.text)


# -- (4) servers ----------------------------------------------------------------------------


def test_the_servers_say_where_the_operations_are(spec: dict[str, Any]) -> None:
    """One server, relative to the document's own URL: the service's origin, wherever it runs;
    a client generator joins it and an operation's path."""
    assert spec["servers"] == SERVERS
    assert [s["url"] for s in spec["servers"]] == ["/"]
    assert all(s["description"] for s in spec["servers"])
    base = urljoin("http://testserver/openapi.json", spec["servers"][0]["url"])
    assert base == "http://testserver/"
    client = TestClient(_app(False))
    assert client.get(base.rstrip("/") + "/healthz").json() == {"status": "ok"}


def test_behind_a_mount_path_the_served_document_lists_it_first() -> None:
    client = TestClient(_app(False), root_path="/hailfleet")
    servers = client.get("/openapi.json").json()["servers"]
    assert [s["url"] for s in servers] == ["/hailfleet", "/"]
