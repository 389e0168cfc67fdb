from __future__ import annotations

import math
from typing import Any

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from app.engine.assignment import Assignment, assign_vehicles
from app.engine.exploration import plan_exploration
from app.engine.network import Network, grid_network, random_city_network


def _brute_slots(
    net: Network, plan: list[int], node: list[int], free: list[bool], held: list[int]
) -> list[int]:
    """The assignment rules, one pair at a time."""
    time = net.travel_time
    slot = [-1] * len(node)
    for s in range(net.n_nodes):
        holders = [v for v in range(len(node)) if free[v] and held[v] == s]
        holders.sort(key=lambda v: (time[node[v], s], v))
        for v in holders[: plan[s]]:
            slot[v] = s
    open_count = [plan[s] - slot.count(s) for s in range(net.n_nodes)]
    while True:
        pairs = [
            (time[node[v], s], v, s)
            for v in range(len(node))
            if free[v] and slot[v] < 0
            for s in range(net.n_nodes)
            if open_count[s] > 0
        ]
        if not pairs:
            return slot
        _, v, s = min(pairs)
        slot[v] = s
        open_count[s] -= 1


@st.composite
def fleets(draw: st.DrawFn) -> tuple[Network, list[int], list[int], list[bool], list[int]]:
    n = draw(st.integers(2, 20))
    net = random_city_network(
        n, rng=np.random.default_rng(draw(st.integers(0, 2**32 - 1))), route_links=3
    )
    n_vehicles = draw(st.integers(1, 12))
    node = draw(st.lists(st.integers(0, n - 1), min_size=n_vehicles, max_size=n_vehicles))
    free = draw(st.lists(st.booleans(), min_size=n_vehicles, max_size=n_vehicles))
    held = draw(st.lists(st.integers(-1, n - 1), min_size=n_vehicles, max_size=n_vehicles))
    budget = draw(st.integers(0, n_vehicles))
    picks = draw(st.lists(st.integers(0, n - 1), min_size=budget, max_size=budget))
    plan = np.bincount(np.array(picks, dtype=int), minlength=n).tolist()
    return net, plan, node, free, held


@given(fleets())
@settings(max_examples=100, deadline=None)
def test_matches_brute_force_greedy(
    fleet: tuple[Network, list[int], list[int], list[bool], list[int]],
) -> None:
    net, plan, node, free, held = fleet
    alpha = np.linspace(1.0, 3.0, net.n_links)
    beta = np.linspace(5.0, 1.0, net.n_links)
    out = assign_vehicles(net, plan, node, free, held, alpha, beta)
    expected = _brute_slots(net, plan, node, free, held)
    assert out.slot.tolist() == expected
    explorers = [v for v in range(len(node)) if free[v] and expected[v] < 0]
    routes = plan_exploration(net, alpha, beta, [node[v] for v in explorers])
    for v in range(len(node)):
        if not free[v]:
            assert out.kind[v] == "serve"
            assert out.route[v] == -1
        elif expected[v] >= 0:
            assert out.kind[v] == "wait"
            assert out.route[v] == -1
        else:
            assert out.kind[v] == "explore"
            assert out.route[v] == routes[explorers.index(v)]
            assert net.link_origin[net.routes[out.route[v], 0]] == node[v]
    assert all(out.slot.tolist().count(s) <= plan[s] for s in range(net.n_nodes))


def _line() -> tuple[Network, np.ndarray, np.ndarray]:
    # r0c0 - r0c1 - r0c2 - r0c3 - r0c4, all links equally long.
    net = grid_network(1, 5, route_links=2)
    return net, np.ones(net.n_links), np.ones(net.n_links)


def test_slot_holder_keeps_slot_over_a_nearer_vehicle() -> None:
    net, alpha, beta = _line()
    plan = [0, 0, 0, 1, 0]
    # Vehicle 0 is still driving to its slot at node 3; vehicle 1 is already there.
    out = assign_vehicles(net, plan, [0, 3], [True, True], [3, -1], alpha, beta)
    assert out.kind == ("wait", "explore")
    assert out.slot.tolist() == [3, -1]


