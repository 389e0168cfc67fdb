"""``/v1/vehicles``."""

from __future__ import annotations

from fastapi import APIRouter

from app.deps import AdminDep, ReaderDep, ReadStoreDep, RuntimeDep
from app.errors import Forbidden, Invalid, TooLarge, Unauthorized, Unavailable, responses
from app.routing import JsonRoute
from app.vehicles import service
from app.vehicles.schemas import VehicleCreate, VehicleCreated, VehiclePublic

router = APIRouter(prefix="/v1/vehicles", tags=["vehicles"], route_class=JsonRoute)


@router.post(
    "",
    status_code=201,
    summary="Register a shuttle (admin)",
    response_model=VehicleCreated,
    responses=responses(
        Unauthorized,
        Forbidden,
        TooLarge,
        Unavailable,
        Invalid("name: String should have at least 1 character", field="name"),
    ),
)
async def register_vehicle(
    body: VehicleCreate, _admin: AdminDep, runtime: RuntimeDep
) -> VehicleCreated:
    """Register a shuttle (admin); returns its id and bearer token."""
    return await runtime.group_commit.run(lambda store: service.register(store, body.name))


@router.get(
    "",
    summary="List the vehicles",
    response_model=list[VehiclePublic],
    responses=responses(Unauthorized),
)
def read_fleet(_reader: ReaderDep, store: ReadStoreDep) -> list[VehiclePublic]:
    """Every vehicle's last reported state, by id."""
    return service.fleet(store)
