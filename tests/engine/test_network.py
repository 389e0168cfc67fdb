from __future__ import annotations

import itertools
import math
from typing import Any

import numpy as np
import numpy.typing as npt
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from app.engine.network import Network, Speeds, grid_network, random_city_network

Data = dict[str, list[dict[str, Any]]]


def _node(node_id: str | int, x: float = 0.0, y: float = 0.0) -> dict[str, Any]:
    return {"id": node_id, "x": x, "y": y}


def _link(origin: str, destination: str, length: float = 100.0, **extra: Any) -> dict[str, Any]:
    return {
        "origin": origin,
        "destination": destination,
        "length": length,
        "kind": "street",
    } | extra


def _triangle() -> Data:
    return {
        "nodes": [_node("a"), _node("b", 100.0), _node("c", 0.0, 100.0)],
        "links": [
            _link("a", "b"),
            _link("b", "a"),
            _link("b", "c"),
            _link("c", "a"),
        ],
    }


@st.composite
def strong_graphs(draw: st.DrawFn, max_nodes: int = 7) -> Data:
    """Small strongly connected graphs: a random cycle or a two-way tree, plus extra links."""
    n = draw(st.integers(2, max_nodes))
    order = draw(st.permutations(range(n)))
    pairs: set[tuple[int, int]] = set()
    if draw(st.booleans()):
        pairs |= {(order[i], order[(i + 1) % n]) for i in range(n)}
    else:
        for i in range(1, n):
            parent = order[draw(st.integers(0, i - 1))]
            pairs |= {(order[i], parent), (parent, order[i])}
    extra = draw(st.lists(st.tuples(st.integers(0, n - 1), st.integers(0, n - 1)), max_size=2 * n))
    pairs |= {(o, d) for o, d in extra if o != d}
    links = draw(st.permutations(sorted(pairs)))
    lengths = draw(st.lists(st.floats(1.0, 1000.0), min_size=len(links), max_size=len(links)))
    kinds = draw(
        st.lists(st.sampled_from(["street", "path"]), min_size=len(links), max_size=len(links))
    )
    return {
        "nodes": [_node(f"n{i}", float(i), float(i * i)) for i in range(n)],
        "links": [
            {"origin": f"n{o}", "destination": f"n{d}", "length": length, "kind": kind}
            for (o, d), length, kind in zip(links, lengths, kinds, strict=True)
        ],
    }


def _floyd_warshall(n: int, origin: Any, destination: Any, time: Any) -> npt.NDArray[np.float64]:
    dist = np.full((n, n), np.inf)
    np.fill_diagonal(dist, 0.0)
    for o, d, t in zip(origin, destination, time, strict=True):
        dist[o, d] = min(dist[o, d], t)
    for k in range(n):
        dist = np.minimum(dist, dist[:, k, None] + dist[None, k, :])
    return dist


def _brute_walks(net: Network, node: int, steps: int) -> list[tuple[int, ...]]:
    origin = net.link_origin.tolist()
    dest = net.link_destination.tolist()
    walks: list[tuple[int, ...]] = []

    def extend(walk: tuple[int, ...], at: int) -> None:
        if len(walk) == steps:
            walks.append(walk)
            return
        options = [link for link in range(net.n_links) if origin[link] == at]
        if walk:
            back = [link for link in options if dest[link] == origin[walk[-1]]]
            if len(options) > 1:
                options = [link for link in options if link not in back]
        for link in options:
            extend((*walk, link), dest[link])

    extend((), node)
    return walks


