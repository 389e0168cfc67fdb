"""Node observations: the hail exposure of free vehicles, and one count per node-instant."""

from __future__ import annotations

import itertools
from collections import defaultdict
from typing import Any

import numpy as np
import pytest

from sim_client.transports.inprocess import InProcessTransport
from sim_client.world import World, paper_campus_scenario
from tests.sim_client.world.fakes import ScriptedTransport

SCENARIO = paper_campus_scenario()
ORIGINS = [r.origin for r in SCENARIO.routes if r.customer_fraction > 0]
WAIT_S = SCENARIO.wait_s
EPS = 1e-9

Json = dict[str, Any]


class _Recording(InProcessTransport):
    """The service in process, keeping every batch the fleet sent."""

    batches: list[tuple[str, Json]]

    def report(self, vehicle_id: str, batch: Json) -> Json:
        self.batches.append((vehicle_id, batch))
        return super().report(vehicle_id, batch)


def _in_process(seed: int, planner: str = "expected_value") -> tuple[World, list[tuple[str, Json]]]:
    world = World(SCENARIO, rng=np.random.default_rng(seed))
    transport = _Recording(
        SCENARIO.network_data,
        planner=planner,
        horizon_s=SCENARIO.horizon_s,
        route_links=SCENARIO.route_links,
    )
    transport.batches = []
    world.run(transport)
    return world, transport.batches


def _scripted(seed: int, **fake: Any) -> tuple[World, list[tuple[str, Json]]]:
    world = World(SCENARIO, rng=np.random.default_rng(seed))
    transport = ScriptedTransport(world.network, **fake)
    world.run(transport)
    return world, transport.batches


def _windows(world: World, batches: list[tuple[str, Json]]) -> dict[int, list[tuple[Any, ...]]]:
    """Per node index: ``(start, end, non_customers, vehicle id)`` in reporting order."""
    out: dict[int, list[tuple[Any, ...]]] = defaultdict(list)
    for vid, b in batches:
        for ob in b["node_observations"]:
            end = ob["time"]
            out[world.network.node_index(ob["node"])].append(
                (end - ob["window_s"], end, ob["non_customers"], vid)
            )
    return out


def _union_count(world: World, node: int, windows: list[tuple[Any, ...]]) -> int:
    """Distinct non-customer arrivals at `node` in the union of the windows."""
    merged: list[list[float]] = []
    for start, end, *_ in sorted(windows):
        if merged and start <= merged[-1][1]:
            merged[-1][1] = max(merged[-1][1], end)
        else:
            merged.append([start, end])
    return sum(world._field.node_count(node, s, e) for s, e in merged)


def _assert_each_arrival_counted_once(world: World, batches: list[tuple[str, Json]]) -> int:
    """Windows at a node never overlap; their counts add up to the distinct arrivals in them."""
    reported = 0
    for node, windows in _windows(world, batches).items():
        previous_end = 0.0
        for start, end, count, _ in windows:
            assert end > start
            assert start >= previous_end - EPS, (world.network.node_ids[node], start, previous_end)
            assert count == world._field.node_count(node, start, end)
            previous_end = end
        total = sum(w[2] for w in windows)
        assert total == _union_count(world, node, windows)
        reported += total
    return reported


def _arrivals(batches: list[tuple[str, Json]]) -> list[tuple[Json, bool]]:
    """Every arrival batch with whether its vehicle arrived free (or dropped off there)."""
    state: dict[str, str] = {}
    out = []
    for vid, b in batches:
        if b["link_counts"]:
            out.append((b, state[vid] == "free" or bool(b["dropoffs"])))
        if "status" in b:
            state[vid] = b["status"]["state"]
    return out


@pytest.mark.parametrize("seed", [0, 1, 2])
def test_parked_fleet_counts_each_non_customer_arrival_at_most_once(seed: int) -> None:
    world, batches = _in_process(seed)
    reported = _assert_each_arrival_counted_once(world, batches)
    assert reported > 100


def test_two_vehicles_waiting_at_one_node_share_its_windows() -> None:
    node = ORIGINS[0]
    world, batches = _scripted(2, waits={0: node, 1: node})
    n = world.network.node_index(node)
    windows = _windows(world, batches)[n]
    by = defaultdict(list)
    for w in windows:
        by[w[3]].append(w)
    assert len(by["veh-0"]) >= 10 and len(by["veh-1"]) >= 10
    _assert_each_arrival_counted_once(world, batches)
    # The vehicles take turns: a window often starts where the other vehicle's last one ended.
    handovers = sum(
        1
        for before, after in itertools.pairwise(windows)
        if before[3] != after[3] and after[0] == pytest.approx(before[1], abs=1e-6)
    )
    assert handovers >= 10
    assert sum(w[2] for w in windows) == _union_count(world, n, windows) > 0


def test_a_free_arrival_observes_the_customers_wait_clipped_to_the_watermark() -> None:
    world, batches = _scripted(6, waits={0: ORIGINS[0], 1: ORIGINS[1]})
    net = world.network
    watermark: dict[str, float] = defaultdict(float)
    full = clipped = reached_back = 0
    state: dict[str, str] = {}
    for vid, b in batches:
        t = b["event_time"]
        if b["link_counts"] and (state[vid] == "free" or b["dropoffs"]):
            node = b["status"]["node"]
            start = max(t - WAIT_S, watermark[node])
            if start < t:
                (ob,) = b["node_observations"]
                assert ob["node"] == node
                got = t - ob["window_s"]
                # Where a free vehicle waits at the node, the window reaches back to the end of
                # the node's last reported one (the waiter's open window), not just wait_s.
                back = got < t - WAIT_S - 1e-9
                assert got == pytest.approx(watermark[node] if back else start)
                assert ob["non_customers"] == world._field.node_count(net.node_index(node), got, t)
                full += not back and start == t - WAIT_S
                clipped += not back and start > t - WAIT_S
                reached_back += back
            else:
                assert not b["node_observations"]
        for ob in b["node_observations"]:
            watermark[ob["node"]] = ob["time"]
        if "status" in b:
            state[vid] = b["status"]["state"]
    assert full > 100 and clipped > 5 and reached_back >= 1


@pytest.mark.parametrize("transport", ["scripted", "in_process"])
def test_a_serving_vehicle_makes_no_node_observation(transport: str) -> None:
    if transport == "scripted":
        world, batches = _scripted(4, waits={0: ORIGINS[0], 1: ORIGINS[1], 2: ORIGINS[2]})
    else:
        world, batches = _in_process(1, planner="sensing")
    serving = [b for b, free in _arrivals(batches) if not free]
    assert len(serving) > 10
    assert all(not b["node_observations"] for b in serving)
    # The free ones do observe (unless the node's window was already reported up to now).
    free = [b for b, was_free in _arrivals(batches) if was_free]
    assert sum(bool(b["node_observations"]) for b in free) > 0.9 * len(free)
    assert sum(bool(b["dropoffs"]) and bool(b["node_observations"]) for b in free) > 5
    assert world.result().dropoffs > 5
