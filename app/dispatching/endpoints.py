"""Assignments, the plan and the posterior reads."""

from __future__ import annotations

from typing import Annotated

from fastapi import APIRouter, Path, Query

from app.deps import (
    CredentialsDep,
    PlanDep,
    ReaderDep,
    ReadStoreDep,
    RuntimeDep,
    vehicle_assignment,
)
from app.dispatching import counters
from app.dispatching.schemas import (
    ASSIGNMENT_EXAMPLES,
    AssignmentPublic,
    CounterPublic,
    ForecastPublic,
    LinkPosteriorPublic,
    NodePosteriorPublic,
    PlanPublic,
)
from app.dispatching.service import Dispatcher
from app.errors import Forbidden, Invalid, NotFound, Unauthorized, Unavailable, responses

router = APIRouter(prefix="/v1", tags=["dispatch"])

# The reads that plan declare authentication, then CurrentDep or PlanDep (which take a turn at
# the write gate only when something must be brought up to date), and their store last: its
# transaction begins after that.


@router.get(
    "/vehicles/{vehicle_id}/assignment",
    summary="Read a vehicle's order",
    response_model=AssignmentPublic,
    responses={
        200: {"content": {"application/json": {"examples": ASSIGNMENT_EXAMPLES}}},
        **responses(Unauthorized, Forbidden, NotFound, Unavailable),
    },
)
async def read_assignment(
    vehicle_id: str,
    credentials: CredentialsDep,
    runtime: RuntimeDep,
) -> AssignmentPublic:
    """The vehicle's current order (its own token): wait at a node, drive a route, or serve.

    The plan and the orders are brought up to date first. The same order is pushed on the
    WebSocket `/v1/vehicles/{vehicle_id}/assignments` whenever it changes.
    """
    return await vehicle_assignment(runtime, vehicle_id, credentials)


@router.get(
    "/plan",
    summary="Read the current plan",
    response_model=PlanPublic,
    responses=responses(Unauthorized, Unavailable),
)
def read_plan(
    _reader: ReaderDep,
    current: PlanDep,
    store: ReadStoreDep,
    runtime: RuntimeDep,
) -> PlanPublic:
    """The current horizon's plan (computed if it is not yet)."""
    return Dispatcher(runtime).plan(store, current)


@router.get(
    "/posteriors/links",
    summary="Read the links' posteriors",
    response_model=list[LinkPosteriorPublic],
    responses=responses(Unauthorized),
)
def read_link_posteriors(
    _reader: ReaderDep, store: ReadStoreDep, runtime: RuntimeDep
) -> list[LinkPosteriorPublic]:
    """Every link's pedestrian-rate posterior."""
    return Dispatcher(runtime).link_posteriors(store)


@router.get(
    "/posteriors/nodes",
    summary="Read the nodes' posteriors",
    response_model=list[NodePosteriorPublic],
    responses=responses(Unauthorized),
)
def read_node_posteriors(
    _reader: ReaderDep, store: ReadStoreDep, runtime: RuntimeDep
) -> list[NodePosteriorPublic]:
    """Every node's rate and customer-fraction posterior and expected customers per horizon."""
    return Dispatcher(runtime).node_posteriors(store)


@router.get(
    "/nodes/{node_id}/forecast",
    summary="Forecast a node's customers",
    response_model=ForecastPublic,
    responses=responses(
        Unauthorized,
        NotFound("no node 'n99'", field="node_id"),
        Invalid("max_count: Input should be less than or equal to 1000", field="max_count"),
    ),
)
def read_forecast(
    node_id: Annotated[str, Path(description="a node id of the network", examples=["n00"])],
    _reader: ReaderDep,
    store: ReadStoreDep,
    runtime: RuntimeDep,
    max_count: Annotated[
        int,
        Query(ge=0, le=1000, description="the pmf and cdf cover 0 .. max_count", examples=[20]),
    ] = 20,
) -> ForecastPublic:
    """The node's predictive distribution of customers over one horizon."""
    return Dispatcher(runtime).forecast(store, node_id, max_count)


@router.get(
    "/counters",
    summary="Read the hails served",
    response_model=list[CounterPublic],
    responses=responses(Unauthorized),
)
def read_counters(_reader: ReaderDep, store: ReadStoreDep) -> list[CounterPublic]:
    """Hails served on the current network per node and planning horizon, by horizon then
    node."""
    return counters.hails(store)
