"""Domain errors and the one handler that maps them to HTTP responses.

Services raise these; they carry no HTTP.  :func:`install_error_handlers` maps each class to its
status code, and :func:`responses` lists them for an operation's OpenAPI entry.  Every error
body is an :class:`ErrorBody` whose ``error`` is one of :class:`ErrorCode`.
"""

from __future__ import annotations

from enum import StrEnum
from typing import Any, ClassVar

from fastapi import FastAPI, Request
from fastapi.exceptions import RequestValidationError
from fastapi.responses import JSONResponse
from pydantic import BaseModel, ConfigDict, Field, GetJsonSchemaHandler
from pydantic.json_schema import JsonSchemaValue
from pydantic_core import CoreSchema
from sqlalchemy.exc import TimeoutError as PoolTimeoutError
from starlette.exceptions import HTTPException as StarletteHTTPException

__all__ = [
    "RETRY_AFTER_S",
    "Conflict",
    "DomainError",
    "ErrorBody",
    "ErrorCode",
    "Forbidden",
    "Invalid",
    "NotFound",
    "TooLarge",
    "Unauthorized",
    "Unavailable",
    "example_body",
    "install_error_handlers",
    "responses",
    "status_of",
]


class ErrorCode(StrEnum):
    """What went wrong, for a program to branch on: the ``error`` of every error body.

    ``invalid`` (422) an input is invalid, ``field`` names it; ``not_found`` (404) no such
    resource, or no such path; ``conflict`` (409) conflicts with what was already accepted;
    ``unauthorized`` (401) a missing or wrong bearer token; ``forbidden`` (403) the token may not
    do this; ``too_large`` (413) a body or batch over a limit; ``unavailable`` (503) overloaded,
    retry after ``Retry-After`` seconds; ``bad_request`` (400) a body that cannot be decoded;
    ``method_not_allowed`` (405) the path has no such method; ``error`` any other status.
    """

    INVALID = "invalid"
    NOT_FOUND = "not_found"
    CONFLICT = "conflict"
    UNAUTHORIZED = "unauthorized"
    FORBIDDEN = "forbidden"
    TOO_LARGE = "too_large"
    UNAVAILABLE = "unavailable"
    BAD_REQUEST = "bad_request"
    METHOD_NOT_ALLOWED = "method_not_allowed"
    ERROR = "error"

    @classmethod
    def __get_pydantic_json_schema__(
        cls, core_schema: CoreSchema, handler: GetJsonSchemaHandler
    ) -> JsonSchemaValue:
        """The enum's JSON schema, with an example."""
        schema = handler.resolve_ref_schema(handler(core_schema))
        schema["examples"] = [cls.NOT_FOUND.value]
        return schema


class ErrorBody(BaseModel):
    """What every error response carries."""

    model_config = ConfigDict(
        json_schema_extra={
            "examples": [{"error": "not_found", "message": "no node 'n99'", "field": "node_id"}]
        }
    )

    error: ErrorCode = Field(description="what went wrong, for a program to branch on")
    message: str = Field(description="what went wrong, for a person to read")
    field: str | None = Field(
        None,
        description="the offending input, as the request spells it (`link_counts[0].time`, "
        "`body` for the body as a whole), when one is to blame; else null",
    )


class DomainError(Exception):
    """Base of every error a service may raise."""

    code: ClassVar[ErrorCode] = ErrorCode.ERROR
    description: ClassVar[str] = "Error"
    example: ClassVar[tuple[str, str | None]] = ("something went wrong", None)
    """A typical ``(message, field)``, for the OpenAPI document."""

    def __init__(self, message: str, *, field: str | None = None) -> None:
        super().__init__(message)
        self.message = message
        self.field = field


class Invalid(DomainError):
    code = ErrorCode.INVALID
    description = "The input is invalid; `field` names the offending field"
    example = ("body: Field required", "body")


class NotFound(DomainError):
    code = ErrorCode.NOT_FOUND
    description = "No such resource"
    example = ("no vehicle 'v3c9a1f02b7d4'", "vehicle_id")


class Conflict(DomainError):
    code = ErrorCode.CONFLICT
    description = "Conflicts with what was already accepted"
    example = ("batch 41 was already accepted with a different body", "seq")


class Unauthorized(DomainError):
    code = ErrorCode.UNAUTHORIZED
    description = "Missing or wrong bearer token"
    example = ("wrong token", None)


class Forbidden(DomainError):
    code = ErrorCode.FORBIDDEN
    description = "The token may not act on this resource"
    example = ("a vehicle's token may not do this; it needs the admin token", None)


class TooLarge(DomainError):
    code = ErrorCode.TOO_LARGE
    description = "The request is too large"
    example = ("request body over 2000000 bytes", "body")


class Unavailable(DomainError):
    code = ErrorCode.UNAVAILABLE
    description = (
        "Overloaded: the request waited too long for the database and was not carried out; "
        "retry after `Retry-After` seconds"
    )
    example = ("the service is overloaded: no turn at the database writer in 10.0 s", None)


_STATUS: dict[type[DomainError], int] = {
    Invalid: 422,
    NotFound: 404,
    Conflict: 409,
    Unauthorized: 401,
    Forbidden: 403,
    TooLarge: 413,
    Unavailable: 503,
}
RETRY_AFTER_S = 1
"""What a 503's ``Retry-After`` header asks a client to wait, in seconds."""


def status_of(error: DomainError) -> int:
    """The HTTP status of a domain error."""
    for cls in type(error).__mro__:
        if cls in _STATUS:
            return _STATUS[cls]
    return 400


