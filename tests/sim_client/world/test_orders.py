"""Orders as a vehicle drives them: wait, route (with detours), serve and idle."""

from __future__ import annotations

import pytest

from app.engine import grid_network
from sim_client.world._orders import ORDER_KINDS, Itinerary, Navigator

NET = grid_network(3, 3)


def _ids(links: list[int]) -> list[str]:
    return [NET.link_ids[i] for i in links]


def _plan(order: dict[str, object], *, at: str = "r0c0", on: str | None = None) -> Itinerary:
    nav = Navigator(NET)
    on_link = None if on is None else NET.link_index(on)
    return nav.itinerary(order, anchor=NET.node_index(at), on_link=on_link, vehicle="v")


def test_a_wait_drives_the_fastest_route_and_waits_there() -> None:
    plan = _plan({"kind": "wait", "node": "r0c2"})
    assert plan.kind == "wait"
    assert _ids(plan.path) == ["r0c0->r0c1", "r0c1->r0c2"]
    assert plan.wait_node == NET.node_index("r0c2")
    here = _plan({"kind": "wait", "node": "r0c0"})
    assert here.path == [] and here.wait_node == NET.node_index("r0c0")


def test_a_route_is_driven_in_order_with_detours_to_links_elsewhere() -> None:
    plan = _plan({"kind": "route", "route": ["r0c0->r0c1", "r1c1->r1c2"]})
    assert _ids(plan.path) == ["r0c0->r0c1", "r0c1->r1c1", "r1c1->r1c2"]
    assert plan.wait_node is None
    assert _plan({"kind": "route", "route": []}) == Itinerary("route", [], None)


def test_a_route_starting_with_the_link_being_driven_counts_it_as_driven() -> None:
    order = {"kind": "route", "route": ["r0c0->r0c1", "r0c1->r0c2"]}
    plan = _plan(order, at="r0c1", on="r0c0->r0c1")
    assert _ids(plan.path) == ["r0c1->r0c2"]
    # On another link, the route's first link is driven after a way back to its start.
    other = _plan(order, at="r1c0", on="r0c0->r1c0")
    assert _ids(other.path) == ["r1c0->r0c0", "r0c0->r0c1", "r0c1->r0c2"]


@pytest.mark.parametrize("kind", ["serve", "idle"])
def test_serve_and_idle_stay_at_the_anchor(kind: str) -> None:
    assert _plan({"kind": kind, "node": "r2c2"}, at="r1c1") == Itinerary(
        kind, [], NET.node_index("r1c1")
    )


def test_bad_orders_name_the_field() -> None:
    assert {"wait", "route", "serve", "idle"} == ORDER_KINDS
    with pytest.raises(ValueError, match=r"assignment\.kind: unknown kind 'teleport'"):
        _plan({"kind": "teleport"})
    with pytest.raises(ValueError, match=r"assignment\.node"):
        _plan({"kind": "wait"})
    with pytest.raises(ValueError, match="node_id"):
        _plan({"kind": "wait", "node": "nowhere"})
    with pytest.raises(ValueError, match="link_id"):
        _plan({"kind": "route", "route": ["nowhere"]})


def test_routes_are_cached() -> None:
    nav = Navigator(NET)
    first = nav.route(0, 8)
    assert nav.route(0, 8) is first
    assert first == tuple(int(x) for x in NET.route(0, 8))
    assert nav.route(4, 4) == ()
