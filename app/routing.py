"""A route class for hot path operations: parameters bound directly, body parsed once.

FastAPI solves an operation's dependencies and validates its body through generic machinery
(JSON decoded to Python objects, then validated) on every request; for the service's hottest
operation, a shuttle's observation batch, that machinery costs more than the work.
:class:`DirectRoute` keeps the operation an ordinary FastAPI route (its OpenAPI entry, its
error handlers, its middleware) but binds the few kinds of parameter such an operation takes
itself, and validates a valid body straight from its bytes with pydantic-core.  Anything it
refuses is refused exactly as FastAPI refuses it: invalid bodies get the same validation
errors, by decoding and validating them FastAPI's way once the fast parse has failed.

:class:`JsonRoute` is the ordinary route for the service's other operations with a body: both
refuse JSON that :func:`json.loads` takes but a strict reader would not (:func:`refuse_loose_json`).
"""

from __future__ import annotations

import email.message
import inspect
import json
import typing
from collections.abc import Awaitable, Callable, Coroutine
from typing import Any

from fastapi import params
from fastapi.exceptions import RequestValidationError
from fastapi.routing import APIRoute
from fastapi.security import HTTPBearer
from pydantic import BaseModel, ValidationError
from starlette.exceptions import HTTPException
from starlette.requests import ClientDisconnect, Request
from starlette.responses import Response

__all__ = ["DirectRoute", "JsonRoute", "refuse_loose_json", "refuse_non_json"]

Binder = Callable[[Request], Awaitable[Any]]
_UNPARSABLE = "There was an error parsing the body"  # FastAPI's 400 detail


class DirectRoute(APIRoute):
    """An :class:`fastapi.routing.APIRoute` whose handler binds the endpoint's parameters itself.

    The endpoint must be an ``async def`` returning a :class:`starlette.responses.Response`
    (no response model validation runs; ``response_model`` still documents it), and each of
    its parameters one of:

    * a path parameter (annotated ``str``, named as in the path);
    * the JSON body, annotated with a pydantic model: refused as :class:`JsonRoute` refuses
      loose JSON (a key twice, ``NaN``), then validated from the raw bytes when it is valid;
      otherwise the request fails with FastAPI's own errors (422, or 400 for a body
      that is not UTF-8), for a missing or non-JSON content type too;
    * :class:`starlette.requests.Request`;
    * ``Annotated[..., Depends(bearer)]`` with an :class:`fastapi.security.HTTPBearer`
      instance: its credentials, or whatever the scheme itself does without them.

    Anything else is a :class:`TypeError` when the route is made.  Use it through
    ``APIRouter(route_class=DirectRoute)`` or ``@router.post(..., route_class_override=...)``.
    """

    def get_route_handler(self) -> Callable[[Request], Coroutine[Any, Any, Response]]:
        endpoint = self.endpoint
        if not inspect.iscoroutinefunction(endpoint):
            raise TypeError(f"{endpoint.__qualname__}: a DirectRoute endpoint must be async")
        binders = _binders(endpoint, self.param_convertors)

        async def handler(request: Request) -> Response:
            kwargs = {name: await bind(request) for name, bind in binders.items()}
            response = await endpoint(**kwargs)
            if not isinstance(response, Response):
                raise TypeError(f"{endpoint.__qualname__} must return a Response")
            return response

        return handler


def _binders(endpoint: Callable[..., Any], path_params: dict[str, Any]) -> dict[str, Binder]:
    hints = typing.get_type_hints(endpoint, include_extras=True)
    binders: dict[str, Binder] = {}
    for name in inspect.signature(endpoint).parameters:
        hint = hints.get(name)
        where = f"{endpoint.__qualname__}({name})"
        if hint is Request:
            binders[name] = _request
        elif name in path_params and hint is str:
            binders[name] = _path_param(name)
        elif isinstance(hint, type) and issubclass(hint, BaseModel):
            binders[name] = _json_body(hint)
        elif typing.get_origin(hint) is typing.Annotated:
            scheme = _bearer_scheme(hint)
            if scheme is None:
                raise TypeError(f"{where}: only an HTTPBearer dependency can be bound")
            binders[name] = scheme
        else:
            raise TypeError(f"{where}: {hint!r} is not a parameter a DirectRoute binds")
    return binders


