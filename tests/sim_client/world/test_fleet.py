"""The fleet's protocol on a small grid, against a hand-driven dispatcher."""

from __future__ import annotations

import copy
from typing import Any

import pytest

from app.engine import grid_network
from app.observations.schemas import BatchCreate
from sim_client.world._events import EventQueue
from sim_client.world._fleet import P_CUSTOMER, Fleet
from sim_client.world._pedestrians import Customer, PedestrianField
from sim_client.world._vehicle import Phase

NET = grid_network(2, 3)
WAIT_S = 60.0

Json = dict[str, Any]


class _Dispatcher:
    """Every vehicle's order is ``idle`` until :meth:`order` gives it another one."""

    def __init__(self) -> None:
        self.ids: list[str] = []
        self.orders: dict[str, Json] = {}
        self.batches: list[tuple[str, Json]] = []
        self._pushes: list[Json] = []

    def network(self) -> Json:
        return NET.to_dict()

    def register(self, name: str) -> str:
        vid = f"veh-{len(self.ids)}"
        self.ids.append(vid)
        self.orders[vid] = {"vehicle_id": vid, "kind": "idle", "version": 1}
        return vid

    def report(self, vehicle_id: str, batch: Json) -> Json:
        BatchCreate.model_validate(batch)
        self.batches.append((vehicle_id, copy.deepcopy(batch)))
        return {"seq": batch["seq"], "duplicate": False, "observations": 0, "clock": 0.0}

    def assignment(self, vehicle_id: str) -> Json:
        return dict(self.orders[vehicle_id])

    def pushed(self) -> list[Json]:
        out, self._pushes = self._pushes, []
        return out

    def plan(self) -> Json:
        return {"vehicles": {}}

    def node_posteriors(self) -> list[Json]:
        return []

    def close(self) -> None:
        return None

    def order(self, vid: str, **order: Any) -> None:
        version = self.orders[vid]["version"] + 1
        self.orders[vid] = {"vehicle_id": vid, "version": version, **order}
        self._pushes.append(dict(self.orders[vid]))

    def of(self, vid: str) -> list[Json]:
        return [b for v, b in self.batches if v == vid]


def _fleet(starts: tuple[int, ...] = (0, 4)) -> tuple[Fleet, _Dispatcher, EventQueue, list[Any]]:
    dispatcher = _Dispatcher()
    queue = EventQueue()
    trace: list[Any] = []
    field = PedestrianField(NET, (), duration_s=600.0, wait_s=WAIT_S, rngs=())
    fleet = Fleet(
        dispatcher,
        queue,
        network=NET,
        field=field,
        starts=starts,
        wait_s=WAIT_S,
        trace=trace,
    )
    queue.schedule(0.0, 1, fleet.begin)
    return fleet, dispatcher, queue, trace


def test_idle_vehicles_report_at_the_start_and_every_minute() -> None:
    fleet, dispatcher, queue, _ = _fleet()
    assert dispatcher.ids == [v.id for v in fleet.vehicles] == ["veh-0", "veh-1"]
    queue.run_until(125.0)
    for v, node in zip(fleet.vehicles, ("r0c0", "r1c1"), strict=True):
        batches = dispatcher.of(v.id)
        assert [(b["seq"], b["event_time"]) for b in batches] == [
            (1, 0.0),  # the first status
            (2, 0.0),  # the idle order's fresh status
            (3, 60.0),
            (4, 120.0),
        ]
        assert all(b["status"] == {**b["status"], "node": node, "state": "free"} for b in batches)
        windows = [(o["time"], o["window_s"]) for b in batches for o in b["node_observations"]]
        assert windows == [(60.0, 60.0), (120.0, 60.0)]
        assert v.phase is Phase.WAITING
    # Each vehicle asks at t = 0, and again after the idle order's fresh status.
    assert fleet.counts["reports"] == 8 and fleet.counts["assignment_requests"] == 4


def test_a_customer_is_served_at_once_and_driven_to_their_destination() -> None:
    fleet, dispatcher, queue, trace = _fleet()
    c = Customer(index=0, route=0, node=0, destination=NET.node_index("r1c2"), time=30.0)
    queue.schedule(30.0, P_CUSTOMER, fleet.customer_arrives, c)
    queue.run_until(200.0)
    assert c.outcome == "served" and c.vehicle == 0
    hailed = dispatcher.of("veh-0")[2]
    assert hailed["event_time"] == 30.0
    assert hailed["pickups"] == [{"node": "r0c0", "time": 30.0}]
    assert [(o["window_s"], o["time"]) for o in hailed["node_observations"]] == [(30.0, 30.0)]
    assert hailed["status"]["state"] == "serving"
    drive = sum(float(NET.link_time[link]) for link in NET.route(0, c.destination))
    (dropped,) = [b for b in dispatcher.of("veh-0") if b["dropoffs"]]
    assert dropped["dropoffs"] == [{"node": "r1c2", "time": pytest.approx(30.0 + drive)}]
    assert dropped["status"]["state"] == "free"
    assert [k for _, k, v, *_ in trace if v == 0 and k in ("pickup", "dropoff")] == [
        "pickup",
        "dropoff",
    ]
    assert fleet.counts["dropoffs"] == 1
    assert fleet.counts["link_traversals"] == len(NET.route(0, c.destination))


def test_an_order_to_leave_cancels_the_waiting_vehicles_heartbeat() -> None:
    fleet, dispatcher, queue, _ = _fleet()
    link = NET.link_index("r0c0->r0c1")
    queue.run_until(5.0)
    dispatcher.order("veh-0", kind="route", route=["r0c0->r0c1"])
    queue.schedule(10.0, 2, fleet.handle_pushes)
    queue.run_until(200.0)
    arrive = 10.0 + float(NET.link_time[link])
    batches = dispatcher.of("veh-0")
    # 0, 0: start and idle; 10: the departure's observation; then the arrival, and heartbeats
    # a minute apart from it: none at 60 s, the old wait's.
    assert [b["event_time"] for b in batches] == pytest.approx(
        [0.0, 0.0, 10.0, arrive, arrive + 60.0, arrive + 120.0, arrive + 180.0]
    )
    assert batches[2]["node_observations"][0]["window_s"] == 10.0
    assert [c["link"] for c in batches[3]["link_counts"]] == ["r0c0->r0c1"]
    assert batches[3]["status"]["node"] == "r0c1"


def test_the_clock_batch_has_no_status() -> None:
    fleet, dispatcher, queue, _ = _fleet()
    queue.run_until(0.0)
    fleet.advance_clock()
    last = dispatcher.of("veh-0")[-1]
    assert "status" not in last and last["seq"] == 3