def _expected_routes(net: Network, steps: int, keep: int) -> list[list[tuple[int, ...]]]:
    out = []
    for node in range(net.n_nodes):
        walks = _brute_walks(net, node, steps)
        m = len(walks)
        out.append(walks if m <= keep else [walks[j * m // keep] for j in range(keep)])
    return out


# Construction and round trip.


def test_round_trip_preserves_everything() -> None:
    data = _triangle()
    data["links"][2]["id"] = "bc"
    data["links"][3]["kind"] = "path"
    net = Network.from_dict(data)
    out = net.to_dict()
    assert [n["id"] for n in out["nodes"]] == ["a", "b", "c"]
    assert [link["id"] for link in out["links"]] == ["a->b", "b->a", "bc", "c->a"]
    assert out["links"][3] == {
        "id": "c->a",
        "origin": "c",
        "destination": "a",
        "length": 100.0,
        "kind": "path",
    }
    again = Network.from_dict(out)
    assert again.to_dict() == out
    np.testing.assert_array_equal(again.link_time, net.link_time)
    np.testing.assert_array_equal(again.travel_time, net.travel_time)
    np.testing.assert_array_equal(again.routes, net.routes)


def test_integer_node_ids_become_strings() -> None:
    data = {
        "nodes": [_node(7), _node(8, 1.0)],
        "links": [_link(7, 8), _link(8, 7)],  # type: ignore[arg-type]
    }
    net = Network.from_dict(data)
    assert net.node_ids == ("7", "8")
    assert net.link_ids == ("7->8", "8->7")
    assert net.node_index(8) == 1
    assert net.node_index("7") == 0


@given(strong_graphs())
@settings(max_examples=40, deadline=None)
def test_round_trip_random(data: Data) -> None:
    net = Network.from_dict(data)
    assert Network.from_dict(net.to_dict()).to_dict() == net.to_dict()


def test_attributes_of_triangle() -> None:
    net = Network.from_dict(_triangle(), speeds=Speeds(street=10.0, pedestrian=2.0))
    assert net.n_nodes == 3
    assert net.n_links == 4
    assert net.link_origin.tolist() == [0, 1, 1, 2]
    assert net.link_destination.tolist() == [1, 0, 2, 0]
    assert net.link_time.tolist() == [10.0, 10.0, 10.0, 10.0]
    assert net.link_walk_time.tolist() == [50.0, 50.0, 50.0, 50.0]
    assert net.link_reverse.tolist() == [1, 0, -1, -1]
    assert net.out_links(1).tolist() == [1, 2]
    assert net.in_links(0).tolist() == [1, 3]
    assert net.xy.tolist() == [[0.0, 0.0], [100.0, 0.0], [0.0, 100.0]]
    assert net.travel_time.tolist() == [[0, 10, 20], [10, 0, 10], [10, 20, 0]]
    assert net.walk_time[0, 2] == 100.0


def test_path_links_use_path_speed() -> None:
    data = _triangle()
    data["links"][0]["kind"] = "path"
    net = Network.from_dict(data, speeds=Speeds(street=10.0, path=4.0))
    assert net.link_is_street.tolist() == [False, True, True, True]
    assert net.link_time.tolist() == [25.0, 10.0, 10.0, 10.0]


def test_network_is_immutable() -> None:
    net = grid_network(2, 2)
    for array in (
        net.xy,
        net.link_origin,
        net.link_destination,
        net.link_length,
        net.link_is_street,
        net.link_time,
        net.link_walk_time,
        net.travel_time,
        net.walk_time,
        net.routes,
        net.route_offsets,
        net.out_links(0),
    ):
        with pytest.raises(ValueError, match="read-only"):
            array[0] = array[0]
    with pytest.raises(AttributeError):
        net.route_links = 3  # type: ignore[misc]
    with pytest.raises(AttributeError):
        net._xy = np.zeros((4, 2))


def test_unknown_ids_and_indices_are_named() -> None:
    net = Network.from_dict(_triangle())
    with pytest.raises(ValueError, match="'zz'"):
        net.node_index("zz")
    with pytest.raises(ValueError, match="'a->c'"):
        net.link_index("a->c")
    with pytest.raises(ValueError, match="node"):
        net.out_links(3)
    with pytest.raises(ValueError, match="origin"):
        net.route(-1, 0)
    with pytest.raises(ValueError, match="destination"):
        net.route(0, 3)


# Validation of bad graphs.


def _with(change: Any) -> Data:
    data = _triangle()
    change(data)
    return data


BAD_GRAPHS: list[tuple[str, Any, str]] = [
    ("missing node id", lambda d: d["nodes"][1].pop("id"), r"nodes\[1\] is missing 'id'"),
    ("missing x", lambda d: d["nodes"][2].pop("x"), r"nodes\[2\] is missing 'x'"),
    ("bool node id", lambda d: d["nodes"][0].update(id=True), r"nodes\[0\]"),
    (
        "duplicate node id",
        lambda d: d["nodes"][2].update(id="a"),
        r"duplicate node id 'a' \(nodes\[2\]\)",
    ),
    ("nan coordinate", lambda d: d["nodes"][1].update(y=math.nan), "node 'b' .*non-finite"),
    ("inf coordinate", lambda d: d["nodes"][2].update(x=math.inf), "node 'c' .*non-finite"),
    ("string coordinate", lambda d: d["nodes"][2].update(x="1"), r"nodes\[2\]\['x'\]"),
    (
        "complex coordinate",
        lambda d: d["nodes"][1].update(y=np.complex128(100.0)),
        r"nodes\[1\]\['y'\] must be a real number",
    ),
    (
        "unknown destination",
        lambda d: d["links"][2].update(destination="q"),
        "link 'b->q' .*unknown destination node 'q'",
    ),
    (
        "unknown origin",
        lambda d: d["links"].append(_link("q", "a", id="qa")),
        "link 'qa' .*unknown origin node 'q'",
    ),
    ("self-loop", lambda d: d["links"].append(_link("c", "c")), "link 'c->c' is a self-loop"),
    ("zero length", lambda d: d["links"][1].update(length=0.0), "link 'b->a' .*length"),
    ("negative length", lambda d: d["links"][2].update(length=-5.0), "link 'b->c' .*length"),
    ("nan length", lambda d: d["links"][3].update(length=math.nan), "link 'c->a' .*length"),
    ("inf length", lambda d: d["links"][0].update(length=math.inf), "link 'a->b' .*length"),
    (
        "complex length",
        lambda d: d["links"][2].update(length=np.complex128(100.0)),
        "link 'b->c' length must be a real number",
    ),
    ("unknown kind", lambda d: d["links"][0].update(kind="road"), "link 'a->b' .*kind 'road'"),
    ("missing kind", lambda d: d["links"][0].pop("kind"), r"links\[0\] is missing 'kind'"),
    (
        "duplicate pair",
        lambda d: d["links"].append(_link("b", "c", id="bc2")),
        "links 'b->c' and 'bc2' both go from node 'b' to node 'c'",
    ),
    (
        "duplicate link id",
        lambda d: d["links"].append(_link("a", "c", id="b->a")),
        r"duplicate link id 'b->a' \(links\[4\]\)",
    ),
    ("no nodes", lambda d: d.update(nodes=[], links=[]), "no nodes"),
    ("no links", lambda d: d.update(nodes=[_node("a")], links=[]), "no links"),
    (
        "cannot be reached",
        lambda d: d["links"].remove(d["links"][2]),
        "not strongly connected: node 'a' cannot reach node 'c'",
    ),
    (
        "cannot reach",
        lambda d: d["links"].remove(d["links"][3]),
        "not strongly connected: node 'c' cannot reach node 'a'",
    ),
    ("missing links key", lambda d: d.pop("links"), "missing 'links'"),
    ("link id not str", lambda d: d["links"][0].update(id=5), r"links\[0\]\['id'\]"),
]


@pytest.mark.parametrize(
    ("change", "message"), [c[1:] for c in BAD_GRAPHS], ids=[c[0] for c in BAD_GRAPHS]
)
def test_bad_graph_raises_naming_item(change: Any, message: str) -> None:
    with pytest.raises(ValueError, match=message):
        Network.from_dict(_with(change))


def test_isolated_node_is_named() -> None:
    data = _triangle()
    data["nodes"].append(_node("lonely"))
    with pytest.raises(ValueError, match="node 'a' cannot reach node 'lonely'"):
        Network.from_dict(data)


@pytest.mark.parametrize(
    ("kwargs", "name"),
    [
        ({"route_links": 0}, "route_links"),
        ({"route_links": 2.0}, "route_links"),
        ({"max_routes_per_node": 0}, "max_routes_per_node"),
        ({"max_routes_per_node": True}, "max_routes_per_node"),
    ],
)
def test_bad_route_settings(kwargs: dict[str, Any], name: str) -> None:
    with pytest.raises(ValueError, match=name):
        Network.from_dict(_triangle(), **kwargs)


@pytest.mark.parametrize(
    ("kwargs", "name"),
    [
        ({"street": 0.0}, "street"),
        ({"path": -1.0}, "path"),
        ({"pedestrian": math.nan}, "pedestrian"),
        ({"street": math.inf}, "street"),
        ({"path": "4"}, "path"),
    ],
)
def test_bad_speeds(kwargs: dict[str, Any], name: str) -> None:
    with pytest.raises(ValueError, match=f"Speeds.{name}"):
        Speeds(**kwargs)


@pytest.mark.parametrize("name", ["street", "path", "pedestrian"])
def test_complex_speeds_are_refused(name: str) -> None:
    with pytest.raises(ValueError, match=rf"Speeds\.{name} must be a real number"):
        Speeds(**{name: np.complex128(2.0)})  # type: ignore[arg-type]


def test_array_constructor_validation() -> None:
    xy = np.zeros((2, 2))
    with pytest.raises(ValueError, match="link_origin"):
        Network(["a", "b"], xy, [0, 2], [1, 0], [1.0, 1.0], [True, True])
    with pytest.raises(ValueError, match="link_length"):
        Network(["a", "b"], xy, [0, 1], [1, 0], [1.0], [True, True])
    with pytest.raises(ValueError, match="link_is_street"):
        Network(["a", "b"], xy, [0, 1], [1, 0], [1.0, 1.0], [1, 1])
    with pytest.raises(ValueError, match="xy"):
        Network(["a", "b"], np.zeros((3, 2)), [0, 1], [1, 0], [1.0, 1.0], [True, True])
    with pytest.raises(ValueError, match="link_ids"):
        Network(["a", "b"], xy, [0, 1], [1, 0], [1.0, 1.0], [True, True], link_ids=["x"])


def test_too_many_walks_to_count_is_rejected() -> None:
    with pytest.raises(ValueError, match="route_links=60"):
        _ = grid_network(5, 5, route_links=60).routes


# Travel times and fastest routes.


@given(strong_graphs())
@settings(max_examples=60, deadline=None)
def test_travel_times_match_floyd_warshall(data: Data) -> None:
    net = Network.from_dict(data)
    o, d = net.link_origin, net.link_destination
    expected = _floyd_warshall(net.n_nodes, o, d, net.link_time)
    np.testing.assert_allclose(net.travel_time, expected, rtol=1e-12)
    walk = _floyd_warshall(net.n_nodes, o, d, net.link_walk_time)
    np.testing.assert_allclose(net.walk_time, walk, rtol=1e-12)
    assert np.all(np.isfinite(net.travel_time))


@given(strong_graphs())
@settings(max_examples=60, deadline=None)
def test_route_is_a_fastest_contiguous_path(data: Data) -> None:
    net = Network.from_dict(data)
    for o in range(net.n_nodes):
        for d in range(net.n_nodes):
            route = net.route(o, d)
            if o == d:
                assert route.size == 0
                continue
            assert net.link_origin[route[0]] == o
            assert net.link_destination[route[-1]] == d
            np.testing.assert_array_equal(
                net.link_destination[route[:-1]], net.link_origin[route[1:]]
            )
            assert math.isclose(net.link_time[route].sum(), net.travel_time[o, d], rel_tol=1e-9)
            np.testing.assert_array_equal(net.route(o, d), route)


def test_route_tie_break_is_fixed() -> None:
    net = grid_network(2, 2)
    # Both 0->1->3 (links 0, 6) and 0->2->3 (links 4, 2) are fastest; walking back from node 3
    # the lower-index link into it (2) is taken.
    assert net.route(0, 3).tolist() == [4, 2]
    # Into node 0: links 1 (from 1) and 5 (from 2); into node 1: links 0 and 7 (from 3).
    assert net.route(3, 0).tolist() == [7, 1]


def test_route_follows_fast_streets_over_short_paths() -> None:
    data = {
        "nodes": [_node("a"), _node("b"), _node("c")],
        "links": [
            _link("a", "c", 100.0, kind="path"),
            _link("c", "a", 100.0, kind="path"),
            _link("a", "b", 100.0),
            _link("b", "c", 100.0),
            _link("c", "b", 100.0),
        ],
    }
    net = Network.from_dict(data, speeds=Speeds(street=10.0, path=4.0))
    assert net.route(0, 2).tolist() == [2, 3]
    assert net.travel_time[0, 2] == 20.0


# Candidate exploration routes.


def test_candidate_routes_of_a_line() -> None:
    net = grid_network(1, 3, route_links=3)
    # Dead ends at both ends force the only U-turns.
    assert net.routes.tolist() == [[0, 2, 3], [1, 0, 2], [2, 3, 1], [3, 1, 0]]
    assert net.route_offsets.tolist() == [0, 1, 3, 4]


def test_candidate_routes_single_link() -> None:
    net = grid_network(2, 2, route_links=1)
    assert net.routes.tolist() == [[0], [4], [1], [6], [2], [5], [3], [7]]
    assert net.route_offsets.tolist() == [0, 2, 4, 6, 8]


def test_candidate_routes_are_subsampled_evenly() -> None:
    net = grid_network(3, 3, route_links=4, max_routes_per_node=5)
    center = net.node_index("r1c1")
    walks = _brute_walks(net, center, 4)
    # 4 ways out of the centre, 2 at an edge node, 1 at a corner, 2 again.
    assert len(walks) == 16
    lo, hi = net.route_offsets[center], net.route_offsets[center + 1]
    assert net.routes[lo:hi].tolist() == [list(walks[j]) for j in (0, 3, 6, 9, 12)]
    assert net.routes[lo:hi].tolist() == [
        [5, 13, 0, 2],
        [5, 18, 8, 21],
        [6, 22, 11, 9],
        [15, 1, 12, 18],
        [20, 9, 19, 4],
    ]
    # A corner has 2 * 2 * 2 * 2 walks, 16 > 5 as well.
    assert net.route_offsets[1] - net.route_offsets[0] == 5


@given(strong_graphs(), st.integers(1, 5), st.integers(1, 12))
@settings(max_examples=80, deadline=None)
def test_candidate_routes_match_brute_force(data: Data, steps: int, keep: int) -> None:
    net = Network.from_dict(data, route_links=steps, max_routes_per_node=keep)
    expected = _expected_routes(net, steps, keep)
    routes, offsets = net.routes, net.route_offsets
    assert routes.shape == (offsets[-1], steps)
    assert offsets[0] == 0
    origin, dest = net.link_origin, net.link_destination
    for node in range(net.n_nodes):
        mine = [tuple(r) for r in routes[offsets[node] : offsets[node + 1]].tolist()]
        assert mine == expected[node]
        assert len(mine) >= 1
        for route in mine:
            r = np.array(route)
            assert origin[r[0]] == node
            np.testing.assert_array_equal(dest[r[:-1]], origin[r[1:]])
            for prev, nxt in itertools.pairwise(r.tolist()):
                if net.link_reverse[prev] == nxt:
                    assert net.out_links(int(dest[prev])).tolist() == [nxt]


# Test networks.


def test_grid_network_layout() -> None:
    net = grid_network(2, 3, spacing=50.0, path_every=3)
    assert net.node_ids == ("r0c0", "r0c1", "r0c2", "r1c0", "r1c1", "r1c2")
    assert net.n_links == 14
    assert net.xy[5].tolist() == [100.0, 50.0]
    # Pairs 2 and 5 (0-based) are paths: links 4, 5, 10, 11.
    assert np.nonzero(~net.link_is_street)[0].tolist() == [4, 5, 10, 11]
    assert net.link_ids[4] == "r1c0->r1c1"
    assert np.all(net.link_length == 50.0)


def test_grid_network_random_lengths() -> None:
    a = grid_network(3, 3, rng=np.random.default_rng(5))
    b = grid_network(3, 3, rng=np.random.default_rng(5))
    np.testing.assert_array_equal(a.link_length, b.link_length)
    assert np.all((a.link_length >= 100.0) & (a.link_length <= 150.0))
    np.testing.assert_array_equal(a.link_length[::2], a.link_length[1::2])
    assert np.unique(a.link_length).size == a.n_links // 2


@pytest.mark.parametrize(
    ("args", "kwargs", "name"),
    [
        ((1, 1), {}, "rows"),
        ((0, 3), {}, "rows"),
        ((2, 0), {}, "cols"),
        ((2, 2), {"spacing": 0.0}, "spacing"),
        ((2, 2), {"path_every": -1}, "path_every"),
        ((2, 2), {"spacing": np.complex128(100.0)}, "spacing"),
    ],
)
def test_grid_network_validation(args: tuple[int, int], kwargs: dict[str, Any], name: str) -> None:
    with pytest.raises(ValueError, match=name):
        grid_network(*args, **kwargs)


@pytest.mark.parametrize("n", [2, 3, 5, 17, 150])
def test_random_city_network_is_strongly_connected(n: int) -> None:
    net = random_city_network(n, rng=np.random.default_rng(n))
    assert net.n_nodes == n
    assert np.all(np.isfinite(net.travel_time))
    assert np.all(np.diff(net.route_offsets) >= 1)


def test_random_city_network_shape_and_determinism() -> None:
    net = random_city_network(2000, rng=np.random.default_rng(42))
    assert net.n_nodes == 2000
    assert 2.8 < net.n_links / net.n_nodes < 3.3
    assert 0.05 < float(np.mean(~net.link_is_street)) < 0.3
    assert np.all(np.isfinite(net.travel_time))
    assert net.routes.shape[1] == 5
    assert np.all(np.diff(net.route_offsets) >= 1)
    # Dead ends exist, so U-turns are exercised.
    assert np.any([net.out_links(i).size == 1 for i in range(net.n_nodes)])
    again = random_city_network(2000, rng=np.random.default_rng(42))
    assert again.to_dict() == net.to_dict()
    other = random_city_network(2000, rng=np.random.default_rng(43))
    assert other.to_dict() != net.to_dict()


@pytest.mark.parametrize(
    ("kwargs", "name"),
    [
        ({"n_nodes": 1}, "n_nodes"),
        ({"jitter": 0.5}, "jitter"),
        ({"path_fraction": 1.5}, "path_fraction"),
        ({"spacing": -1.0}, "spacing"),
        ({"jitter": np.complex128(0.1)}, "jitter"),
        ({"path_fraction": np.complex64(0.1)}, "path_fraction"),
    ],
)
def test_random_city_network_validation(kwargs: dict[str, Any], name: str) -> None:
    args: dict[str, Any] = {"n_nodes": 10, "rng": np.random.default_rng(0)} | kwargs
    with pytest.raises(ValueError, match=name):
        random_city_network(**args)


def test_random_city_network_requires_generator() -> None:
    with pytest.raises(ValueError, match="rng"):
        random_city_network(10, rng=0)  # type: ignore[arg-type]
