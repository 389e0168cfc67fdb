"""``/v1/vehicles/{vehicle_id}/observations``."""

from __future__ import annotations

from fastapi import APIRouter

from app.deps import RuntimeDep, SessionDep, VehicleDep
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
def post_observations(
    vehicle_id: str,
    body: BatchCreate,
    vehicle: VehicleDep,
    session: SessionDep,
    runtime: RuntimeDep,
) -> BatchAck:
    """Report a batch of observations (the vehicle's own token).

    Applied whole or not at all; a retry with the same `seq` and body is acknowledged again and
    counted once, the same `seq` with a different body is 409.
    """
    return service.ingest(SqlStore(session, runtime.networks), runtime, vehicle.id, body)
