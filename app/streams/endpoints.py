"""WebSockets that push changes (WebSockets are not part of the OpenAPI document).

``/v1/vehicles/{vehicle_id}/assignments``
    The vehicle's own token.  On connect, the current order, exactly the body of
    ``GET /v1/vehicles/{vehicle_id}/assignment``; then the order again whenever it changes
    (its ``version`` or ``horizon``, or anything when a new network restarted the versions).

``/v1/stream``
    For dashboards; needs a token as the REST reads do (any admin, viewer or vehicle token;
    none with ``open_reads`` on).  On connect ``{"type": "snapshot", "revision", "clock",
    "plan", "nodes", "links"}`` (the bodies of ``GET /v1/plan``, ``/v1/posteriors/nodes`` and
    ``/v1/posteriors/links``); then ``{"type": "update", ...}`` with the same fields whenever the
    service's revision moved, at most one message per poll interval (0.2 s).

A token comes as ``Authorization: Bearer <token>``; a browser, which cannot set headers, offers
the subprotocols ``["hailfleet.bearer", <token>]`` (accepted as ``hailfleet.bearer``); the
``?token=<token>`` query parameter is still read, for older clients (it ends up in proxies'
logs).  A refused connection is accepted, then closed with ``4000 + `` the REST status and the
REST message as its reason: 4401 no token or an unknown one, 4403 a token that may not (another
vehicle's, the viewer's or the admin's on a vehicle's stream), 4404 no such vehicle (also when
it is gone later).  Messages from the client are ignored.  All database and serialization work
runs in the thread pool (:mod:`app.streams.service`); a message is computed from the plan and
assignments brought up to date as for the REST reads (:func:`app.deps.up_to_date`: a turn at the
write gate only when something must be written, none while another worker's plan is awaited).
"""

from __future__ import annotations

import contextlib
import time
from collections.abc import Awaitable, Callable
from typing import Literal

import anyio
from fastapi import APIRouter, WebSocket
from starlette.concurrency import run_in_threadpool
from starlette.websockets import WebSocketDisconnect

from app.deps import up_to_date
from app.errors import DomainError, NotFound, status_of
from app.runtime import Runtime
from app.streams import service

__all__ = ["POLL_INTERVAL_S", "RECHECK_S", "close_code", "router"]

POLL_INTERVAL_S = 0.2
"""How often a connection looks at the service state (and so at most 5 messages a second)."""
RECHECK_S = 5.0
"""A vehicle's order is recomputed on every assignment change; on other changes (batches that
moved neither the fleet nor the horizon) at most this often, as a safety net."""

router = APIRouter(prefix="/v1", tags=["streams"])


def _runtime(websocket: WebSocket) -> Runtime:
    runtime: Runtime = websocket.app.state.runtime
    return runtime


def _watcher(websocket: WebSocket) -> service.StateWatcher:
    state = websocket.app.state
    watcher: service.StateWatcher | None = getattr(state, "stream_watcher", None)
    if watcher is None:
        watcher = state.stream_watcher = service.StateWatcher(_runtime(websocket), POLL_INTERVAL_S)
    return watcher


def _protocols(websocket: WebSocket) -> list[str]:
    offered = websocket.headers.get("sec-websocket-protocol", "")
    return [p.strip() for p in offered.split(",") if p.strip()]


def _token(websocket: WebSocket) -> str | None:
    return service.bearer_token(
        websocket.headers.get("authorization"),
        _protocols(websocket),
        websocket.query_params.get("token"),
    )


async def _accept(websocket: WebSocket) -> None:
    """Accept, with the bearer subprotocol if the client offered it (a browser insists)."""
    offered = _protocols(websocket)
    chosen = service.BEARER_PROTOCOL if service.BEARER_PROTOCOL in offered[:1] else None
    await websocket.accept(subprotocol=chosen)


