"""The ``paper-campus`` scenario network (paper, Simulation Setup and figure route_assignments)."""

from __future__ import annotations

import doctest
import itertools
import math
import statistics
from typing import Any

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from app import scenarios
from app.engine.network import Network
from app.scenarios import paper_campus
from app.scenarios.paper_campus import (
    PAPER_CAMPUS_HORIZON_S,
    PAPER_CAMPUS_ROUTE_LINKS,
    PAPER_CAMPUS_VEHICLES,
    paper_campus_network,
    paper_campus_network_data,
)

Data = dict[str, list[dict[str, Any]]]
Point = tuple[float, float]


@pytest.fixture(scope="module")
def data() -> Data:
    return paper_campus_network_data()


def _positions(data: Data) -> dict[str, Point]:
    return {node["id"]: (node["x"], node["y"]) for node in data["nodes"]}


def _segments(data: Data) -> set[tuple[str, str]]:
    return {
        (min(link["origin"], link["destination"]), max(link["origin"], link["destination"]))
        for link in data["links"]
    }


def _one_way(data: Data) -> list[dict[str, Any]]:
    pairs = {(link["origin"], link["destination"]) for link in data["links"]}
    return [link for link in data["links"] if (link["destination"], link["origin"]) not in pairs]


def _orient(a: Point, b: Point, c: Point) -> float:
    return (b[0] - a[0]) * (c[1] - a[1]) - (b[1] - a[1]) * (c[0] - a[0])


def _cross(p: Point, q: Point, r: Point, s: Point) -> bool:
    """Whether segments pq and rs meet at a point other than a shared endpoint."""
    d1, d2 = _orient(p, q, r), _orient(p, q, s)
    d3, d4 = _orient(r, s, p), _orient(r, s, q)
    if d1 * d2 < 0 and d3 * d4 < 0:
        return True

    def on(a: Point, b: Point, c: Point) -> bool:
        inside_x = min(a[0], b[0]) <= c[0] <= max(a[0], b[0])
        inside_y = min(a[1], b[1]) <= c[1] <= max(a[1], b[1])
        return inside_x and inside_y

    return (
        (d1 == 0 and on(p, q, r))
        or (d2 == 0 and on(p, q, s))
        or (d3 == 0 and on(r, s, p))
        or (d4 == 0 and on(r, s, q))
    )


def _crossing_pairs(data: Data) -> list[tuple[tuple[str, str], tuple[str, str]]]:
    xy = _positions(data)
    found = []
    for (a, b), (c, d) in itertools.combinations(sorted(_segments(data)), 2):
        if {a, b} & {c, d}:
            continue
        if _cross(xy[a], xy[b], xy[c], xy[d]):
            found.append(((a, b), (c, d)))
    return found


def _check_invariants(data: Data) -> Network:
    assert [node["id"] for node in data["nodes"]] == [f"n{i:02d}" for i in range(33)]
    assert len(data["links"]) == 106
    net = Network.from_dict(data)  # validates, incl. strong connectivity
    assert (net.n_nodes, net.n_links) == (33, 106)
    pairs = [(link["origin"], link["destination"]) for link in data["links"]]
    assert len(set(pairs)) == len(pairs)
    kinds = [link["kind"] for link in data["links"]]
    assert kinds.count("street") == 54 and kinds.count("path") == 52
    one_way = _one_way(data)
    assert len(one_way) == 6
    assert all(link["kind"] == "street" for link in one_way)
    assert len(_segments(data)) == 56
    assert _crossing_pairs(data) == []
    return net


# Default network.


def test_default_network_has_the_papers_size_and_validates(data: Data) -> None:
    net = _check_invariants(data)
    assert paper_campus_network().to_dict() == net.to_dict()


def test_data_is_exactly_what_the_network_serialises(data: Data) -> None:
    assert Network.from_dict(data).to_dict() == data
    for link in data["links"]:
        assert link["id"] == f"{link['origin']}->{link['destination']}"


def test_link_lengths_are_detoured_straight_line_distances(data: Data) -> None:
    xy = _positions(data)
    lengths = [link["length"] for link in data["links"]]
    assert min(lengths) >= 50.0 and max(lengths) <= 350.0
    assert 100.0 <= statistics.median(lengths) <= 200.0
    for link in data["links"]:
        straight = math.dist(xy[link["origin"]], xy[link["destination"]])
        assert straight - 0.01 <= link["length"] <= straight * 1.15 + 0.01


def test_both_directions_of_a_segment_have_the_same_length_and_kind(data: Data) -> None:
    by_pair = {(link["origin"], link["destination"]): link for link in data["links"]}
    for (o, d), link in by_pair.items():
        back = by_pair.get((d, o))
        if back is not None:
            assert (back["length"], back["kind"]) == (link["length"], link["kind"])


def test_campus_is_about_800_by_500_metres(data: Data) -> None:
    xy = np.array(list(_positions(data).values()))
    assert np.all(xy.min(axis=0) >= [-15.0, -15.0])
    assert np.all(xy.max(axis=0) <= [815.0, 515.0])
    assert np.all(np.ptp(xy, axis=0) >= [780.0, 480.0])


def test_paths_are_two_way_and_one_way_streets_exist(data: Data) -> None:
    one_way = _one_way(data)
    assert one_way and {link["kind"] for link in one_way} == {"street"}
    paths = [link for link in data["links"] if link["kind"] == "path"]
    assert paths and not any(link in one_way for link in paths)


