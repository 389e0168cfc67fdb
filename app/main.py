"""The dispatcher service: ``create_app(settings)`` builds everything at start-up."""

from __future__ import annotations

import gc
import logging
from collections.abc import AsyncIterator
from contextlib import asynccontextmanager
from typing import Any

from fastapi import FastAPI
from fastapi.responses import PlainTextResponse, RedirectResponse
from prometheus_client import CONTENT_TYPE_LATEST, generate_latest

from app import migrate
from app.dashboard.endpoints import page_router as dashboard_page_router
from app.dashboard.endpoints import router as dashboard_router
from app.dispatching.endpoints import router as dispatch_router
from app.docs_assets.endpoints import router as docs_router
from app.errors import install_error_handlers
from app.network.endpoints import router as network_router
from app.network.service import load_network
from app.observability import BodyLimitMiddleware, MetricsMiddleware
from app.observations.endpoints import router as observations_router
from app.observations.rebuild import rebuild, resum_forgetting
from app.openapi_access import document_validation_errors, open_the_reads
from app.runtime import Runtime
from app.scenarios import paper_campus_network_data
from app.settings import Settings
from app.store.log import LogStore
from app.streams.endpoints import router as streams_router
from app.vehicles.endpoints import router as vehicles_router

__all__ = ["SERVERS", "create_app"]

log = logging.getLogger("hailfleet")

SERVERS = [
    {
        "url": "/",
        "description": "this service: relative to where the document was read from (a client "
        "generator's base URL is the service's origin, e.g. that of `hailfleet serve`)",
    }
]
"""The OpenAPI document's ``servers``.  Relative, so that the committed document holds for
every deployment; behind a proxy that mounts the service under a path (uvicorn's
``--root-path``), FastAPI lists that path first when it serves the document."""

_METRICS_EXAMPLE = """\
# HELP hailfleet_requests_total HTTP requests
# TYPE hailfleet_requests_total counter
hailfleet_requests_total{method="GET",route="/v1/plan",status="200"} 12.0
# HELP hailfleet_observations_ingested_total Observations accepted
# TYPE hailfleet_observations_ingested_total counter
hailfleet_observations_ingested_total 4.0
"""


def _load_default_network(runtime: Runtime) -> None:
    """Load the default network into a database that has none, once however many replicas
    start together."""
    with runtime.stores.write() as store:
        # Locked (the state row on PostgreSQL; SQLite's write transactions are exclusive): a
        # replica starting at the same time waits, then finds the network loaded.
        store.state(for_update=True)
        if not store.has_network():
            data = paper_campus_network_data(runtime.settings.network_seed)
            load_network(store, runtime.settings, {**data, "name": "paper-campus"})
            log.info("loaded the default paper-campus network")


def _sum_node_window_time(runtime: Runtime) -> None:
    """After migration 0007 on a database with a log: sum the nodes' watched time from it
    (``rebuild`` with ``fix``: only what differs from the log is written, and only that column
    and its forgetting sums should), once however many replicas start together."""
    s = runtime.settings
    with runtime.stores.write() as store:
        replay = LogStore(store.session, s.route_links)
        if replay.node_window_time(for_update=True):
            return
        result = rebuild(replay, s.horizon_s, fix=True, half_life_s=s.half_life_s)
        replay.set_node_window_time()
        log.info(
            "summed the nodes' watched time from %d logged batches (%d rows differed)",
            result.batches,
            len(result.differences),
        )


def _sync_forgetting(runtime: Runtime) -> None:
    """Sum the forgetting sums again if they were kept for another half-life (or none)."""
    s = runtime.settings
    with runtime.stores.write() as store:
        replay = LogStore(store.session, s.route_links)
        # Locked: replicas starting together take turns, and the later finds the work done.
        stored = replay.half_life(for_update=True)
        if stored != s.half_life_s:
            batches = resum_forgetting(replay, s.horizon_s, s.half_life_s)
            log.info(
                "forgetting sums resummed from %d logged batches for half-life %s (were %s)",
                batches,
                s.half_life_s,
                stored,
            )


def create_app(settings: Settings | None = None, *, migrate_on_start: bool = True) -> FastAPI:
    """The FastAPI application for `settings` (read from the environment when omitted)."""
    settings = settings or Settings()
    runtime = Runtime.create(settings)
    metrics = runtime.metrics

    @asynccontextmanager
    async def lifespan(_app: FastAPI) -> AsyncIterator[None]:
        if migrate_on_start:
            migrate.upgrade(settings.database_url)
        _load_default_network(runtime)
        _sum_node_window_time(runtime)
        _sync_forgetting(runtime)
        # Everything built so far lives as long as the process: out of the cyclic collector's
        # reach, a full collection no longer walks it (it took ~100 ms, a latency spike
        # every few seconds under load).
        gc.collect()
        gc.freeze()
        if "admin_token" not in settings.model_fields_set:
            log.warning(
                "HAILFLEET_ADMIN_TOKEN is not set; this process's admin token is %s",
                settings.admin_token.get_secret_value(),
            )
        yield
        runtime.stores.dispose()

    app = FastAPI(
        title="Hailfleet dispatcher",
        version="0.1.0",
        description=(
            "Learns where hailing customers appear from what shuttles' sensors see, and tells "
            "each shuttle where to wait and where to drive. Two WebSockets push changes: "
            "`/v1/vehicles/{vehicle_id}/assignments` (a vehicle's orders) and `/v1/stream` "
            "(posteriors and plan, for dashboards); see docs/integration.md."
        ),
        servers=[dict(server) for server in SERVERS],
        # Served by app.docs_assets from the package itself (no CDN): they work offline.
        docs_url=None,
        redoc_url=None,
        lifespan=lifespan,
    )
    app.state.runtime = runtime

    def openapi() -> dict[str, Any]:
        if app.openapi_schema is None:
            spec = FastAPI.openapi(app)  # builds and keeps app.openapi_schema
            document_validation_errors(spec)
            if settings.open_reads:
                open_the_reads(spec, app.routes)
            return spec
        return app.openapi_schema

    app.openapi = openapi  # type: ignore[method-assign]
    install_error_handlers(app)
    app.include_router(observations_router)  # first: routes match in order; the hot path
    app.include_router(network_router)
    app.include_router(vehicles_router)
    app.include_router(dispatch_router)
    app.include_router(streams_router)
    app.include_router(dashboard_router)
    app.include_router(dashboard_page_router)
    app.include_router(docs_router)

    @app.get(
        "/healthz",
        tags=["operations"],
        summary="Liveness",
        responses={200: {"content": {"application/json": {"example": {"status": "ok"}}}}},
    )
    def healthz() -> dict[str, str]:
        """Liveness: the process answers (it reads no database)."""
        return {"status": "ok"}

    @app.get(
        "/metrics",
        tags=["operations"],
        summary="Prometheus metrics",
        response_class=PlainTextResponse,
        responses={200: {"content": {"text/plain": {"example": _METRICS_EXAMPLE}}}},
    )
    def read_metrics() -> PlainTextResponse:
        """Prometheus metrics in the text exposition format: requests by method, route and
        status, their latency, the observations accepted and the time each plan took."""
        return PlainTextResponse(generate_latest(metrics.registry), media_type=CONTENT_TYPE_LATEST)

    @app.get("/", include_in_schema=False)
    def root() -> RedirectResponse:
        return RedirectResponse("/dashboard")

    # The last added runs first: the metrics see every answer, the body limit's too.
    app.add_middleware(BodyLimitMiddleware, max_bytes=settings.max_body_bytes)
    app.add_middleware(MetricsMiddleware, metrics=metrics)
    return app
