"""``/v1/network``."""

from __future__ import annotations

from fastapi import APIRouter

from app.deps import AdminDep, ReaderDep, ReadStoreDep, RuntimeDep, StoreDep
from app.errors import Forbidden, Invalid, TooLarge, Unauthorized, Unavailable, responses
from app.network import service
from app.network.schemas import NetworkCreate, NetworkPublic
from app.routing import JsonRoute

router = APIRouter(prefix="/v1/network", tags=["network"], route_class=JsonRoute)


@router.get(
    "",
    summary="Read the current network",
    response_model=NetworkPublic,
    responses=responses(Unauthorized),
)
def read_network(_reader: ReaderDep, store: ReadStoreDep) -> NetworkPublic:
    """The current network."""
    return service.public(store.network_row())


@router.put(
    "",
    summary="Load a network (admin)",
    response_model=NetworkPublic,
    responses=responses(
        Unauthorized,
        Forbidden,
        TooLarge,
        Unavailable,
        Invalid(
            "network is not strongly connected: node 'n00' cannot reach node 'n02'", field="network"
        ),
    ),
)
def load_network(
    body: NetworkCreate, _admin: AdminDep, store: StoreDep, runtime: RuntimeDep
) -> NetworkPublic:
    """Load a network (admin): validated by the engine, it replaces the current one.

    Posteriors are kept per network, so the new one starts from the prior; every vehicle is
    unplaced until it reports a node of the new network.
    """
    return service.public(service.load_network(store, runtime.settings, body))
