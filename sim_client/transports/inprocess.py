"""The dispatcher in this process: the service's own logic on in-memory storage.

Every call goes through the same service functions the HTTP endpoints call
(:func:`app.vehicles.service.register`, :func:`app.observations.service.ingest`,
:class:`app.dispatching.service.Dispatcher`) with the same request and response schemas; only
HTTP is skipped and the store is :class:`app.store.memory.MemoryStores`.
"""

from __future__ import annotations

from collections.abc import Callable, Mapping
from dataclasses import dataclass
from typing import Any

from app.dispatching.service import Dispatcher
from app.engine import PLANNERS, Network
from app.observability import Metrics
from app.observations.schemas import BatchCreate
from app.observations.service import ingest
from app.settings import PlannerName, Settings
from app.store.memory import MemoryStores
from app.vehicles.service import register

__all__ = ["InProcessTransport"]

Json = dict[str, Any]


@dataclass
class _Context:
    settings: Settings
    metrics: Metrics
    stores: MemoryStores


class InProcessTransport:
    """A :class:`sim_client.transport.Transport` running the dispatcher in process.

    Parameters
    ----------
    network_data : mapping
        The network (nodes and links), as ``PUT /v1/network`` takes it.
    planner : {"chance_constrained", "expected_value", "sensing", "oracle"}
        The ride-hailing planner; "oracle" needs `true_counts`.
    eta : float, default 0.9
        Chance-constrained risk threshold.
    horizon_s : float, default 300.0
        Planning horizon in seconds of event time.
    route_links : int, default 5
        Links per exploration route.
    true_counts : callable, optional
        ``true_counts(horizon) -> {node id: customers}``, the oracle's knowledge.
    settings : dict, optional
        Any other :class:`app.settings.Settings` field (priors, limits).

    Raises
    ------
    ValueError
        If `planner` is unknown, "oracle" is asked for without `true_counts` (or
        `true_counts` with another planner), or the network or a setting is invalid.

    Examples
    --------
    >>> from app.scenarios import paper_campus_network_data
    >>> t = InProcessTransport(paper_campus_network_data(), planner="expected_value")
    >>> vid = t.register("s1")
    >>> t.assignment(vid)["kind"]
    'idle'
    """

    def __init__(
        self,
        network_data: Mapping[str, Any],
        *,
        planner: str = "chance_constrained",
        eta: float = 0.9,
        horizon_s: float = 300.0,
        route_links: int = 5,
        true_counts: Callable[[int], dict[str, int]] | None = None,
        settings: Mapping[str, Any] | None = None,
    ) -> None:
        if planner not in PLANNERS:
            raise ValueError(f"planner must be one of {PLANNERS}, got {planner!r}")
        if (planner == "oracle") != (true_counts is not None):
            raise ValueError("true_counts is required by, and only used by, planner='oracle'")
        configured: PlannerName = "expected_value" if planner == "oracle" else planner
        fixed = {"planner", "eta", "horizon_s", "route_links", "database_url", "admin_token"}
        clash = sorted(fixed & set(settings or {}))
        if clash:
            raise ValueError(f"settings: give {clash} as arguments, not in settings")
        self._settings = Settings(
            database_url="sqlite://",
            admin_token="in-process",
            planner=configured,
            eta=eta,
            horizon_s=horizon_s,
            route_links=route_links,
            **dict(settings or {}),
        )
        self._data = {"nodes": list(network_data["nodes"]), "links": list(network_data["links"])}
        self._name = str(network_data.get("name", "network"))
        net = Network.from_dict(self._data, route_links=route_links)
        self._ctx = _Context(self._settings, Metrics(), MemoryStores(net))
        self._dispatcher = Dispatcher(self._ctx, true_counts=true_counts)
        self._versions: dict[str, int] = {}
        self._registered = 0

    def network(self) -> Json:
        """The network, shaped as ``GET /v1/network`` returns it."""
        return {
            "id": 1,
            "name": self._name,
            "n_nodes": len(self._data["nodes"]),
            "n_links": len(self._data["links"]),
            **self._data,
        }

    def register(self, name: str) -> str:
        """Register a shuttle; returns its id."""
        # Ids in registration order, so that a seed replays the same episode.
        self._registered += 1
        with self._ctx.stores.write() as store:
            return register(store, name, vehicle_id=f"v{self._registered:06d}").id

    def report(self, vehicle_id: str, batch: Json) -> Json:
        """Accept one batch, validated by the service's schema and rules."""
        body = BatchCreate.model_validate(batch)
        with self._ctx.stores.write() as store:
            return ingest(store, self._ctx, vehicle_id, body).model_dump()

    def assignment(self, vehicle_id: str) -> Json:
        """The vehicle's current order."""
        current = self._dispatcher.refresh()
        with self._ctx.stores.read() as store:
            out = self._dispatcher.assignment(store, current, vehicle_id).model_dump()
        self._versions[vehicle_id] = out["version"]
        return out

    def pushed(self) -> list[Json]:
        """Every assignment whose version changed since it was last returned."""
        current = self._dispatcher.refresh()
        with self._ctx.stores.read() as store:
            changed = self._dispatcher.assignments(store, current, known=self._versions)
        for a in changed:
            self._versions[a.vehicle_id] = a.version
        return [a.model_dump() for a in changed]

    def plan(self) -> Json:
        """The current horizon's plan."""
        current = self._dispatcher.refresh(assign=False)
        with self._ctx.stores.read() as store:
            return self._dispatcher.plan(store, current).model_dump()

    def node_posteriors(self) -> list[Json]:
        """Every node's posterior."""
        with self._ctx.stores.read() as store:
            return [p.model_dump() for p in self._dispatcher.node_posteriors(store)]

    def close(self) -> None:
        """Nothing to release: the storage is garbage-collected with the transport."""