def test_greedy_fills_open_slots_by_travel_time() -> None:
    net, alpha, beta = _line()
    plan = [1, 0, 0, 0, 2]
    out = assign_vehicles(net, plan, [1, 2, 3, 0], [True] * 4, [-1] * 4, alpha, beta)
    # Closest pairs first: vehicle 3 is at node 0; vehicle 2 is one link from node 4; vehicle 0
    # is one link from node 0, but that slot is taken; vehicle 1, two links from node 4, takes
    # the second slot there; vehicle 0 explores.
    assert out.slot.tolist() == [-1, 4, 4, 0]
    assert out.kind == ("explore", "wait", "wait", "wait")


def test_greedy_tie_breaks() -> None:
    net, alpha, beta = _line()
    # Vehicles 0 and 1 both at node 2, equally far from nodes 1 and 3 (one slot each); the lower
    # vehicle index goes first and takes the lower node index.
    out = assign_vehicles(net, [0, 1, 0, 1, 0], [2, 2], [True, True], [-1, -1], alpha, beta)
    assert out.slot.tolist() == [1, 3]
    out = assign_vehicles(net, [0, 1, 0, 0, 0], [2, 2], [True, True], [-1, -1], alpha, beta)
    assert out.slot.tolist() == [1, -1]


def test_over_held_slot_keeps_nearest_holders() -> None:
    net, alpha, beta = _line()
    plan = [1, 0, 0, 0, 1]
    # Three vehicles hold node 4 and the plan wants one there: vehicle 2, one link away, keeps
    # it.  Of the two released, vehicle 0 is nearer to the open slot at node 0.
    out = assign_vehicles(net, plan, [1, 2, 3], [True] * 3, [4, 4, 4], alpha, beta)
    assert out.slot.tolist() == [0, -1, 4]
    assert out.kind == ("wait", "explore", "wait")


def test_equally_near_holders_lowest_index_keeps() -> None:
    net, alpha, beta = _line()
    out = assign_vehicles(net, [0, 0, 1, 0, 0], [2, 2], [True, True], [2, 2], alpha, beta)
    assert out.slot.tolist() == [2, -1]


def test_slots_the_plan_drops_are_released() -> None:
    net, alpha, beta = _line()
    out = assign_vehicles(net, [0, 0, 0, 0, 1], [0, 4], [True, True], [0, -1], alpha, beta)
    assert out.slot.tolist() == [-1, 4]
    assert out.kind == ("explore", "wait")


def test_refill_after_a_vehicle_leaves_to_serve() -> None:
    net, alpha, beta = _line()
    plan = [0, 0, 0, 1, 0]
    first = assign_vehicles(net, plan, [3, 0, 4], [True] * 3, [-1] * 3, alpha, beta)
    assert first.slot.tolist() == [3, -1, -1]
    assert first.kind == ("wait", "explore", "explore")
    # Vehicle 0 picks up a customer; vehicle 1 is now at node 1 and vehicle 2 at node 4.
    second = assign_vehicles(net, plan, [3, 1, 4], [False, True, True], first.slot, alpha, beta)
    assert second.kind == ("serve", "explore", "wait")
    assert second.slot.tolist() == [-1, -1, 3]
    # Vehicle 0 is free again at node 2; vehicle 2 keeps the slot.
    third = assign_vehicles(net, plan, [2, 1, 4], [True] * 3, second.slot, alpha, beta)
    assert third.slot.tolist() == [-1, -1, 3]
    assert third.kind == ("explore", "explore", "wait")


def test_unassigned_free_vehicles_explore_from_their_node() -> None:
    net = grid_network(3, 3, route_links=3)
    alpha = np.ones(net.n_links)
    beta = np.linspace(1.0, 4.0, net.n_links)
    node = [0, 4, 4, 8, 2]
    out = assign_vehicles(net, np.zeros(9, dtype=int), node, [True] * 5, [-1] * 5, alpha, beta)
    assert out.kind == ("explore",) * 5
    assert out.route.tolist() == plan_exploration(net, alpha, beta, node)
    for v, r in enumerate(out.route.tolist()):
        assert net.route_offsets[node[v]] <= r < net.route_offsets[node[v] + 1]
    # The two vehicles at node 4 spread out.
    assert out.route[1] != out.route[2]


