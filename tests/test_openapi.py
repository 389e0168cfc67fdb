"""The committed OpenAPI document is what the app serves, and it documents every error.

When the API changes, regenerate the document with ``hailfleet openapi`` and commit it.
"""

from __future__ import annotations

import json
from pathlib import Path
from typing import Any

import pytest
from fastapi.testclient import TestClient

from app.cli import main as cli_main
from app.main import create_app
from app.openapi_spec import openapi_text
from tests.conftest import make_settings

COMMITTED = Path(__file__).resolve().parents[1] / "openapi" / "openapi.json"
STALE = "openapi/openapi.json is stale: run `hailfleet openapi` and commit the result"

# The error statuses each operation may answer with, as its router's `responses=` declares:
# 401 no token or an unknown one (reads too, unless `open_reads` is on), 403 a known token
# without the right (another vehicle's, a vehicle's or the viewer's on admin operations), 404
# unknown vehicle or node, 409 a reused `seq`, 413 a body over the limit, 503 no turn at the
# database writer (or no pooled connection) in time; 422 an invalid input, only where there is
# one that can be (a body or a parameter; not a plain string in the path): see
# tests/test_openapi_quality.py.
ERRORS: dict[str, set[int]] = {
    "GET /healthz": set(),
    "GET /metrics": set(),
    "GET /v1/network": {401},
    "PUT /v1/network": {401, 403, 413, 422, 503},
    "GET /v1/vehicles": {401},
    "POST /v1/vehicles": {401, 403, 413, 422, 503},
    "POST /v1/vehicles/{vehicle_id}/observations": {401, 403, 404, 409, 413, 422, 503},
    "GET /v1/vehicles/{vehicle_id}/assignment": {401, 403, 404, 503},
    "GET /v1/plan": {401, 503},
    "GET /v1/posteriors/links": {401},
    "GET /v1/posteriors/nodes": {401},
    "GET /v1/nodes/{node_id}/forecast": {401, 404, 422},
    "GET /v1/counters": {401},
}


def _spec() -> dict[str, Any]:
    spec: dict[str, Any] = json.loads(openapi_text())
    return spec


def _operations(spec: dict[str, Any]) -> dict[str, dict[str, Any]]:
    return {
        f"{method.upper()} {path}": op
        for path, item in spec["paths"].items()
        for method, op in item.items()
        if method in ("get", "put", "post", "patch", "delete")
    }


def test_the_committed_document_is_current() -> None:
    assert COMMITTED.read_text() == openapi_text(), STALE


def test_the_served_document_is_the_committed_one(sqlite_url: str) -> None:
    with TestClient(create_app(make_settings(sqlite_url), migrate_on_start=False)) as client:
        r = client.get("/openapi.json")
    assert r.status_code == 200
    assert r.json() == json.loads(COMMITTED.read_text()), STALE


def test_the_command_writes_the_document(tmp_path: Path) -> None:
    out = tmp_path / "openapi.json"
    assert cli_main(["openapi", "-o", str(out)]) == 0
    assert out.read_text() == openapi_text()


def test_every_operation_lists_its_error_responses() -> None:
    spec = _spec()
    operations = _operations(spec)
    for label, op in operations.items():
        errors = {int(code) for code in op["responses"] if int(code) >= 400}
        if label in ERRORS:
            assert errors == ERRORS[label], label
        else:  # a new operation: at least what its inputs and security imply
            needed = {401} if op.get("security") else set()
            if "requestBody" in op:
                needed |= {413, 422}
            if any(p["in"] != "path" for p in op.get("parameters", [])):
                needed |= {422}
            if any(p["in"] == "path" for p in op.get("parameters", [])):
                needed |= {404}
            assert needed <= errors, (label, sorted(needed - errors))
        for code in errors:
            response = op["responses"][str(code)]
            schema = response["content"]["application/json"]["schema"]
            assert schema == {"$ref": "#/components/schemas/ErrorBody"}, (label, code)
            assert response["description"], (label, code)
    assert set(ERRORS) <= set(operations), sorted(set(ERRORS) - set(operations))
    body = spec["components"]["schemas"]["ErrorBody"]
    assert set(body["properties"]) == {"error", "message", "field"}
    assert set(body["required"]) == {"error", "message"}


def test_every_operation_has_a_summary_a_description_and_a_unique_id() -> None:
    operations = _operations(_spec())
    for label, op in operations.items():
        assert op.get("summary", "").strip(), label
        assert op.get("description", "").strip(), label
        assert op.get("tags"), label
    ids = [op["operationId"] for op in operations.values()]
    assert len(ids) == len(set(ids))


@pytest.mark.parametrize(
    ("label", "success"),
    [
        ("POST /v1/vehicles", "201"),
        ("PUT /v1/network", "200"),
        ("GET /v1/nodes/{node_id}/forecast", "200"),
    ],
)
def test_success_responses_name_their_models(label: str, success: str) -> None:
    op = _operations(_spec())[label]
    schema = op["responses"][success]["content"]["application/json"]["schema"]
    assert schema["$ref"].startswith("#/components/schemas/")


# Written out: the operations `open_reads` opens (a vehicle's own assignment stays closed).
_READS = {
    "GET /v1/network",
    "GET /v1/vehicles",
    "GET /v1/plan",
    "GET /v1/posteriors/links",
    "GET /v1/posteriors/nodes",
    "GET /v1/nodes/{node_id}/forecast",
    "GET /v1/counters",
    "GET /v1/dashboard/fleet",
    "GET /v1/dashboard/hails",
}


def _secured(spec: dict[str, Any]) -> set[str]:
    return {label for label, op in _operations(spec).items() if op.get("security")}


def test_the_security_requirements_are_what_the_service_enforces(sqlite_url: str) -> None:
    """Closed reads (the default): every /v1 operation declares bearer auth.  Open reads: the
    reads declare none (and no 401), everything else as before."""
    closed = _spec()
    assert _secured(closed) == {label for label in _operations(closed) if " /v1/" in label}
    settings = make_settings(sqlite_url, open_reads=True)
    with TestClient(create_app(settings, migrate_on_start=False)) as client:
        opened = client.get("/openapi.json").json()
        for label in _READS:
            method, path = label.split(" ")
            path = path.replace("{node_id}", "n00")
            r = client.request(method, path)  # no token at all
            assert r.status_code < 400, (label, r.text)
    assert _secured(opened) == _secured(closed) - _READS
    for label in _READS:
        assert "401" not in _operations(opened)[label]["responses"], label
