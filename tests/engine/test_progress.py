"""Route progress from what a vehicle reports: the node it is at and the link it drove in."""

from __future__ import annotations

import numpy as np

from app.engine import grid_network, route_ahead, route_done

NET = grid_network(3, 3)
DEST = NET.link_destination


def _route(*ids: str) -> tuple[int, ...]:
    return tuple(NET.link_index(i) for i in ids)


# A loop that ends where it starts: by the node alone it would look done before it began.
LOOP = _route("r0c0->r0c1", "r0c1->r1c1", "r1c1->r1c0", "r1c0->r0c0")


def test_a_loop_is_done_only_when_its_last_link_is_driven() -> None:
    start = NET.node_index("r0c0")
    assert route_done(LOOP, start, None, DEST)  # no link reported: the node alone decides
    came_in = NET.link_index("r0c1->r0c0")  # how it got to the start before the loop
    assert not route_done(LOOP, start, came_in, DEST)
    assert route_done(LOOP, start, NET.link_index("r1c0->r0c0"), DEST)
    assert not route_done(LOOP, NET.node_index("r1c0"), NET.link_index("r1c1->r1c0"), DEST)


def test_the_link_driven_in_decides_over_the_node() -> None:
    route = _route("r0c0->r0c1", "r0c1->r0c2", "r0c2->r1c2", "r1c2->r1c1", "r1c1->r0c1")
    end = NET.node_index("r0c1")
    passing = NET.link_index("r0c0->r0c1")
    assert not route_done(route, end, passing, DEST)  # first pass through r0c1
    assert route_done(route, end, NET.link_index("r1c1->r0c1"), DEST)
    assert route_done(route, end, None, DEST)  # no link counts reported: the node decides
    assert route_done((), end, None, DEST)
    ahead = route_ahead(route, end, passing, DEST)
    assert ahead == route[1:]
    assert route_ahead(route, end, NET.link_index("r1c1->r0c1"), DEST) == ()
    # A last link that does not end at the reported node is ignored.
    assert route_done(route, end, NET.link_index("r0c1->r0c2"), DEST)


def test_route_ahead_is_a_suffix_of_the_route() -> None:
    rng = np.random.default_rng(0)
    for _ in range(200):
        r = NET.routes[rng.integers(len(NET.routes))]
        route = tuple(int(x) for x in r)
        k = int(rng.integers(len(route)))
        node = int(DEST[route[k]])
        ahead = route_ahead(route, node, route[k], DEST)
        assert route[len(route) - len(ahead) :] == ahead
        assert len(ahead) <= len(route) - 1 - k or route.count(route[k]) > 1