def test_busy_visits_are_passed_on() -> None:
    net = grid_network(2, 2, route_links=2)
    alpha = np.ones(net.n_links)
    beta = np.array([1.0, 5.0, 1.5, 5.0, 1.5, 5.0, 1.0, 5.0])
    lo = int(net.route_offsets[0])
    out = assign_vehicles(net, [0, 0, 0, 0], [0], [True], [-1], alpha, beta)
    assert out.route.tolist() == [lo]
    busy = np.zeros(net.n_links)
    busy[[0, 6]] = 1
    out = assign_vehicles(net, [0, 0, 0, 0], [0], [True], [-1], alpha, beta, busy_visits=busy)
    assert out.route.tolist() == [lo + 1]


def test_more_slots_than_free_vehicles() -> None:
    net, alpha, beta = _line()
    out = assign_vehicles(net, [1, 0, 0, 0, 1], [2, 3], [True, False], [-1, -1], alpha, beta)
    assert out.slot.tolist() == [0, -1]
    assert out.kind == ("wait", "serve")


def test_result_is_immutable() -> None:
    net, alpha, beta = _line()
    out = assign_vehicles(net, [0, 0, 0, 0, 1], [0], [True], [-1], alpha, beta)
    with pytest.raises(ValueError, match="read-only"):
        out.slot[0] = 3
    with pytest.raises(AttributeError):
        out.kind = ("serve",)  # type: ignore[misc]


GOOD: dict[str, Any] = {
    "plan": [0, 1, 0, 0, 0],
    "vehicle_node": [0, 1],
    "vehicle_free": [True, True],
    "vehicle_slot": [-1, -1],
    "alpha": np.ones(8),
    "beta": np.ones(8),
    "busy_visits": None,
}


@pytest.mark.parametrize(
    ("change", "name"),
    [
        ({"plan": [0, 1, 0, 0]}, "plan"),
        ({"plan": [0, -1, 0, 0, 0]}, r"plan\[1\]"),
        ({"plan": [0, 1.5, 0, 0, 0]}, r"plan\[1\]"),
        ({"plan": [0, math.nan, 0, 0, 0]}, r"plan\[1\]"),
        ({"plan": [0, 2, 1, 0, 0]}, "plan asks for 3"),
        ({"vehicle_node": [0, 5]}, r"vehicle_node\[1\]"),
        ({"vehicle_node": [-1, 0]}, r"vehicle_node\[0\]"),
        ({"vehicle_node": [0.0, 1.0]}, "vehicle_node"),
        ({"vehicle_free": [True]}, "vehicle_free"),
        ({"vehicle_free": [True, 2]}, "vehicle_free"),
        ({"vehicle_slot": [-1]}, "vehicle_slot"),
        ({"vehicle_slot": [-2, 0]}, r"vehicle_slot\[0\]"),
        ({"vehicle_slot": [0, 5]}, r"vehicle_slot\[1\]"),
        ({"alpha": np.ones(7)}, "alpha"),
        ({"beta": -np.ones(8)}, "beta"),
        ({"busy_visits": -np.ones(8)}, "busy_visits"),
        ({"busy_visits": np.ones(3)}, "busy_visits"),
    ],
)
def test_validation(change: dict[str, Any], name: str) -> None:
    net = grid_network(1, 5)
    args = GOOD | change
    with pytest.raises(ValueError, match=name):
        assign_vehicles(
            net,
            args["plan"],
            args["vehicle_node"],
            args["vehicle_free"],
            args["vehicle_slot"],
            args["alpha"],
            args["beta"],
            busy_visits=args["busy_visits"],
        )


