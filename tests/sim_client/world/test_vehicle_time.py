"""How the fleet spent its time: ``EpisodeResult.vehicle_s`` against the trace and the batches."""

from __future__ import annotations

import dataclasses
import functools
import itertools
import json
from typing import Any

import numpy as np
import pytest

from app.engine import Network
from sim_client.transports.inprocess import InProcessTransport
from sim_client.world import EpisodeResult, World, paper_campus_scenario
from tests.sim_client.world.fakes import ScriptedTransport
from tests.sim_client.world.test_world import SURPRISES

SCENARIO = paper_campus_scenario()
ORIGINS = [r.origin for r in SCENARIO.routes if r.customer_fraction > 0]
ACTIVITIES = ("waiting", "exploring", "serving", "idle")
REL = 1e-12

Json = dict[str, Any]


class _Standing(ScriptedTransport):
    """Gives vehicle ``i`` the order ``standing[i]`` (default ``idle``) once and keeps it.

    A vehicle whose route is driven gets ``idle``; ``plan()`` gives no orders.
    """

    standing: dict[int, Json]

    def _refresh(self, vid: str) -> None:
        order = self.orders.get(vid)
        if order is None:
            self._set(vid, **self.standing.get(self.ids.index(vid), {"kind": "idle"}))
        elif order["kind"] == "route" and self.last_link.get(vid) == order["route"][-1]:
            self._set(vid, "idle")

    def plan(self) -> Json:
        return {"vehicles": {}}


def _standing(
    seed: int, standing: dict[int, Json], *, until: float | None = None
) -> tuple[World, _Standing, EpisodeResult]:
    world = World(SCENARIO, rng=np.random.default_rng(seed))
    transport = _Standing(world.network)
    transport.standing = standing
    result = world.run(transport, until=until)
    return world, transport, result


SCRIPTED: list[tuple[int, float | None, Json]] = [
    (3, None, {"waits": {0: ORIGINS[0]}, "surprises": SURPRISES}),
    (4, 450.0, {"waits": {0: ORIGINS[0], 1: ORIGINS[1], 2: ORIGINS[2]}}),
    (5, None, {}),
]
EPISODES = [*range(len(SCRIPTED)), "service"]


@functools.cache
def _episode(which: int | str) -> tuple[World, EpisodeResult]:
    """One of the `SCRIPTED` episodes, or 15 minutes against the service in process."""
    if which == "service":
        world = World(SCENARIO, rng=np.random.default_rng(6))
        service = InProcessTransport(
            SCENARIO.network_data,
            planner="expected_value",
            horizon_s=SCENARIO.horizon_s,
            route_links=SCENARIO.route_links,
        )
        return world, world.run(service, until=900.0)
    assert isinstance(which, int)
    seed, until, fake = SCRIPTED[which]
    world = World(SCENARIO, rng=np.random.default_rng(seed))
    return world, world.run(ScriptedTransport(world.network, **fake), until=until)


def _scan(world: World) -> dict[str, float]:
    """The split recomputed vehicle by vehicle, from each one's change points."""
    out = dict.fromkeys(ACTIVITIES, 0.0)
    for vehicle in range(world.scenario.n_vehicles):
        changes: list[tuple[float, str]] = [(0.0, "idle")]
        for t, kind, v, *rest in world.trace:
            if v != vehicle:
                continue
            if kind == "order":
                changes.append((t, {"wait": "waiting", "route": "exploring"}.get(rest[0], "idle")))
            elif kind == "pickup":
                changes.append((t, "serving"))
            elif kind == "dropoff":
                changes.append((t, "idle"))
        changes.append((world.end_time, ""))
        for (t0, activity), (t1, _) in itertools.pairwise(changes):
            out[activity] += t1 - t0
    return out


