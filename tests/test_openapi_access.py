"""``document_validation_errors``: FastAPI's 422 becomes the service's, where an input can be
invalid, and goes where none can."""

from __future__ import annotations

from typing import Annotated, Any

from fastapi import FastAPI, Path, Query
from fastapi.openapi.utils import get_openapi
from pydantic import BaseModel

from app.errors import Invalid, NotFound, responses
from app.openapi_access import document_validation_errors

ERROR_BODY = {"$ref": "#/components/schemas/ErrorBody"}


class _Body(BaseModel):
    name: str


def _spec() -> dict[str, Any]:
    app = FastAPI()

    @app.get("/plain/{item_id}", responses=responses(NotFound))
    def plain(item_id: str) -> None:
        """A plain string in the path: always there, never invalid."""

    @app.get("/nothing")
    def nothing() -> None:
        """No input at all."""

    @app.get("/counted")
    def counted(limit: Annotated[int, Query(ge=1)] = 5) -> None:
        """An integer query parameter."""

    @app.get("/needed")
    def needed(q: str) -> None:
        """A required string query parameter."""

    @app.get("/shaped/{code}")
    def shaped(code: Annotated[str, Path(pattern="^[a-z]+$")]) -> None:
        """A constrained string."""

    @app.post("/body", responses=responses(Invalid("name: Field required", field="name")))
    def body(body: _Body) -> None:
        """A body, with the router's own 422 example."""

    @app.post("/bare")
    def bare(body: _Body) -> None:
        """A body, no 422 declared."""

    spec = get_openapi(title="t", version="1", routes=app.routes)
    document_validation_errors(spec)
    return spec


def _422(spec: dict[str, Any], path: str, method: str = "get") -> dict[str, Any] | None:
    found: dict[str, Any] | None = spec["paths"][path][method]["responses"].get("422")
    return found


def test_a_422_only_where_an_input_can_be_invalid() -> None:
    spec = _spec()
    assert _422(spec, "/plain/{item_id}") is None
    assert _422(spec, "/nothing") is None
    for path, method in [
        ("/counted", "get"),
        ("/needed", "get"),
        ("/shaped/{code}", "get"),
        ("/body", "post"),
        ("/bare", "post"),
    ]:
        response = _422(spec, path, method)
        assert response is not None, path
        assert response["content"]["application/json"]["schema"] == ERROR_BODY, path
        assert response["description"] == Invalid.description


def test_the_example_names_the_input() -> None:
    spec = _spec()

    def example(path: str, method: str = "get") -> dict[str, Any]:
        response = _422(spec, path, method)
        assert response is not None
        found: dict[str, Any] = response["content"]["application/json"]["example"]
        return found

    assert example("/counted") == {
        "error": "invalid",
        "message": "limit: Input should be a valid integer, unable to parse string as an integer",
        "field": "limit",
    }
    assert example("/needed")["message"] == "q: Field required"
    assert example("/bare", "post")["field"] == "body"
    assert example("/body", "post") == {  # the router's own, kept
        "error": "invalid",
        "message": "name: Field required",
        "field": "name",
    }


def test_fastapis_validation_schemas_are_gone() -> None:
    schemas = _spec()["components"]["schemas"]
    assert "ErrorBody" in schemas and "ErrorCode" in schemas
    assert not {"HTTPValidationError", "ValidationError"} & set(schemas)


def test_the_error_body_is_added_when_no_router_declared_it() -> None:
    app = FastAPI()

    @app.get("/counted")
    def counted(limit: int = 5) -> None:
        """Nothing declared at all."""

    spec = get_openapi(title="t", version="1", routes=app.routes)
    document_validation_errors(spec)
    schemas = spec["components"]["schemas"]
    assert set(schemas) == {"ErrorBody", "ErrorCode"}
    assert schemas["ErrorBody"]["properties"]["error"]["$ref"] == "#/components/schemas/ErrorCode"