def test_good_arguments_pass() -> None:
    net = grid_network(1, 5)
    args = GOOD
    out = assign_vehicles(
        net,
        args["plan"],
        args["vehicle_node"],
        np.array([1, 1]),
        args["vehicle_slot"],
        args["alpha"],
        args["beta"],
    )
    assert out.slot.tolist() == [-1, 1]


@pytest.mark.parametrize(
    ("fields", "name"),
    [
        ({"slot": [1], "route": [-1, -1], "kind": ("wait",)}, "same length"),
        ({"slot": [-1], "route": [-1], "kind": ("park",)}, r"kind\[0\]"),
        ({"slot": [-1], "route": [-1], "kind": ("wait",)}, r"slot\[0\]"),
        ({"slot": [-1], "route": [-1], "kind": ("explore",)}, r"route\[0\]"),
        ({"slot": [2], "route": [-1], "kind": ("serve",)}, r"slot\[0\]"),
    ],
)
def test_assignment_validation(fields: dict[str, Any], name: str) -> None:
    with pytest.raises(ValueError, match=name):
        Assignment(**fields)


def test_explorers_keeping_their_route_continue_and_their_links_count_as_visits() -> None:
    net = grid_network(3, 3, route_links=3)
    rng = np.random.default_rng(4)
    alpha = rng.uniform(0.5, 3.0, net.n_links)
    beta = rng.uniform(10.0, 300.0, net.n_links)
    node = [0, 4, 8, 2]
    free = [True, True, True, True]
    busy = np.zeros(net.n_links)
    busy[net.routes[0]] += 1.0
    out = assign_vehicles(
        net,
        np.zeros(net.n_nodes, dtype=int),
        node,
        free,
        [-1] * 4,
        alpha,
        beta,
        busy_visits=busy,
        needs_route=[False, True, False, True],
    )
    assert out.kind == ("continue", "explore", "continue", "explore")
    assert out.route[0] == out.route[2] == -1
    expected = plan_exploration(net, alpha, beta, [4, 2], visits=busy)
    assert [int(out.route[1]), int(out.route[3])] == expected
    with pytest.raises(ValueError, match="needs_route"):
        assign_vehicles(
            net,
            np.zeros(net.n_nodes, dtype=int),
            node,
            free,
            [-1] * 4,
            alpha,
            beta,
            needs_route=[True, False],
        )


def _first_fault(slot: list[int], route: list[int], kind: list[str]) -> str | None:
    """The reference: the checks vehicle by vehicle, in order, the first fault's message."""
    kinds = ("wait", "explore", "continue", "serve")
    for i, k in enumerate(kind):
        if k not in kinds:
            return f"kind[{i}] = {k!r} is not one of {kinds}"
        if (slot[i] >= 0) != (k == "wait"):
            return f"slot[{i}] = {slot[i]} does not fit kind {k!r}"
        if (route[i] >= 0) != (k == "explore"):
            return f"route[{i}] = {route[i]} does not fit kind {k!r}"
    return None


@given(
    st.lists(
        st.tuples(
            st.integers(-1, 3),
            st.integers(-1, 3),
            st.sampled_from(["wait", "explore", "continue", "serve", "fly"]),
        ),
        max_size=12,
    )
)
@settings(max_examples=300, deadline=None)
def test_an_assignment_is_refused_for_its_first_fault_as_a_vehicle_by_vehicle_check_would(
    rows: list[tuple[int, int, str]],
) -> None:
    slot, route, kind = ([r[j] for r in rows] for j in range(3))
    expected = _first_fault(slot, route, kind)  # type: ignore[arg-type]
    if expected is None:
        a = Assignment(slot=slot, route=route, kind=tuple(kind))  # type: ignore[arg-type]
        assert a.slot.tolist() == slot and a.route.tolist() == route and a.kind == tuple(kind)
    else:
        with pytest.raises(ValueError) as refused:
            Assignment(slot=slot, route=route, kind=tuple(kind))  # type: ignore[arg-type]
        assert str(refused.value) == expected
