"""``/v1/vehicles``."""

from __future__ import annotations

from fastapi import APIRouter

from app.deps import AdminDep, ReaderDep, ReadSessionDep, RuntimeDep, SessionDep
from app.errors import TooLarge, Unauthorized, Unavailable, responses
from app.store.sql import SqlStore
from app.vehicles import service
from app.vehicles.schemas import VehicleCreate, VehicleCreated, VehiclePublic

router = APIRouter(prefix="/v1/vehicles", tags=["vehicles"])


@router.post(
    "",
    status_code=201,
    response_model=VehicleCreated,
    responses=responses(Unauthorized, TooLarge, Unavailable),
)
def register_vehicle(
    body: VehicleCreate, _admin: AdminDep, session: SessionDep, runtime: RuntimeDep
) -> VehicleCreated:
    """Register a shuttle (admin); returns its id and bearer token."""
    return service.register(SqlStore(session, runtime.networks), body.name)


@router.get("", response_model=list[VehiclePublic], responses=responses(Unauthorized))
def read_fleet(
    session: ReadSessionDep, runtime: RuntimeDep, _reader: ReaderDep
) -> list[VehiclePublic]:
    """Every vehicle's last reported state."""
    _record, net = runtime.networks.current(session)
    return service.fleet(session, net)