def test_every_node_has_two_neighbours_and_no_node_touches_a_foreign_link(data: Data) -> None:
    xy = _positions(data)
    neighbours: dict[str, set[str]] = {node_id: set() for node_id in xy}
    for a, b in _segments(data):
        neighbours[a].add(b)
        neighbours[b].add(a)
    assert min(len(v) for v in neighbours.values()) >= 2
    for a, b in _segments(data):
        p, q = np.array(xy[a]), np.array(xy[b])
        for node_id, v in xy.items():
            if node_id in (a, b):
                continue
            t = np.clip(np.dot(np.array(v) - p, q - p) / np.dot(q - p, q - p), 0.0, 1.0)
            assert np.linalg.norm(p + t * (q - p) - np.array(v)) > 10.0, (node_id, a, b)


def test_crossing_check_detects_crossings() -> None:
    data: Data = {
        "nodes": [
            {"id": "a", "x": 0.0, "y": 0.0},
            {"id": "b", "x": 100.0, "y": 100.0},
            {"id": "c", "x": 0.0, "y": 100.0},
            {"id": "d", "x": 100.0, "y": 0.0},
            {"id": "e", "x": 50.0, "y": 0.0},
        ],
        "links": [
            {"origin": "a", "destination": "b"},
            {"origin": "c", "destination": "d"},
            {"origin": "a", "destination": "d"},
            {"origin": "e", "destination": "c"},
        ],
    }
    assert len(_crossing_pairs(data)) == 3  # ab x cd, ab x ec, and e touches ad


def test_candidate_routes_per_node_are_plausible() -> None:
    net = paper_campus_network()
    per_node = np.diff(net.route_offsets)
    assert net.routes.shape[1] == PAPER_CAMPUS_ROUTE_LINKS
    assert per_node.min() >= 1
    # The paper precomputed 1056 routes, 32 per node; the engine keeps all non-backtracking
    # 5-link walks up to 256 per node, which on this network gives about 150 per node.
    assert 32 <= per_node.mean() <= 256
    assert net.routes.shape[0] == int(per_node.sum())


def test_route_links_is_passed_through() -> None:
    assert paper_campus_network(route_links=3).routes.shape[1] == 3


# Determinism.


def test_same_seed_gives_identical_data() -> None:
    assert paper_campus_network_data(11) == paper_campus_network_data(11)
    assert paper_campus_network_data() == paper_campus_network_data(2017)
    numpy_seed: Any = np.int64(11)
    assert paper_campus_network_data(numpy_seed) == paper_campus_network_data(11)


def test_different_seeds_give_different_layouts() -> None:
    layouts = [
        tuple((node["x"], node["y"]) for node in paper_campus_network_data(seed)["nodes"])
        for seed in (0, 1, 2, 2017)
    ]
    assert len(set(layouts)) == 4
    links = [tuple(sorted(_segments(paper_campus_network_data(seed)))) for seed in (0, 1, 2, 2017)]
    assert len(set(links)) > 1


@settings(max_examples=30, deadline=None)
@given(st.integers(min_value=0, max_value=10**6))
def test_invariants_hold_for_every_seed(seed: int) -> None:
    data = paper_campus_network_data(seed)
    net = _check_invariants(data)
    assert np.all(np.diff(net.route_offsets) >= 1)


def test_failed_attempts_retry_with_derived_streams(monkeypatch: pytest.MonkeyPatch) -> None:
    original = paper_campus._attempt
    expected = original(np.random.default_rng([5, 2]))
    assert expected is not None
    calls: list[int] = []

    def failing_twice(rng: np.random.Generator) -> Data | None:
        calls.append(1)
        return None if len(calls) <= 2 else original(rng)

    monkeypatch.setattr(paper_campus, "_attempt", failing_twice)
    assert paper_campus_network_data(5) == expected
    assert len(calls) == 3

    monkeypatch.setattr(paper_campus, "_attempt", lambda rng: None)
    with pytest.raises(RuntimeError, match="seed=5"):
        paper_campus_network_data(5)


# Arguments, constants, docs.


@pytest.mark.parametrize("seed", ["1", 1.0, True, None, -1])
def test_bad_seed_is_rejected(seed: Any) -> None:
    with pytest.raises(ValueError, match="seed"):
        paper_campus_network_data(seed)
    with pytest.raises(ValueError, match="seed"):
        paper_campus_network(seed)


@pytest.mark.parametrize("route_links", [0, 2.5, "5"])
def test_bad_route_links_is_rejected(route_links: Any) -> None:
    with pytest.raises(ValueError, match="route_links"):
        paper_campus_network(route_links=route_links)


def test_constants_match_the_paper() -> None:
    assert PAPER_CAMPUS_VEHICLES == 5
    assert PAPER_CAMPUS_HORIZON_S == 300.0
    assert PAPER_CAMPUS_ROUTE_LINKS == 5


def test_package_reexports_the_public_names() -> None:
    from app.scenarios import mit_tech_square

    modules = (paper_campus, mit_tech_square)
    assert set(scenarios.__all__) == {name for m in modules for name in m.__all__}
    for m in modules:
        for name in m.__all__:
            assert getattr(scenarios, name) is getattr(m, name)


def test_docstring_examples_run() -> None:
    result = doctest.testmod(paper_campus)
    assert result.attempted > 0 and result.failed == 0