def _serving_from_batches(transport: ScriptedTransport, end: float) -> float:
    """Pickup to drop-off, per vehicle, as the reports told the dispatcher."""
    total = 0.0
    picked: dict[str, float] = {}
    for vid, b in transport.batches:
        for d in b["dropoffs"]:
            total += d["time"] - picked.pop(vid)
        for p in b["pickups"]:
            picked[vid] = p["time"]
    return total + sum(end - t for t in picked.values())


@pytest.mark.parametrize("episode", EPISODES)
def test_the_activities_add_up_to_the_fleet_time(episode: int | str) -> None:
    world, result = _episode(episode)
    assert tuple(result.vehicle_s) == ACTIVITIES
    assert all(s >= 0.0 for s in result.vehicle_s.values())
    fleet_s = world.scenario.n_vehicles * world.end_time
    assert sum(result.vehicle_s.values()) == pytest.approx(fleet_s, rel=REL)


@pytest.mark.parametrize("episode", EPISODES)
def test_the_activities_match_a_scan_of_the_trace(episode: int | str) -> None:
    world, result = _episode(episode)
    expected = _scan(world)
    assert result.vehicle_s == pytest.approx(expected, rel=REL)
    kinds = {rest[0] for _, kind, _, *rest in world.trace if kind == "order"}
    if {"wait", "route"} <= kinds:
        assert result.vehicle_s["waiting"] > 0 and result.vehicle_s["exploring"] > 0
    if result.served:
        assert result.vehicle_s["serving"] > 0


def test_one_route_one_wait_and_idlers_without_customers() -> None:
    scenario = dataclasses.replace(SCENARIO, routes=())
    world = World(scenario, rng=np.random.default_rng(0))
    net: Network = world.network
    start = net.node_index(world.start_nodes[0])
    first = int(net.out_links(start)[0])
    second = int(net.out_links(int(net.link_destination[first]))[0])
    route = [net.link_ids[first], net.link_ids[second]]
    elsewhere = next(n for n in net.node_ids if n != world.start_nodes[1])
    transport = _Standing(world.network)
    transport.standing = {
        0: {"kind": "route", "route": route},
        1: {"kind": "wait", "node": elsewhere},
    }
    result = world.run(transport, until=600.0)
    end = world.end_time
    driven = float(net.link_time[first]) + float(net.link_time[second])
    assert result.customers == 0
    assert result.vehicle_s == pytest.approx(
        {
            "waiting": end,
            "exploring": driven,
            "serving": 0.0,
            "idle": (scenario.n_vehicles - 1) * end - driven,
        },
        rel=REL,
    )


def test_a_fleet_that_only_waits_at_the_origins_never_explores_nor_idles() -> None:
    standing = {i: {"kind": "wait", "node": ORIGINS[i % len(ORIGINS)]} for i in range(5)}
    world, transport, result = _standing(1, standing, until=1200.0)
    serving = _serving_from_batches(transport, world.end_time)
    assert result.served > 0 and serving > 0
    assert result.vehicle_s["exploring"] == 0.0
    assert result.vehicle_s["idle"] == 0.0
    assert result.vehicle_s["serving"] == pytest.approx(serving, rel=REL)
    fleet_s = SCENARIO.n_vehicles * world.end_time
    assert result.vehicle_s["waiting"] == pytest.approx(fleet_s - serving, rel=REL)


def test_an_idle_fleet_only_idles_and_serves() -> None:
    world, transport, result = _standing(6, {})
    serving = _serving_from_batches(transport, world.end_time)
    assert result.served > 0 and serving > 0
    assert result.vehicle_s["waiting"] == result.vehicle_s["exploring"] == 0.0
    assert result.vehicle_s["serving"] == pytest.approx(serving, rel=REL)
    fleet_s = SCENARIO.n_vehicles * world.end_time
    assert result.vehicle_s["idle"] == pytest.approx(fleet_s - serving, rel=REL)


def test_the_activities_are_plain_json() -> None:
    _, result = _episode(1)
    data = json.loads(json.dumps(result.to_dict()))
    assert data["vehicle_s"] == result.vehicle_s
