"""Assignments, the plan and the posterior reads."""

from __future__ import annotations

from typing import Annotated

from fastapi import APIRouter, Query

from app.deps import ReaderDep, ReadSessionDep, RuntimeDep, VehicleReadDep, WriteGateDep
from app.dispatching import counters
from app.dispatching.schemas import (
    AssignmentPublic,
    CounterPublic,
    ForecastPublic,
    LinkPosteriorPublic,
    NodePosteriorPublic,
    PlanPublic,
)
from app.dispatching.service import Dispatcher
from app.errors import Forbidden, NotFound, Unauthorized, Unavailable, responses
from app.store.sql import SqlStore

router = APIRouter(prefix="/v1", tags=["dispatch"])


@router.get(
    "/vehicles/{vehicle_id}/assignment",
    response_model=AssignmentPublic,
    responses=responses(Unauthorized, Forbidden, NotFound, Unavailable),
)
def read_assignment(
    vehicle_id: str, _turn: WriteGateDep, vehicle: VehicleReadDep, runtime: RuntimeDep
) -> AssignmentPublic:
    """The vehicle's current order: wait at a node, drive a route, or serve."""
    return Dispatcher(runtime).assignment(vehicle.id)


@router.get("/plan", response_model=PlanPublic, responses=responses(Unauthorized, Unavailable))
def read_plan(_turn: WriteGateDep, runtime: RuntimeDep, _reader: ReaderDep) -> PlanPublic:
    """The current horizon's plan (computed if it is not yet)."""
    return Dispatcher(runtime).plan()


@router.get(
    "/posteriors/links", response_model=list[LinkPosteriorPublic], responses=responses(Unauthorized)
)
def read_link_posteriors(
    session: ReadSessionDep, runtime: RuntimeDep, _reader: ReaderDep
) -> list[LinkPosteriorPublic]:
    """Every link's pedestrian-rate posterior."""
    return Dispatcher(runtime).link_posteriors(SqlStore(session, runtime.networks))


@router.get(
    "/posteriors/nodes", response_model=list[NodePosteriorPublic], responses=responses(Unauthorized)
)
def read_node_posteriors(
    session: ReadSessionDep, runtime: RuntimeDep, _reader: ReaderDep
) -> list[NodePosteriorPublic]:
    """Every node's rate and customer-fraction posterior and expected customers per horizon."""
    return Dispatcher(runtime).node_posteriors(SqlStore(session, runtime.networks))


@router.get(
    "/nodes/{node_id}/forecast",
    response_model=ForecastPublic,
    responses=responses(Unauthorized, NotFound),
)
def read_forecast(
    node_id: str,
    session: ReadSessionDep,
    runtime: RuntimeDep,
    _reader: ReaderDep,
    max_count: Annotated[int, Query(ge=0, le=1000)] = 20,
) -> ForecastPublic:
    """The node's predictive distribution of customers over one horizon."""
    return Dispatcher(runtime).forecast(SqlStore(session, runtime.networks), node_id, max_count)


@router.get("/counters", response_model=list[CounterPublic], responses=responses(Unauthorized))
def read_counters(
    session: ReadSessionDep, runtime: RuntimeDep, _reader: ReaderDep
) -> list[CounterPublic]:
    """Hails served per node and horizon."""
    return counters.hails(session, runtime)