async def _request(request: Request) -> Request:
    return request


def _path_param(name: str) -> Binder:
    async def bind(request: Request) -> str:
        value: str = request.path_params[name]
        return value

    return bind


def _bearer_scheme(hint: Any) -> HTTPBearer | None:
    for extra in hint.__metadata__:
        if isinstance(extra, params.Depends) and isinstance(extra.dependency, HTTPBearer):
            return extra.dependency
    return None


def _json_body(model: type[BaseModel]) -> Binder:
    async def bind(request: Request) -> BaseModel:
        body = await _body(request)
        content_type = request.headers.get("content-type")
        if body:
            refuse_non_json(content_type)
        if body and _is_json(content_type):
            refuse_loose_json(body)
            try:
                return model.model_validate_json(body)
            except ValidationError:
                pass  # parsed again below, to refuse it with the errors FastAPI would give
        return _as_fastapi_would(model, body, content_type)

    return bind


async def _body(request: Request) -> bytes:
    try:
        return await request.body()
    except ClientDisconnect as error:  # as FastAPI answers it (to nobody)
        raise HTTPException(status_code=400, detail=_UNPARSABLE) from error


def _is_json(content_type: str | None) -> bool:
    if content_type == "application/json":
        return True
    if not content_type:
        return False
    message = email.message.Message()
    message["content-type"] = content_type
    subtype = message.get_content_subtype()
    return message.get_content_maintype() == "application" and (
        subtype == "json" or subtype.endswith("+json")
    )


def _as_fastapi_would(model: type[BaseModel], body: bytes, content_type: str | None) -> BaseModel:
    """`body` validated as FastAPI validates it (``fastapi.routing.get_request_handler``):
    decoded with :func:`json.loads` when its content type is JSON, else left as bytes (which
    no model accepts), then validated as Python data; its errors raised as FastAPI's."""
    if not body:
        missing = [{"type": "missing", "loc": ("body",), "msg": "Field required", "input": None}]
        raise RequestValidationError(missing, body=None)
    value = body
    if _is_json(content_type):
        try:
            value = json.loads(body)
        except json.JSONDecodeError as error:
            decode = {
                "type": "json_invalid",
                "loc": ("body", error.pos),
                "msg": "JSON decode error",
                "input": {},
                "ctx": {"error": error.msg},
            }
            raise RequestValidationError([decode], body=error.doc) from error
        except Exception as error:  # not UTF-8, nested too deep for json.loads, ...
            raise HTTPException(status_code=400, detail=_UNPARSABLE) from error
    try:
        return model.model_validate(value, from_attributes=True)
    except ValidationError as error:
        errors = [
            {**e, "loc": ("body", *e.get("loc", ()))} for e in error.errors(include_url=False)
        ]
        raise RequestValidationError(errors, body=value) from error


class JsonRoute(APIRoute):
    """An :class:`fastapi.routing.APIRoute` whose JSON body must be strict JSON.

    Before FastAPI decodes a JSON body, :func:`refuse_loose_json` refuses what
    :func:`json.loads` would let through: a key twice in one object (the last would win) and
    ``NaN`` or ``Infinity``.  Every operation of the service that takes a body is one of these
    or a :class:`DirectRoute` (which makes the same check).
    """

    def get_route_handler(self) -> Callable[[Request], Coroutine[Any, Any, Response]]:
        handler = super().get_route_handler()
        if self.body_field is None:
            return handler

        async def strict(request: Request) -> Response:
            body = await _body(request)  # Starlette keeps it for FastAPI's own read
            if body:
                refuse_non_json(request.headers.get("content-type"))
                refuse_loose_json(body)
            return await handler(request)

        return strict