def close_code(error: DomainError) -> int:
    """The close code of a refusal: 4000 plus its REST status (4401, 4403, 4404)."""
    return 4000 + status_of(error)


def _reason(text: str) -> str:
    """`text` cut to the 123 bytes a close frame's reason may hold."""
    return text.encode()[:123].decode(errors="ignore")


async def _assignment_message(runtime: Runtime, vehicle_id: str) -> str:
    current = await up_to_date(runtime, assign=True, bounded=False)
    return await run_in_threadpool(service.assignment_message, runtime, current, vehicle_id)


async def _dashboard_message(
    runtime: Runtime, kind: Literal["snapshot", "update"]
) -> tuple[int, str]:
    current = await up_to_date(runtime, assign=False, bounded=False)
    return await run_in_threadpool(service.dashboard_message, runtime, current, kind)


async def _refuse(websocket: WebSocket, error: DomainError) -> None:
    """Accept, then close with the error's code: every client sees the code and the reason."""
    await _accept(websocket)
    await websocket.close(code=close_code(error), reason=_reason(error.message))


async def _until_disconnect(websocket: WebSocket, push: Callable[[], Awaitable[None]]) -> None:
    """Run `push` until it returns or the client goes away, whichever comes first."""

    async def listen(scope: anyio.CancelScope) -> None:
        while (await websocket.receive())["type"] != "websocket.disconnect":
            pass
        scope.cancel()

    async with anyio.create_task_group() as tg:
        tg.start_soon(listen, tg.cancel_scope)
        with contextlib.suppress(WebSocketDisconnect):  # a send to a client that has gone
            await push()
        tg.cancel_scope.cancel()


@router.websocket("/vehicles/{vehicle_id}/assignments")
async def assignment_stream(websocket: WebSocket, vehicle_id: str) -> None:
    """The vehicle's order on connect, then again whenever it changes."""
    runtime = _runtime(websocket)
    refusal = await run_in_threadpool(
        service.vehicle_refusal, runtime, vehicle_id, _token(websocket)
    )
    if refusal is not None:
        await _refuse(websocket, refusal)
        return
    await _accept(websocket)
    watcher = _watcher(websocket)
    horizon_s = runtime.settings.horizon_s

    async def push() -> None:
        state = await watcher.current()
        try:
            message = await _assignment_message(runtime, vehicle_id)
            await websocket.send_text(message)
            checked_at = time.monotonic()
            while True:
                await anyio.sleep(POLL_INTERVAL_S)
                now = await watcher.current()
                if now.revision <= state.revision:
                    continue
                moved = service.assignment_key(now, horizon_s) != service.assignment_key(
                    state, horizon_s
                )
                if not moved and time.monotonic() - checked_at < RECHECK_S:
                    continue
                state, checked_at = now, time.monotonic()
                new = await _assignment_message(runtime, vehicle_id)
                # Any change, not only of version or horizon: loading a network clears the
                # orders, and versions start again from 1.
                if new != message:
                    message = new
                    await websocket.send_text(message)
        except NotFound as exc:
            await websocket.close(code=close_code(exc), reason=_reason(exc.message))

    await _until_disconnect(websocket, push)


@router.websocket("/stream")
async def dashboard_stream(websocket: WebSocket) -> None:
    """A snapshot of the plan and posteriors on connect, then an update on every revision."""
    runtime = _runtime(websocket)
    refusal = await run_in_threadpool(service.reader_refusal, runtime, _token(websocket))
    if refusal is not None:
        await _refuse(websocket, refusal)
        return
    await _accept(websocket)
    watcher = _watcher(websocket)

    async def push() -> None:
        revision, text = await _dashboard_message(runtime, "snapshot")
        await websocket.send_text(text)
        while True:
            await anyio.sleep(POLL_INTERVAL_S)
            if (await watcher.current()).revision <= revision:
                continue
            revision, text = await _dashboard_message(runtime, "update")
            await websocket.send_text(text)

    await _until_disconnect(websocket, push)
