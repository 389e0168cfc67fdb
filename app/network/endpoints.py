"""``/v1/network``."""

from __future__ import annotations

from fastapi import APIRouter

from app.deps import AdminDep, ReaderDep, ReadStoreDep, RuntimeDep, StoreDep
from app.errors import Forbidden, TooLarge, Unauthorized, Unavailable, responses
from app.network import service
from app.network.schemas import NetworkCreate, NetworkPublic
from app.routing import JsonRoute

router = APIRouter(prefix="/v1/network", tags=["network"], route_class=JsonRoute)


@router.get("", response_model=NetworkPublic, responses=responses(Unauthorized))
def read_network(_reader: ReaderDep, store: ReadStoreDep) -> NetworkPublic:
    """The current network."""
    return service.public(store.network_row())


@router.put(
    "",
    response_model=NetworkPublic,
    responses=responses(Unauthorized, Forbidden, TooLarge, Unavailable),
)
def load_network(
    body: NetworkCreate, _admin: AdminDep, store: StoreDep, runtime: RuntimeDep
) -> NetworkPublic:
    """Load a network (admin): validated by the engine, it replaces the current one."""
    return service.public(service.load_network(store, runtime.settings, body))