def responses(*errors: type[DomainError] | DomainError) -> dict[int | str, dict[str, Any]]:
    """OpenAPI ``responses`` entries for the errors an operation may return.

    Parameters
    ----------
    *errors
        Each a :class:`DomainError` class, documented with the class's example body, or an
        instance, documented with its own message and field as the example.  A 422 need not be
        given: :func:`app.openapi_access.document_validation_errors` lists it on exactly the
        operations that take an input that can be invalid (give :class:`Invalid` for an
        example of the operation's own).

    Returns
    -------
    dict
        ``{status: {"model": ErrorBody, "description": ..., "content": ...}}``, the content
        holding the example body.

    Examples
    --------
    >>> listed = responses(Unauthorized, NotFound("no node 'n99'", field="node_id"))
    >>> sorted(listed), listed[401]["description"]
    ([401, 404], 'Missing or wrong bearer token')
    >>> listed[404]["content"]["application/json"]["example"]["message"]
    "no node 'n99'"
    """
    out: dict[int | str, dict[str, Any]] = {}
    for error in errors:
        cls = error if isinstance(error, type) else type(error)
        out[_STATUS[cls]] = {
            "model": ErrorBody,
            "description": cls.description,
            "content": {"application/json": {"example": example_body(error)}},
        }
    return out


def example_body(error: type[DomainError] | DomainError) -> dict[str, Any]:
    """The error body of `error`: an instance's own, or a typical one of a class.

    >>> example_body(NotFound)
    {'error': 'not_found', 'message': "no vehicle 'v3c9a1f02b7d4'", 'field': 'vehicle_id'}
    """
    if isinstance(error, type):
        message, field = error.example
        return _body(error.code, message, field)
    return _body(error.code, error.message, error.field)


def _body(code: str, message: str, field: str | None) -> dict[str, Any]:
    return ErrorBody(error=ErrorCode(code), message=message, field=field).model_dump(mode="json")


async def _domain_handler(_request: Request, exc: Exception) -> JSONResponse:
    assert isinstance(exc, DomainError)
    headers: dict[str, str] | None = None
    if isinstance(exc, Unauthorized):
        headers = {"WWW-Authenticate": "Bearer"}
    elif isinstance(exc, Unavailable):
        headers = {"Retry-After": str(RETRY_AFTER_S)}
    return JSONResponse(
        _body(exc.code, exc.message, exc.field), status_code=status_of(exc), headers=headers
    )


async def _pool_timeout_handler(request: Request, exc: Exception) -> JSONResponse:
    """No database connection came free within the pool's timeout: overloaded, not broken."""
    assert isinstance(exc, PoolTimeoutError)
    return await _domain_handler(
        request, Unavailable("no database connection came free in time; retry later")
    )


async def _validation_handler(_request: Request, exc: Exception) -> JSONResponse:
    assert isinstance(exc, RequestValidationError)
    errors = exc.errors()
    first = errors[0] if errors else {"loc": (), "msg": "invalid request"}
    loc = tuple(first.get("loc", ()))
    # A body that is not JSON, or not an object at all, is the body's fault.
    if first.get("type") == "json_invalid":
        field: str | None = "body"
    else:
        field = _field_path(loc) or (str(loc[0]) if loc else None)
    message = "; ".join(_describe(e) for e in errors[:5])
    return JSONResponse(_body(Invalid.code, message, field), status_code=422)


def _field_path(loc: tuple[Any, ...]) -> str:
    """A validation error's location as the services spell fields: ``link_counts[0].time``
    (list positions in brackets), without the request part (``body``, ``query``, ``path``)."""
    path = ""
    for part in loc[1:] if loc and loc[0] in ("body", "query", "path") else loc:
        path += f"[{part}]" if isinstance(part, int) else f".{part}" if path else str(part)
    return path


def _describe(error: Any) -> str:
    if error.get("type") == "json_invalid":
        at = error.get("loc", ())[-1:]
        detail = (error.get("ctx") or {}).get("error", "")
        return f"body: malformed JSON at character {at[0] if at else 0}: {detail}".rstrip(": ")
    where = _field_path(tuple(error.get("loc", ()))) or "body"
    return f"{where}: {error.get('msg')}"


_HTTP_CODES = {
    400: ErrorCode.BAD_REQUEST,
    404: ErrorCode.NOT_FOUND,
    405: ErrorCode.METHOD_NOT_ALLOWED,
    413: ErrorCode.TOO_LARGE,
}


async def _http_handler(_request: Request, exc: Exception) -> JSONResponse:
    """Errors the framework raises itself (unknown path or method, unparsable body)."""
    assert isinstance(exc, StarletteHTTPException)
    code = _HTTP_CODES.get(exc.status_code, ErrorCode.ERROR)
    # FastAPI's 400 is a body it cannot decode (e.g. JSON that is not UTF-8); 413 is its size.
    field = "body" if exc.status_code in (400, 413) else None
    return JSONResponse(
        _body(code, str(exc.detail), field), status_code=exc.status_code, headers=exc.headers
    )


def install_error_handlers(app: FastAPI) -> None:
    """Map domain errors, request validation errors and framework HTTP errors to JSON bodies.

    A database pool timeout is answered as :class:`Unavailable` (503).
    """
    app.add_exception_handler(DomainError, _domain_handler)
    app.add_exception_handler(PoolTimeoutError, _pool_timeout_handler)
    app.add_exception_handler(RequestValidationError, _validation_handler)
    app.add_exception_handler(StarletteHTTPException, _http_handler)
