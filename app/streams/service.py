"""What the change streams read: synchronous database work, run in the thread pool.

Both WebSockets learn of changes by polling the one ``service_state`` row: its ``revision`` is
bumped by every accepted batch and every assignment change, in the same transaction, so it works
across worker processes with no broker.  :class:`StateWatcher` polls it at most once per interval
for all the connections of a process; a connection recomputes its message only when the row
changed, in the thread pool, and serializes it there too.
"""

from __future__ import annotations

import math
import threading
import time
from collections.abc import Sequence
from typing import Literal

from pydantic import BaseModel
from starlette.concurrency import run_in_threadpool

from app.dispatching.schemas import LinkPosteriorPublic, NodePosteriorPublic, PlanPublic
from app.dispatching.service import Current, Dispatcher
from app.errors import DomainError
from app.runtime import Runtime
from app.store import StateRow

__all__ = [
    "BEARER_PROTOCOL",
    "DashboardMessage",
    "StateWatcher",
    "assignment_key",
    "assignment_message",
    "bearer_token",
    "dashboard_message",
    "read_state",
    "reader_refusal",
    "vehicle_refusal",
]


# -- the service state --------------------------------------------------------------------


def assignment_key(state: StateRow, horizon_s: float) -> tuple[int, int, int, int]:
    """What every assignment change moves: the fleet, its assignment, the horizon.

    Assignments are recomputed (and their versions bumped) only when the fleet changed since
    they were made or the clock entered a new horizon, and recomputing records both in the
    ``service_state`` row; so while this key stands still no vehicle's order can have changed,
    even though the revision moves with every batch.
    """
    return (
        state.fleet_revision,
        state.assigned_revision,
        state.assigned_horizon,
        math.floor(state.clock / horizon_s),
    )


def read_state(runtime: Runtime) -> StateRow:
    """The service state now (one primary-key read in a read-only transaction)."""
    with runtime.stores.read() as store:
        return store.state()


class StateWatcher:
    """The service state of one process, read at most about once per `interval` seconds.

    Every stream connection asks for it on each tick; a value younger than `interval` is
    answered on the event loop without touching the database, an older one is re-read in the
    thread pool (once: concurrent askers wait for that read and share it).  Holds no
    event-loop primitives, so one watcher serves any number of event loops.
    """

    def __init__(self, runtime: Runtime, interval: float) -> None:
        self.runtime = runtime
        self.interval = interval
        self._lock = threading.Lock()
        self._value: StateRow | None = None
        self._read_at = -math.inf

    def _fresh(self) -> StateRow | None:
        if time.monotonic() - self._read_at < self.interval:
            return self._value
        return None

    def poll(self) -> StateRow:
        """The state, re-read unless another thread just did (blocking: thread pool only)."""
        with self._lock:
            value = self._fresh()
            if value is None:
                value = read_state(self.runtime)
                self._value, self._read_at = value, time.monotonic()
            return value

    async def current(self) -> StateRow:
        """The state as of at most about `interval` seconds ago."""
        value = self._fresh()
        if value is not None:
            return value
        return await run_in_threadpool(self.poll)


# -- authentication -----------------------------------------------------------------------


BEARER_PROTOCOL = "hailfleet.bearer"
"""The WebSocket subprotocol that carries a token: a browser, which cannot set headers, offers
``[BEARER_PROTOCOL, token]`` and the service accepts it with ``BEARER_PROTOCOL``."""


def bearer_token(
    authorization: str | None, protocols: Sequence[str] = (), query_token: str | None = None
) -> str | None:
    """The token of an ``Authorization: Bearer`` header, else of the bearer subprotocol, else
    of the ``token`` query parameter.

    >>> bearer_token("Bearer abc"), bearer_token(None, [BEARER_PROTOCOL, "xyz"])
    ('abc', 'xyz')
    >>> bearer_token(None, query_token="q"), bearer_token("Basic a", query_token="q")
    ('q', None)
    """
    if authorization:
        scheme, _, credentials = authorization.strip().partition(" ")
        if scheme.lower() == "bearer" and credentials.strip():
            return credentials.strip()
        return None
    if len(protocols) >= 2 and protocols[0] == BEARER_PROTOCOL and protocols[1]:
        return protocols[1]
    return query_token or None


def vehicle_refusal(runtime: Runtime, vehicle_id: str, token: str | None) -> DomainError | None:
    """Why `token` may not follow `vehicle_id`'s assignments (``None``: it may).

    Only the vehicle's own token will do, as for ``GET /v1/vehicles/{id}/assignment``; the
    errors are the REST ones (:func:`app.auth.refusal`).
    """
    return runtime.refusal(token, "vehicle", vehicle_id)


def reader_refusal(runtime: Runtime, token: str | None) -> DomainError | None:
    """Why `token` may not read (``None``: it may), as for the REST reads."""
    return runtime.refusal(token, "read")


# -- messages -----------------------------------------------------------------------------


def assignment_message(runtime: Runtime, current: Current, vehicle_id: str) -> str:
    """The vehicle's current order as JSON text, the ``GET /v1/vehicles/{id}/assignment`` body.

    `current` comes from :func:`app.deps.up_to_date`, as for the GET (the horizon planned if
    nobody had, the fleet reassigned if it changed); only reads.  `NotFound` if the vehicle is
    gone.
    """
    dispatcher = Dispatcher(runtime)
    with runtime.stores.read() as store:
        return dispatcher.assignment(store, current, vehicle_id).model_dump_json()


class DashboardMessage(BaseModel):
    """A ``/v1/stream`` message: the plan and every posterior, as their GETs return them."""

    type: Literal["snapshot", "update"]
    revision: int
    clock: float
    plan: PlanPublic
    nodes: list[NodePosteriorPublic]
    links: list[LinkPosteriorPublic]


def dashboard_message(
    runtime: Runtime,
    current: Current,
    kind: Literal["snapshot", "update"],
    *,
    attempts: int = 3,
) -> tuple[int, str]:
    """The plan and posteriors now, and the revision they reflect, as JSON text; only reads.

    `current` is the plan from :func:`app.deps.up_to_date`.  The plan is looked up in a
    transaction of its own, so the revision is read before and after: when they differ,
    something happened in between and it is read again.  After `attempts` the earlier revision
    is reported, which the content reflects at least, so the caller's next poll sends the rest.
    """
    dispatcher = Dispatcher(runtime)
    before = read_state(runtime).revision
    for attempt in range(attempts):
        current = dispatcher.fresh(assign=False) or current
        with runtime.stores.read() as store:
            state = store.state()
            plan = dispatcher.plan(store, current)
            nodes = dispatcher.node_posteriors(store)
            links = dispatcher.link_posteriors(store)
        if state.revision == before or attempt == attempts - 1:
            break
        before = state.revision
    message = DashboardMessage(
        type=kind, revision=before, clock=state.clock, plan=plan, nodes=nodes, links=links
    )
    return before, message.model_dump_json()
