"""``/dashboard`` (the page and its static files) and the reads only it needs.

The page follows ``/v1/stream`` for the plan and posteriors and reads the fleet's orders and
the hails served from ``/v1/dashboard/...``; see ``app/dashboard/static/dashboard.js``.
"""

from __future__ import annotations

from importlib import resources
from typing import Annotated

from fastapi import APIRouter, Query
from fastapi.responses import Response

from app.dashboard import service
from app.dashboard.schemas import FleetVehiclePublic, HailsPublic
from app.deps import ReaderDep, ReadStoreDep, RuntimeDep
from app.errors import NotFound, Unauthorized, responses

__all__ = ["ASSETS", "page_router", "router"]

ASSETS = {
    "index.html": "text/html; charset=utf-8",
    "dashboard.js": "text/javascript; charset=utf-8",
    "dashboard.css": "text/css; charset=utf-8",
}
"""The page's files (in ``app/dashboard/static``) and their media types."""

router = APIRouter(prefix="/v1/dashboard", tags=["dashboard"])
page_router = APIRouter(include_in_schema=False)


def _asset(name: str) -> Response:
    text = resources.files("app.dashboard").joinpath("static", name).read_bytes()
    return Response(text, media_type=ASSETS[name], headers={"Cache-Control": "no-cache"})


@router.get(
    "/fleet",
    summary="What each shuttle is doing (dashboards)",
    response_model=list[FleetVehiclePublic],
    responses=responses(Unauthorized),
)
def read_fleet_orders(_reader: ReaderDep, store: ReadStoreDep) -> list[FleetVehiclePublic]:
    """Every vehicle's last reported state with its order as last stored, and what the two
    say it is doing (`activity`: driving to its wait node, waiting there, exploring, serving
    or idle), for dashboards."""
    return service.fleet(store)


@router.get(
    "/hails",
    summary="Hails served per horizon (dashboards)",
    response_model=list[HailsPublic],
    responses=responses(Unauthorized),
)
def read_hails(
    _reader: ReaderDep,
    store: ReadStoreDep,
    runtime: RuntimeDep,
    limit: Annotated[
        int, Query(ge=1, le=10_000, description="the most horizons answered, the latest ones")
    ] = 288,
) -> list[HailsPublic]:
    """Hails served per planning horizon, summed over the nodes: every horizon (none served
    too) from the first the service can plan (`HAILFLEET_CLOCK_START_S` over the horizon) to
    the current one, at most the latest `limit`."""
    settings = runtime.settings
    return service.hails_series(
        store, settings.horizon_s, clock_start_s=settings.clock_start_s, limit=limit
    )


@page_router.get("/dashboard")
def dashboard_page() -> Response:
    """The dashboard page."""
    return _asset("index.html")


@page_router.get("/dashboard/{name}")
def dashboard_asset(name: str) -> Response:
    """One of the page's static files."""
    if name not in ASSETS or name == "index.html":
        raise NotFound(f"no dashboard file {name!r}", field="name")
    return _asset(name)
