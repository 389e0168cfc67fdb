"""The OpenAPI document made to say what the service enforces: who may call, what is refused.

FastAPI declares bearer auth on every operation whose dependencies use the bearer scheme.  The
reads use it to *accept* a token; with ``open_reads`` on they need none, and the document must
say so, or clients and fuzzers are told something false (:func:`open_the_reads`).

FastAPI also lists a 422 with its own body (``HTTPValidationError``) on every operation with a
parameter, and none on those without; the service answers every invalid request with an
:class:`app.errors.ErrorBody`, and an operation whose only input is a plain string in its path
(``/v1/vehicles/{vehicle_id}/assignment``) cannot be invalid at all.
:func:`document_validation_errors` lists the 422 the service can answer, with the body it
answers, and on no other operation.
"""

from __future__ import annotations

from collections.abc import Iterable
from typing import Any

from fastapi.dependencies.models import Dependant
from fastapi.routing import APIRoute, iter_route_contexts
from starlette.routing import BaseRoute

from app.deps import require_reader
from app.errors import ErrorBody, Invalid, example_body

__all__ = ["can_be_invalid", "document_validation_errors", "open_the_reads"]

_REF = "#/components/schemas/"
_FASTAPI_422 = {"$ref": _REF + "HTTPValidationError"}
_FASTAPI_SCHEMAS = ("HTTPValidationError", "ValidationError")
# JSON Schema keywords that can make a string parameter's value invalid.
_STRING_CONSTRAINTS = frozenset(
    {"minLength", "maxLength", "pattern", "format", "enum", "const", "contentEncoding"}
)
# Pydantic's message for a query string that is not of the parameter's type.
_NOT_OF_TYPE = {
    "integer": "Input should be a valid integer, unable to parse string as an integer",
    "number": "Input should be a valid number, unable to parse string as a number",
    "boolean": "Input should be a valid boolean, unable to interpret input",
}


def _depends_on(dependant: Dependant, call: object) -> bool:
    return any(d.call is call or _depends_on(d, call) for d in dependant.dependencies)


def open_the_reads(spec: dict[str, Any], routes: Iterable[BaseRoute]) -> None:
    """Document the reads of `routes` as needing no token: no security requirement, no 401.

    Parameters
    ----------
    spec
        The app's OpenAPI document, changed in place.
    routes
        The app's routes; a read is an operation that depends on
        :func:`app.deps.require_reader`.
    """
    for context in iter_route_contexts(list(routes)):
        route, path = context.original_route, context.path_format
        if not (isinstance(route, APIRoute) and route.include_in_schema and path):
            continue
        if not _depends_on(route.dependant, require_reader):
            continue
        for method in route.methods or ():
            operation = spec["paths"][path][method.lower()]
            operation.pop("security", None)
            operation["responses"].pop("401", None)


def _parameter_can_be_invalid(parameter: dict[str, Any]) -> bool:
    """Whether a value (or the absence of one) can fail the parameter's validation.

    A path parameter is always there (else the path does not match); a plain, unconstrained
    string accepts every value.
    """
    schema = parameter.get("schema", {})
    if parameter.get("in") != "path" and parameter.get("required"):
        return True
    return schema.get("type") != "string" or bool(_STRING_CONSTRAINTS & schema.keys())


def can_be_invalid(operation: dict[str, Any]) -> bool:
    """Whether a request to the OpenAPI `operation` can be refused as invalid (422).

    It can when it takes a body, or a parameter that is required outside the path or is not a
    plain string (a number, a constrained string, ...).  Headers the security scheme reads
    (``Authorization``) are not parameters: a missing or malformed token is a 401.

    Examples
    --------
    >>> can_be_invalid({"parameters": [{"in": "path", "name": "vehicle_id", "required": True,
    ...                                 "schema": {"type": "string"}}]})
    False
    >>> can_be_invalid({"parameters": [{"in": "query", "name": "limit",
    ...                                 "schema": {"type": "integer", "default": 288}}]})
    True
    >>> can_be_invalid({"requestBody": {}}), can_be_invalid({})
    (True, False)
    """
    if "requestBody" in operation:
        return True
    return any(_parameter_can_be_invalid(p) for p in operation.get("parameters", ()))


def _example(operation: dict[str, Any]) -> dict[str, Any]:
    """A 422 body for `operation`: its first parameter that can be invalid, else its body."""
    for parameter in operation.get("parameters", ()):
        if not _parameter_can_be_invalid(parameter):
            continue
        name = parameter["name"]
        if parameter.get("in") != "path" and parameter.get("required"):
            return example_body(Invalid(f"{name}: Field required", field=name))
        kind = parameter.get("schema", {}).get("type")
        message = _NOT_OF_TYPE.get(str(kind), "Input should be valid")
        return example_body(Invalid(f"{name}: {message}", field=name))
    return example_body(Invalid)


def _mentions(value: Any, ref: str) -> bool:
    if isinstance(value, dict):
        return value.get("$ref") == ref or any(_mentions(v, ref) for v in value.values())
    if isinstance(value, list):
        return any(_mentions(v, ref) for v in value)
    return False


def _ensure_error_body(spec: dict[str, Any]) -> None:
    schemas = spec.setdefault("components", {}).setdefault("schemas", {})
    if "ErrorBody" not in schemas:
        schema = ErrorBody.model_json_schema(ref_template=_REF + "{model}")
        schemas.update(schema.pop("$defs", {}))
        schemas["ErrorBody"] = schema


def document_validation_errors(spec: dict[str, Any]) -> None:
    """List a 422 with the service's error body on exactly the operations that can answer one.

    An operation that :func:`can_be_invalid` gets a 422 with an :class:`app.errors.ErrorBody`
    and an example naming its first input that can be invalid, unless its router declared
    one itself (``responses(Invalid(...))``, kept as declared).  FastAPI's 422 is removed
    from every other operation, and its ``HTTPValidationError`` schemas from the document.

    Parameters
    ----------
    spec
        The app's OpenAPI document, changed in place.
    """
    for item in spec.get("paths", {}).values():
        for operation in item.values():
            if not isinstance(operation, dict) or "responses" not in operation:
                continue
            responses = operation["responses"]
            declared = "422" in responses and not _mentions(responses["422"], _FASTAPI_422["$ref"])
            if declared:
                continue
            responses.pop("422", None)
            if can_be_invalid(operation):
                _ensure_error_body(spec)
                responses["422"] = {
                    "description": Invalid.description,
                    "content": {
                        "application/json": {
                            "schema": {"$ref": _REF + "ErrorBody"},
                            "example": _example(operation),
                        }
                    },
                }
    schemas = spec.get("components", {}).get("schemas", {})
    if not _mentions(spec.get("paths", {}), _FASTAPI_422["$ref"]):
        for name in _FASTAPI_SCHEMAS:
            schemas.pop(name, None)
