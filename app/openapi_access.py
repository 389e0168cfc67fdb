"""The OpenAPI document's security requirements, as the service enforces them.

FastAPI declares bearer auth on every operation whose dependencies use the bearer scheme.  The
reads use it to *accept* a token; with ``open_reads`` on they need none, and the document must
say so, or clients and fuzzers are told something false.
"""

from __future__ import annotations

from collections.abc import Iterable
from typing import Any

from fastapi.dependencies.models import Dependant
from fastapi.routing import APIRoute, iter_route_contexts
from starlette.routing import BaseRoute

from app.deps import require_reader

__all__ = ["open_the_reads"]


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