def refuse_non_json(content_type: str | None) -> None:
    """Refuse a body whose ``Content-Type`` is not JSON, saying so (422, field ``body``).

    Without it FastAPI validates the raw bytes, and the message ("Input should be a valid
    dictionary") does not mention the header.

    >>> refuse_non_json("application/json; charset=utf-8")
    >>> try:
    ...     refuse_non_json(None)
    ... except RequestValidationError as error:
    ...     print(error.errors()[0]["msg"])
    send the body as JSON, with Content-Type: application/json (got none)
    """
    if _is_json(content_type):
        return
    got = "none" if not content_type else repr(content_type)
    msg = f"send the body as JSON, with Content-Type: application/json (got {got})"
    error = {"type": "content_type", "loc": ("body",), "msg": msg, "input": None}
    raise RequestValidationError([error], body=None)


class _Pairs(list[tuple[str, Any]]):
    """An object's members in document order (duplicates kept)."""


class _NonFinite(str):
    """``NaN``, ``Infinity`` or ``-Infinity`` where a number should be."""


def _checked_object(pairs: list[tuple[str, Any]]) -> dict[str, Any]:
    members = dict(pairs)
    if len(members) != len(pairs):
        raise _Loose
    return members


def _non_finite(constant: str) -> Any:
    raise _Loose


class _Loose(Exception):
    pass


_STRICT_DECODER = json.JSONDecoder(object_pairs_hook=_checked_object, parse_constant=_non_finite)
_LOCATING_DECODER = json.JSONDecoder(object_pairs_hook=_Pairs, parse_constant=_NonFinite)


def refuse_loose_json(body: bytes) -> None:
    """Refuse a JSON body that holds a key twice in one object, ``NaN`` or an infinity.

    :func:`json.loads` takes all three (the last of two keys wins), so a proxy or a log that
    reads the first key would see another request than the service.  A body that is not JSON
    at all is let through, for the caller's parser to refuse as it does.

    Raises
    ------
    fastapi.exceptions.RequestValidationError
        Its location names the first offending member in document order, e.g.
        ``("body", "link_counts", 0, "pedestrians")``.

    Examples
    --------
    >>> refuse_loose_json(b'{"seq": 1, "event_time": 2.5}')
    >>> try:
    ...     refuse_loose_json(b'{"seq": 5, "seq": 1}')
    ... except RequestValidationError as error:
    ...     print(error.errors()[0]["loc"], error.errors()[0]["type"])
    ('body', 'seq') duplicate_key
    """
    try:
        _STRICT_DECODER.decode(_text(body))
        return
    except _Loose:
        pass
    except Exception:  # not JSON (or not text): the caller's parser says why
        return
    try:
        tree = _LOCATING_DECODER.decode(_text(body))
    except Exception:  # loose early, malformed later: malformed it is
        return
    found = _first_loose(tree, ())
    assert found is not None, "the two decoders disagree"
    loc, kind, msg = found
    error = {"type": kind, "loc": ("body", *loc), "msg": msg, "input": None}
    raise RequestValidationError([error], body=None)


def _text(body: bytes) -> str:
    # As json.loads decodes bytes (UTF-8, or UTF-16/32 by their first bytes).
    return body.decode(json.detect_encoding(body), "surrogatepass")


_Found = tuple[tuple[str | int, ...], str, str]


def _first_loose(value: Any, path: tuple[str | int, ...]) -> _Found | None:
    """The location, error type and message of the first loose member, in document order."""
    if isinstance(value, _NonFinite):
        return path, "finite_number", f"{value} is not a JSON number; send a finite number"
    if isinstance(value, _Pairs):
        seen: set[str] = set()
        for key, member in value:
            if key in seen:
                return (*path, key), "duplicate_key", "appears twice in one object; send it once"
            seen.add(key)
            found = _first_loose(member, (*path, key))
            if found is not None:
                return found
    elif isinstance(value, list):
        for i, item in enumerate(value):
            found = _first_loose(item, (*path, i))
            if found is not None:
                return found
    return None
