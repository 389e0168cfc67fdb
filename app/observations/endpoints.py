"""``/v1/vehicles/{vehicle_id}/observations``."""

from __future__ import annotations

from fastapi import APIRouter
from sqlalchemy.orm import Session

from app.deps import CredentialsDep, RuntimeDep, as_vehicle
from app.errors import (
    Conflict,
    Forbidden,
    NotFound,
    TooLarge,
    Unauthorized,
    Unavailable,
    responses,
)
from app.observations import service
from app.observations.schemas import BatchAck, BatchCreate
from app.store.sql import SqlStore

router = APIRouter(prefix="/v1/vehicles", tags=["observations"])


@router.post(
    "/{vehicle_id}/observations",
    response_model=BatchAck,
    responses=responses(Unauthorized, Forbidden, NotFound, Conflict, TooLarge, Unavailable),
)
async def post_observations(
    vehicle_id: str,
    body: BatchCreate,
    runtime: RuntimeDep,
    credentials: CredentialsDep,
) -> BatchAck:
    """Report a batch of observations (the vehicle's own token).

    Applied whole or not at all; a retry with the same `seq` and body is acknowledged again and
    counted once, the same `seq` with a different body is 409.
    """

    def work(session: Session, vid: str) -> BatchAck:
        return service.ingest(SqlStore(session, runtime.networks), runtime, vid, body)

    return await as_vehicle(runtime, vehicle_id, credentials, work)
