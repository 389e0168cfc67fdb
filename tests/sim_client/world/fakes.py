"""A small scripted dispatcher for the world's tests: deterministic, no service involved.

It keeps each vehicle's last reported node and state and gives orders by fixed rules:

* a serving vehicle gets ``serve``;
* a free vehicle whose order is done (its last report drove the route's last link, or it has
  no order) gets the ``k``-th
  candidate route of its node, ``k`` counting the routes handed out so far;
* at every ``plan()`` the vehicles listed in ``waits`` (vehicle index -> node id) are sent to
  wait there, and every other free vehicle gets a fresh route from its last reported node,
  which usually does not start where a vehicle mid-link will be;
* ``surprises`` (horizon -> {vehicle index: order}) replaces those plan-time orders with
  arbitrary ones, to exercise unusual but valid orders.
"""

from __future__ import annotations

import copy
from collections.abc import Callable, Mapping
from typing import Any

from app.engine import Network

Json = dict[str, Any]


class ScriptedTransport:
    """Deterministic stand-in for a dispatcher; records every call."""

    def __init__(
        self,
        net: Network,
        *,
        waits: Mapping[int, str] | None = None,
        surprises: Mapping[int, Mapping[int, Json]] | None = None,
        horizon_s: float = 300.0,
        posterior: Callable[[str], tuple[float, float]] | None = None,
        plan_vehicles: Callable[[int], dict[str, int]] | None = None,
    ) -> None:
        self.net = net
        self.waits = dict(waits or {})
        self.surprises = {h: dict(o) for h, o in (surprises or {}).items()}
        self.horizon_s = horizon_s
        self.posterior = posterior
        self.plan_vehicles = plan_vehicles
        self.ids: list[str] = []
        self.node: dict[str, str | None] = {}
        self.state: dict[str, str] = {}
        self.orders: dict[str, Json] = {}
        self.last_link: dict[str, str] = {}
        self.batches: list[tuple[str, Json]] = []
        self.calls: list[tuple[Any, ...]] = []
        self.clock = 0.0
        self._changed: list[str] = []
        self._k = 0
        self.closed = False

    # -- helpers --------------------------------------------------------------------------

    def _set(
        self, vid: str, kind: str, node: str | None = None, route: list[str] | None = None
    ) -> None:
        old = self.orders.get(vid)
        version = 1 if old is None else old["version"] + 1
        h = int(self.clock // self.horizon_s)
        self.orders[vid] = {
            "vehicle_id": vid,
            "horizon": h,
            "horizon_start": h * self.horizon_s,
            "horizon_end": (h + 1) * self.horizon_s,
            "kind": kind,
            "node": node,
            "route": list(route or []),
            "version": version,
        }
        if vid not in self._changed:
            self._changed.append(vid)

    def _new_route(self, vid: str) -> None:
        node = self.node[vid]
        assert node is not None
        n = self.net.node_index(node)
        lo, hi = int(self.net.route_offsets[n]), int(self.net.route_offsets[n + 1])
        links = self.net.routes[lo + self._k % (hi - lo)]
        self._k += 1
        self._set(vid, "route", route=[self.net.link_ids[int(i)] for i in links])

    def _done(self, vid: str) -> bool:
        order = self.orders.get(vid)
        if order is None or order["kind"] in ("idle", "serve"):
            return True
        if order["kind"] == "route":
            if not order["route"]:
                return True
            return bool(self.last_link.get(vid) == order["route"][-1])
        return False

    def _refresh(self, vid: str) -> None:
        if self.node.get(vid) is None:
            if vid not in self.orders:
                self._set(vid, "idle")
            return
        if self.state[vid] == "serving":
            if self.orders.get(vid, {}).get("kind") != "serve":
                self._set(vid, "serve")
        elif self._done(vid):
            self._new_route(vid)

    # -- the protocol ---------------------------------------------------------------------

    def network(self) -> Json:
        self.calls.append(("network",))
        return self.net.to_dict()

    def register(self, name: str) -> str:
        vid = f"veh-{len(self.ids)}"
        self.ids.append(vid)
        self.node[vid] = None
        self.state[vid] = "free"
        self.calls.append(("register", name))
        return vid

    def report(self, vehicle_id: str, batch: Json) -> Json:
        self.batches.append((vehicle_id, copy.deepcopy(batch)))
        self.calls.append(("report", vehicle_id, batch["seq"]))
        self.clock = max(self.clock, batch["event_time"])
        for lc in batch["link_counts"]:
            self.last_link[vehicle_id] = lc["link"]
        status = batch.get("status")
        if status is not None:
            self.node[vehicle_id] = status["node"]
            self.state[vehicle_id] = status["state"]
            self._refresh(vehicle_id)
        return {"seq": batch["seq"], "duplicate": False, "observations": 0, "clock": self.clock}

    def assignment(self, vehicle_id: str) -> Json:
        self.calls.append(("assignment", vehicle_id))
        self._refresh(vehicle_id)
        return copy.deepcopy(self.orders[vehicle_id])

    def pushed(self) -> list[Json]:
        out = [copy.deepcopy(self.orders[vid]) for vid in self._changed]
        self._changed = []
        return out

    def plan(self) -> Json:
        h = int(self.clock // self.horizon_s)
        self.calls.append(("plan", h))
        vehicles: dict[str, int] = {}
        for i, vid in enumerate(self.ids):
            if self.node.get(vid) is None or self.state[vid] == "serving":
                continue
            surprise = self.surprises.get(h, {}).get(i)
            if surprise is not None:
                self._set(vid, **surprise)
            elif i in self.waits:
                self._set(vid, "wait", node=self.waits[i])
                vehicles[self.waits[i]] = vehicles.get(self.waits[i], 0) + 1
            else:
                self._new_route(vid)
        if self.plan_vehicles is not None:
            vehicles = self.plan_vehicles(h)
        return {
            "horizon": h,
            "horizon_start": h * self.horizon_s,
            "horizon_end": (h + 1) * self.horizon_s,
            "planner": "scripted",
            "eta": None,
            "vehicles": vehicles,
            "objective": 0.0,
            "compute_ms": 0.0,
        }

    def node_posteriors(self) -> list[Json]:
        self.calls.append(("node_posteriors",))
        out = []
        for node in self.net.node_ids:
            fraction, rate = self.posterior(node) if self.posterior else (0.5, 1.0 / 60.0)
            out.append({"node": node, "fraction_mean": fraction, "rate_mean": rate})
        return out

    def close(self) -> None:
        self.closed = True
