"""``/v1/vehicles/{vehicle_id}/observations``."""

from __future__ import annotations

from fastapi import APIRouter, Request, Response

from app.deps import CredentialsDep, as_vehicle, reassign_soon, runtime_of
from app.errors import (
    Conflict,
    Forbidden,
    Invalid,
    NotFound,
    TooLarge,
    Unauthorized,
    Unavailable,
    responses,
)
from app.observations import service
from app.observations.schemas import BATCH_EXAMPLES, BatchAck, BatchCreate
from app.routing import DirectRoute
from app.store import IngestView, Store

router = APIRouter(prefix="/v1/vehicles", tags=["observations"], route_class=DirectRoute)


@router.post(
    "/{vehicle_id}/observations",
    summary="Report a batch of observations",
    response_model=BatchAck,
    responses=responses(
        Unauthorized,
        Forbidden,
        NotFound,
        Conflict,
        TooLarge,
        Unavailable,
        Invalid("link_counts[0].link: unknown link 'n00->n99'", field="link_counts[0].link"),
    ),
    openapi_extra={"requestBody": {"content": {"application/json": {"examples": BATCH_EXAMPLES}}}},
)
async def post_observations(
    vehicle_id: str,
    body: BatchCreate,
    request: Request,
    credentials: CredentialsDep,
) -> Response:
    """Report a batch of observations (the vehicle's own token).

    Applied whole or not at all; a retry with the same `seq` and body is acknowledged again and
    counted once, the same `seq` with a different body is 409.
    """
    # The hot path of the service: no runtime dependency to solve, and the acknowledgement is
    # serialized once here (``response_model`` documents it) rather than validated again.
    runtime = runtime_of(request)

    # Logged as sent (the body was validated from these bytes; Starlette keeps them) when it
    # is UTF-8 text; else (e.g. UTF-16, which json.loads takes) as its canonical JSON.  UTF-8
    # JSON never holds a NUL byte; UTF-16 and UTF-32 without a byte order mark can pass for
    # UTF-8 full of them, which PostgreSQL's text refuses.
    raw = await request.body()
    try:
        text: str | None = None if b"\x00" in raw else raw.decode()
    except UnicodeDecodeError:
        text = None

    vacated: list[bool] = []

    def work(store: Store, vid: str, view: IngestView) -> BatchAck:
        vacated.clear()  # a group that failed is tried again, batch by batch
        return service.ingest(
            store,
            runtime,
            vid,
            body,
            text=text,
            view=view,
            on_slot_vacated=lambda: vacated.append(True),
        )

    ack = await as_vehicle(runtime, vehicle_id, credentials, work)
    if not ack.duplicate:  # counted once committed (a group's commit can still fail)
        runtime.metrics.observations.inc(ack.observations)
    if vacated:
        reassign_soon(runtime)
    return Response(ack.model_dump_json(), media_type="application/json")
