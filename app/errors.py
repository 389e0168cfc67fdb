"""Domain errors and the one handler that maps them to HTTP responses.

Services raise these; they carry no HTTP.  :func:`install_error_handlers` maps each class to its
status code, and :func:`responses` lists them for an operation's OpenAPI entry.
"""

from __future__ import annotations

from typing import Any, ClassVar

from fastapi import FastAPI, Request
from fastapi.exceptions import RequestValidationError
from fastapi.responses import JSONResponse
from pydantic import BaseModel
from sqlalchemy.exc import TimeoutError as PoolTimeoutError
from starlette.exceptions import HTTPException as StarletteHTTPException

__all__ = [
    "RETRY_AFTER_S",
    "Conflict",
    "DomainError",
    "ErrorBody",
    "Forbidden",
    "Invalid",
    "NotFound",
    "TooLarge",
    "Unauthorized",
    "Unavailable",
    "install_error_handlers",
    "responses",
    "status_of",
]


class ErrorBody(BaseModel):
    """What every error response carries."""

    error: str
    message: str
    field: str | None = None


class DomainError(Exception):
    """Base of every error a service may raise."""

    code: ClassVar[str] = "error"
    description: ClassVar[str] = "Error"

    def __init__(self, message: str, *, field: str | None = None) -> None:
        super().__init__(message)
        self.message = message
        self.field = field


class Invalid(DomainError):
    code = "invalid"
    description = "The input is invalid; `field` names the offending field"


class NotFound(DomainError):
    code = "not_found"
    description = "No such resource"


class Conflict(DomainError):
    code = "conflict"
    description = "Conflicts with what was already accepted"


class Unauthorized(DomainError):
    code = "unauthorized"
    description = "Missing or wrong bearer token"


class Forbidden(DomainError):
    code = "forbidden"
    description = "The token may not act on this resource"


class TooLarge(DomainError):
    code = "too_large"
    description = "The request is too large"


class Unavailable(DomainError):
    code = "unavailable"
    description = (
        "Overloaded: the request waited too long for the database and was not carried out; "
        "retry after `Retry-After` seconds"
    )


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


def responses(*errors: type[DomainError]) -> dict[int | str, dict[str, Any]]:
    """OpenAPI ``responses`` entries for the errors an operation may return."""
    out: dict[int | str, dict[str, Any]] = {}
    kinds: tuple[type[DomainError], ...] = (*errors, Invalid)
    for cls in kinds:
        out[_STATUS[cls]] = {"model": ErrorBody, "description": cls.description}
    return out


def _body(code: str, message: str, field: str | None) -> dict[str, Any]:
    return ErrorBody(error=code, message=message, field=field).model_dump()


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


_HTTP_CODES = {400: "bad_request", 404: "not_found", 405: "method_not_allowed", 413: "too_large"}


async def _http_handler(_request: Request, exc: Exception) -> JSONResponse:
    """Errors the framework raises itself (unknown path or method, unparsable body)."""
    assert isinstance(exc, StarletteHTTPException)
    code = _HTTP_CODES.get(exc.status_code, "error")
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
