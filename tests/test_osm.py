"""OpenStreetMap import (app.osm) and ``hailfleet network import-osm``."""

from __future__ import annotations

import itertools
import json
import math
import subprocess
import sys
from collections.abc import Mapping, Sequence
from pathlib import Path
from typing import Any

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from app import cli
from app.engine import Network
from app.osm import (
    EARTH_RADIUS_M,
    OSM_ATTRIBUTION,
    BBox,
    OsmExtract,
    highway_kind,
    osm_network_data,
    parse_osm,
    read_osm,
)

LAT0, LON0 = 42.36, -71.09
Data = dict[str, list[dict[str, Any]]]
Way = tuple[str, Sequence[str], Mapping[str, str]]


def _lat_lon(x: float, y: float) -> tuple[float, float]:
    """Degrees of the point ``x`` m east and ``y`` m north of (LAT0, LON0)."""
    lat = LAT0 + math.degrees(y / EARTH_RADIUS_M)
    lon = LON0 + math.degrees(x / (EARTH_RADIUS_M * math.cos(math.radians(LAT0))))
    return lat, lon


def _osm(
    nodes: Mapping[str, tuple[float, float]],
    ways: Sequence[Way],
    *,
    bounds: tuple[float, float, float, float] | None = None,
) -> str:
    """OSM XML with nodes at ``(x, y)`` metres about (LAT0, LON0); bounds as metres W,S,E,N."""
    lines = ['<?xml version="1.0" encoding="UTF-8"?>', '<osm version="0.6">']
    if bounds is not None:
        (s, w), (n, e) = _lat_lon(bounds[0], bounds[1]), _lat_lon(bounds[2], bounds[3])
        lines.append(f'<bounds minlat="{s!r}" minlon="{w!r}" maxlat="{n!r}" maxlon="{e!r}"/>')
    for node_id, (x, y) in nodes.items():
        lat, lon = _lat_lon(x, y)
        lines.append(f'<node id="{node_id}" lat="{lat!r}" lon="{lon!r}"/>')
    for way_id, refs, tags in ways:
        lines.append(f'<way id="{way_id}">')
        lines += [f'<nd ref="{ref}"/>' for ref in refs]
        lines += [f'<tag k="{k}" v="{v}"/>' for k, v in tags.items()]
        lines.append("</way>")
    lines.append("</osm>")
    return "\n".join(lines)


def _import(
    nodes: Mapping[str, tuple[float, float]],
    ways: Sequence[Way],
    *,
    bounds: tuple[float, float, float, float] | None = None,
    bbox: BBox | None = None,
) -> Data:
    data = osm_network_data(parse_osm(_osm(nodes, ways, bounds=bounds)), bbox=bbox)
    Network.from_dict(data)
    return data


def _links(data: Data) -> dict[tuple[str, str], dict[str, Any]]:
    return {(link["origin"], link["destination"]): link for link in data["links"]}


def _node_ids(data: Data) -> set[str]:
    return {node["id"] for node in data["nodes"]}


STREET = {"highway": "residential"}
FOOTWAY = {"highway": "footway"}

# A 100 m square a-b-c-d (counter-clockwise from the south-west) with a centre e joined to
# every corner by a footway, so that every corner is a junction.
SQUARE = {"a": (0.0, 0.0), "b": (100.0, 0.0), "c": (100.0, 100.0), "d": (0.0, 100.0)}
SQUARE_NODES = {**SQUARE, "e": (50.0, 50.0)}
SPOKES: list[Way] = [(f"s{k}", [k, "e"], FOOTWAY) for k in SQUARE]


# Parsing


def test_parse_reads_nodes_ways_and_bounds() -> None:
    xml = """<osm version="0.6">
      <bounds minlat="1.0" minlon="2.0" maxlat="1.5" maxlon="2.5"/>
      <node id="1" lat="1.1" lon="2.1"><tag k="highway" v="traffic_signals"/></node>
      <node id="2" lat="1.2" lon="2.2"/>
      <node id="3" lat="1.3" lon="2.3" action="delete"/>
      <node id="4" lat="1.4" lon="2.4" visible="false"/>
      <way id="9"><nd ref="1"/><nd ref="2"/><tag k="highway" v="footway"/></way>
      <way id="8" action="delete"><nd ref="1"/><nd ref="2"/></way>
      <relation id="5"><member type="way" ref="9" role=""/><tag k="type" v="route"/></relation>
    </osm>"""
    extract = parse_osm(xml)
    assert dict(extract.nodes) == {"1": (1.1, 2.1), "2": (1.2, 2.2)}
    assert [(w.id, w.nodes, dict(w.tags)) for w in extract.ways] == [
        ("9", ("1", "2"), {"highway": "footway"})
    ]
    assert extract.bounds == BBox(2.0, 1.0, 2.5, 1.5)
    assert parse_osm(xml.encode()) == extract


def test_read_osm_matches_parse_osm(tmp_path: Path) -> None:
    xml = _osm(SQUARE_NODES, [("w", ["a", "b", "c"], STREET)], bounds=(-10, -10, 110, 110))
    path = tmp_path / "x.osm"
    path.write_text(xml)
    assert read_osm(path) == parse_osm(xml)


@pytest.mark.parametrize(
    ("xml", "message"),
    [
        ("<osm><node id='1' lat='1'", "not well-formed"),
        ("<gpx/>", "root element is <gpx>"),
        ("<osm><node id='7' lon='1'/></osm>", "node 7: missing 'lat'"),
        ("<osm><node id='7' lat='91' lon='1'/></osm>", "node 7: lat='91' is out of range"),
        ("<osm><node id='7' lat='x' lon='1'/></osm>", "node 7: lat='x' is not a number"),
        ("<osm><bounds minlat='2' minlon='0' maxlat='1' maxlon='1'/></osm>", "bbox south"),
    ],
)
def test_parse_rejects_bad_documents(xml: str, message: str) -> None:
    with pytest.raises(ValueError, match=message):
        parse_osm(xml)


def test_parse_rejects_a_non_text_argument() -> None:
    with pytest.raises(ValueError, match="xml must be a str or bytes"):
        parse_osm(3)  # type: ignore[arg-type]


def test_read_osm_missing_file_is_an_os_error(tmp_path: Path) -> None:
    with pytest.raises(OSError):
        read_osm(tmp_path / "absent.osm")


# Bounding boxes


def test_bbox_parse_and_contains() -> None:
    box = BBox.parse(" -71.1, 42.3,-71.0 ,42.4")
    assert box == BBox(-71.1, 42.3, -71.0, 42.4)
    assert box.centre == pytest.approx((42.35, -71.05))
    assert box.contains(42.3, -71.1) and box.contains(42.4, -71.0)
    assert not box.contains(42.41, -71.05) and not box.contains(42.35, -71.11)


@pytest.mark.parametrize(
    ("text", "message"),
    [
        ("1,2,3", "WEST,SOUTH,EAST,NORTH"),
        ("1,2,x,4", "four numbers"),
        ("3,0,1,1", "west"),
        ("0,1,1,1", "south"),
        ("0,-95,1,1", "south must be in"),
        ("0,0,181,1", "east must be in"),
        ("0,0,nan,1", "east must be in"),
    ],
)
def test_bbox_rejects_bad_boxes(text: str, message: str) -> None:
    with pytest.raises(ValueError, match=message):
        BBox.parse(text)


# Kinds


@pytest.mark.parametrize(
    ("tags", "kind"),
    [
        ({"highway": "secondary"}, "street"),
        ({"highway": "residential"}, "street"),
        ({"highway": "living_street"}, "street"),
        ({"highway": "service"}, "street"),
        ({"highway": "service", "service": "parking_aisle"}, None),
        ({"highway": "service", "service": "driveway"}, None),
        ({"highway": "footway"}, "path"),
        ({"highway": "pedestrian"}, "path"),
        ({"highway": "cycleway"}, "path"),
        ({"highway": "path"}, "path"),
        ({"highway": "pedestrian", "area": "yes"}, None),
        ({"highway": "footway", "access": "private"}, None),
        ({"highway": "steps"}, None),
        ({"highway": "motorway"}, None),
        ({"highway": "construction"}, None),
        ({"building": "yes"}, None),
    ],
)
def test_highway_kind(tags: dict[str, str], kind: str | None) -> None:
    assert highway_kind(tags) == kind


# The network


def test_a_chain_becomes_one_link_of_the_polyline_length() -> None:
    nodes = {"a": (0.0, 0.0), "m1": (60.0, 0.0), "m2": (60.0, 80.0), "b": (120.0, 80.0)}
    data = _import(nodes, [("w1", ["a", "m1", "m2"], STREET), ("w2", ["m2", "b"], STREET)])
    assert _node_ids(data) == {"a", "b"}
    links = _links(data)
    assert set(links) == {("a", "b"), ("b", "a")}
    assert links["a", "b"]["length"] == pytest.approx(200.0, abs=0.02)
    assert links["a", "b"]["id"] == "a->b" and links["a", "b"]["kind"] == "street"


def test_nodes_are_projected_about_the_box_centre() -> None:
    data = _import(
        SQUARE_NODES,
        [("w", ["a", "b", "c", "d", "a"], STREET), *SPOKES],
        bounds=(-20, -20, 120, 120),
    )
    xy = {node["id"]: (node["x"], node["y"]) for node in data["nodes"]}
    for k, (x, y) in SQUARE_NODES.items():
        assert xy[k] == pytest.approx((x - 50.0, y - 50.0), abs=0.02)
    assert _links(data)["a", "b"]["length"] == pytest.approx(100.0, abs=0.02)


def test_projection_scales_longitude_by_the_cosine_of_latitude() -> None:
    xml = """<osm><node id="1" lat="60.0" lon="10.0"/><node id="2" lat="60.0" lon="10.002"/>
      <way id="3"><nd ref="1"/><nd ref="2"/><tag k="highway" v="footway"/></way></osm>"""
    data = osm_network_data(parse_osm(xml))
    metres = EARTH_RADIUS_M * math.radians(0.002) * 0.5
    assert _links(data)["1", "2"]["length"] == pytest.approx(metres, abs=0.01)
    assert [node["x"] for node in data["nodes"]] == pytest.approx(
        [-metres / 2, metres / 2], abs=0.01
    )
    assert [node["y"] for node in data["nodes"]] == [0.0, 0.0]


def test_oneway_streets_keep_their_direction_and_paths_go_both_ways() -> None:
    ways: list[Way] = [
        ("ab", ["a", "b"], {**STREET, "oneway": "yes"}),
        ("bc", ["b", "c"], STREET),
        ("cd", ["c", "d"], {**STREET, "oneway": "-1"}),
        ("da", ["d", "a"], {"highway": "footway", "oneway": "yes"}),
        *SPOKES,
    ]
    links = _links(_import(SQUARE_NODES, ways))
    assert ("a", "b") in links and ("b", "a") not in links
    assert ("d", "c") in links and ("c", "d") not in links
    assert {("b", "c"), ("c", "b"), ("d", "a"), ("a", "d")} <= set(links)
    assert {links[k, "e"]["kind"] for k in SQUARE} == {"path"}
    assert {links["e", k]["kind"] for k in SQUARE} == {"path"}
    assert links["a", "b"]["kind"] == "street" and links["a", "d"]["kind"] == "path"
    assert len(links) == 1 + 2 + 1 + 2 + 8


@pytest.mark.parametrize(
    ("tags", "arcs"),
    [
        ({"oneway": "true"}, {("a", "b")}),
        ({"oneway": "1"}, {("a", "b")}),
        ({"oneway": "reverse"}, {("b", "a")}),
        ({"oneway": "no"}, {("a", "b"), ("b", "a")}),
        ({"oneway": "alternating"}, {("a", "b"), ("b", "a")}),
        ({"oneway": "reversible"}, set()),
        ({"junction": "roundabout"}, {("a", "b")}),
        ({"junction": "roundabout", "oneway": "no"}, {("a", "b"), ("b", "a")}),
    ],
)
def test_oneway_values(tags: dict[str, str], arcs: set[tuple[str, str]]) -> None:
    ways: list[Way] = [
        ("ab", ["a", "b"], {**STREET, **tags}),
        ("rest", ["b", "c", "d", "a"], STREET),
        *SPOKES,
    ]
    links = _links(_import(SQUARE_NODES, ways))
    assert {arc for arc in links if set(arc) == {"a", "b"}} == arcs


def test_a_change_of_kind_or_direction_keeps_the_node() -> None:
    nodes = {"a": (0.0, 0.0), "m": (50.0, 0.0), "b": (100.0, 0.0)}
    kinds = _import(nodes, [("w1", ["a", "m"], STREET), ("w2", ["m", "b"], FOOTWAY)])
    assert _node_ids(kinds) == {"a", "m", "b"}
    assert _links(kinds)["a", "m"]["kind"] == "street"
    assert _links(kinds)["m", "b"]["kind"] == "path"
    nodes = {**nodes, "c": (100.0, 50.0), "d": (0.0, 50.0)}
    ways: list[Way] = [
        ("w1", ["a", "m"], STREET),
        ("w2", ["m", "b"], {**STREET, "oneway": "yes"}),
        ("w3", ["b", "c", "d", "a"], {**STREET, "oneway": "yes"}),
    ]
    # m joins a two-way and a one-way segment, so it stays; b, c and d pass the one-way flow
    # through.  The one-way chain m -> a repeats the direction of the two-way street a - m, so
    # it is split at its inner node nearest the middle: c, 100 m along its 250 m.
    direction = _import(nodes, ways)
    assert _node_ids(direction) == {"a", "m", "c"}
    links = _links(direction)
    assert set(links) == {("a", "m"), ("m", "a"), ("m", "c"), ("c", "a")}
    assert links["m", "c"]["length"] == pytest.approx(100.0, abs=0.02)
    assert links["c", "a"]["length"] == pytest.approx(150.0, abs=0.02)


def test_clipping_to_the_file_bounds() -> None:
    nodes = {**SQUARE_NODES, "far": (400.0, 0.0), "out": (50.0, -300.0)}
    ways: list[Way] = [
        ("ring", ["a", "b", "c", "d", "a"], STREET),
        ("long", ["b", "far"], STREET),
        ("through", ["out", "a", "e", "c"], FOOTWAY),
    ]
    data = _import(nodes, ways, bounds=(-10, -10, 110, 110))
    # The parts outside the box are cut off, which leaves b and d inside the ring's two
    # chains from a to c; one of them is split to keep them apart.
    assert _node_ids(data) in ({"a", "b", "c", "e"}, {"a", "c", "d", "e"})
    assert _links(data)["a", "e"]["length"] == pytest.approx(50 * math.sqrt(2), abs=0.02)
    streets = [link["length"] for link in data["links"] if link["kind"] == "street"]
    assert sum(streets) == pytest.approx(2 * 400.0, abs=0.05)
    unclipped = _import(nodes, ways)
    assert {"far", "out"} <= _node_ids(unclipped)


def test_an_explicit_bbox_replaces_the_file_bounds() -> None:
    nodes = {**SQUARE_NODES, "f": (200.0, 0.0), "g": (200.0, 100.0)}
    ways: list[Way] = [
        ("ring", ["a", "b", "c", "d", "a"], STREET),
        ("east", ["b", "f", "g", "c"], STREET),
    ]
    wide = _import(nodes, ways, bounds=(-10, -10, 110, 110), bbox=BBox(*_box(-10, -10, 210, 110)))
    assert sum(link["length"] for link in wide["links"]) == pytest.approx(2 * 700.0, abs=0.1)
    narrow = _import(nodes, ways, bounds=(-10, -10, 210, 110), bbox=BBox(*_box(-10, -10, 110, 110)))
    assert _node_ids(narrow) <= {"a", "b", "c", "d"}
    assert sum(link["length"] for link in narrow["links"]) == pytest.approx(2 * 400.0, abs=0.1)


def _box(west: float, south: float, east: float, north: float) -> tuple[float, ...]:
    (s, w), (n, e) = _lat_lon(west, south), _lat_lon(east, north)
    return w, s, e, n


def test_a_way_with_missing_nodes_is_cut_at_them() -> None:
    ways: list[Way] = [
        ("ring", ["a", "b", "c", "d", "a"], STREET),
        ("diag", ["a", "e", "ghost", "c"], FOOTWAY),
        ("stub", ["e", "b"], FOOTWAY),
    ]
    data = _import(SQUARE_NODES, ways)
    links = _links(data)
    assert ("e", "c") not in links and ("c", "e") not in links
    assert {("a", "e"), ("e", "a"), ("e", "b"), ("b", "e")} <= set(links)
    assert "ghost" not in _node_ids(data)


def test_only_the_largest_strongly_connected_component_is_kept() -> None:
    nodes = {
        **SQUARE_NODES,
        "z": (-100.0, 0.0),
        "y": (-100.0, -100.0),
        "p": (500.0, 500.0),
        "q": (600.0, 500.0),
    }
    ways: list[Way] = [
        ("ring", ["a", "b", "c", "d", "a"], STREET),
        *SPOKES,
        ("in", ["z", "a"], {**STREET, "oneway": "yes"}),
        ("out", ["d", "y"], {**STREET, "oneway": "yes"}),
        ("island", ["p", "q"], FOOTWAY),
    ]
    data = _import(nodes, ways)
    assert _node_ids(data) == set(SQUARE_NODES)
    # z, y, p and q are gone, and no link involves them.
    assert all(set(arc) <= set(SQUARE_NODES) for arc in _links(data))


def test_a_junction_left_with_two_segments_by_the_component_cut_is_merged() -> None:
    nodes = {"a": (0.0, 0.0), "m": (50.0, 0.0), "b": (100.0, 0.0), "z": (50.0, -50.0)}
    ways: list[Way] = [
        ("main", ["a", "m", "b"], STREET),
        ("dead", ["z", "m"], {**STREET, "oneway": "yes"}),
    ]
    data = _import(nodes, ways)
    assert _node_ids(data) == {"a", "b"}
    assert _links(data)["a", "b"]["length"] == pytest.approx(100.0, abs=0.02)


def test_parallel_chains_are_split_not_merged() -> None:
    # A straight street a-b and a footway from a to b around m1, m2: the footway is split at
    # the inner node nearest its middle, so that both survive as distinct links.
    nodes = {"a": (0.0, 0.0), "b": (100.0, 0.0), "m1": (0.0, 60.0), "m2": (100.0, 60.0)}
    ways: list[Way] = [("street", ["a", "b"], STREET), ("detour", ["a", "m1", "m2", "b"], FOOTWAY)]
    data = _import(nodes, ways)
    links = _links(data)
    assert links["a", "b"]["kind"] == "street"
    assert links["a", "b"]["length"] == pytest.approx(100.0, abs=0.02)
    split = [k for k in ("m1", "m2") if k in _node_ids(data)]
    assert len(split) == 1
    total = sum(links[arc]["length"] for arc in (("a", split[0]), (split[0], "b")))
    assert total == pytest.approx(220.0, abs=0.05)


def test_a_footway_on_the_same_nodes_as_a_street_gives_way_to_it() -> None:
    ways: list[Way] = [
        ("ring", ["a", "b", "c", "d", "a"], STREET),
        ("walk", ["a", "b"], FOOTWAY),
        ("one", ["c", "d"], {**STREET, "oneway": "yes"}),
        *SPOKES,
    ]
    links = _links(_import(SQUARE_NODES, ways))
    assert links["a", "b"]["kind"] == "street" and links["b", "a"]["kind"] == "street"
    assert links["c", "d"]["kind"] == "street"


def test_a_direct_path_keeps_the_direction_a_oneway_street_leaves_free() -> None:
    ways: list[Way] = [
        ("one", ["a", "b"], {**STREET, "oneway": "yes"}),
        ("walk", ["a", "b"], FOOTWAY),
        ("rest", ["b", "c", "d", "a"], STREET),
        *SPOKES,
    ]
    links = _links(_import(SQUARE_NODES, ways))
    assert links["a", "b"]["kind"] == "street"
    assert links["b", "a"]["kind"] == "path"


def test_a_loop_back_to_its_junction_is_kept_as_two_links_each_way() -> None:
    nodes = {
        "a": (0.0, 0.0),
        "b": (100.0, 0.0),
        "l1": (150.0, 50.0),
        "l2": (200.0, 0.0),
        "l3": (150.0, -50.0),
    }
    ways: list[Way] = [("in", ["a", "b"], STREET), ("loop", ["b", "l1", "l2", "l3", "b"], FOOTWAY)]
    data = _import(nodes, ways)
    assert "l2" in _node_ids(data)
    links = _links(data)
    assert {("b", "l2"), ("l2", "b")} <= set(links)
    loop = [link["length"] for arc, link in links.items() if "a" not in arc]
    assert sum(loop) == pytest.approx(2 * 4 * 50 * math.sqrt(2), abs=0.1)


def test_a_oneway_loop_alone_is_split_into_a_cycle() -> None:
    ways: list[Way] = [("ring", ["a", "b", "c", "d", "a"], {**STREET, "oneway": "yes"})]
    data = _import(SQUARE_NODES, ways)
    assert len(data["nodes"]) == 2 and len(data["links"]) == 2
    assert sum(link["length"] for link in data["links"]) == pytest.approx(400.0, abs=0.05)


def test_the_result_does_not_depend_on_the_order_of_ways() -> None:
    ways: list[Way] = [
        ("ring", ["a", "b", "c", "d", "a"], STREET),
        ("walk", ["a", "b"], FOOTWAY),
        ("diag", ["a", "e", "c"], FOOTWAY),
        ("one", ["d", "e"], {**STREET, "oneway": "yes"}),
    ]
    assert _import(SQUARE_NODES, ways) == _import(SQUARE_NODES, ways[::-1])


@pytest.mark.parametrize(
    ("ways", "message"),
    [
        ([("b", ["a", "b"], {"building": "yes"})], "no street or path segment"),
        ([("w", ["a", "b", "c"], {**STREET, "oneway": "yes"})], "no two nodes"),
    ],
)
def test_imports_without_a_network_are_rejected(ways: list[Way], message: str) -> None:
    with pytest.raises(ValueError, match=message):
        _import(SQUARE_NODES, ways)


def test_bad_arguments_are_named() -> None:
    with pytest.raises(ValueError, match="extract must be an OsmExtract"):
        osm_network_data({"nodes": {}})  # type: ignore[arg-type]
    with pytest.raises(ValueError, match="bbox must be a BBox"):
        osm_network_data(OsmExtract({}, ()), bbox=(0, 0, 1, 1))  # type: ignore[arg-type]


@st.composite
def _grids(draw: st.DrawFn) -> tuple[dict[str, tuple[float, float]], list[Way]]:
    """Random ways over a jittered 5 x 5 grid, with random kinds, directions, missing nodes."""
    nodes = {
        f"{r}{c}": (c * 80.0 + draw(st.floats(-20, 20)), r * 80.0 + draw(st.floats(-20, 20)))
        for r in range(5)
        for c in range(5)
    }
    keys = [*nodes, "ghost"]
    ways: list[Way] = []
    for i in range(draw(st.integers(1, 14))):
        refs = draw(st.lists(st.sampled_from(keys), min_size=2, max_size=6))
        tags = draw(
            st.sampled_from(
                [
                    STREET,
                    FOOTWAY,
                    {**STREET, "oneway": "yes"},
                    {**STREET, "oneway": "-1"},
                    {"highway": "steps"},
                ]
            )
        )
        ways.append((f"w{i}", refs, tags))
    return nodes, ways


@settings(max_examples=60, deadline=None)
@given(_grids())
def test_any_import_is_a_valid_network_with_honest_lengths(
    grid: tuple[dict[str, tuple[float, float]], list[Way]],
) -> None:
    nodes, ways = grid
    try:
        data = osm_network_data(parse_osm(_osm(nodes, ways)))
    except ValueError as exc:
        assert "no street or path segment" in str(exc) or "no two nodes" in str(exc)
        return
    net = Network.from_dict(data)
    assert net.n_links >= 2
    straight = np.hypot(*(net.xy[net.link_origin] - net.xy[net.link_destination]).T)
    assert np.all(net.link_length >= straight - 0.02)
    # Every imported link follows real segments: no link is longer than all ways together.
    assert net.link_length.max() <= sum(_polyline(nodes, refs) for _, refs, _ in ways) + 0.05


def _polyline(nodes: Mapping[str, tuple[float, float]], refs: Sequence[str]) -> float:
    return sum(
        math.dist(nodes[p], nodes[q])
        for p, q in itertools.pairwise(refs)
        if p in nodes and q in nodes
    )


# The command line


def _square_file(tmp_path: Path) -> Path:
    ways: list[Way] = [("ring", ["a", "b", "c", "d", "a"], STREET), *SPOKES]
    path = tmp_path / "square.osm"
    path.write_text(_osm(SQUARE_NODES, ways, bounds=(-10, -10, 110, 110)))
    return path


def test_cli_import_writes_a_network_file(
    tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    out = tmp_path / "net.json"
    assert cli.main(["network", "import-osm", str(_square_file(tmp_path)), "-o", str(out)]) == 0
    assert "5 nodes, 16 links (8 street, 8 path)" in capsys.readouterr().err
    data = json.loads(out.read_text(encoding="utf-8"))
    assert data["name"] == f"square ({OSM_ATTRIBUTION})"
    net = Network.from_dict(data)
    assert (net.n_nodes, net.n_links) == (5, 16)


def test_cli_import_clips_to_a_bbox_and_writes_stdout(
    tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    box = [repr(v) for v in _box(-10, -10, 110, 60)]
    argv = ["network", "import-osm", str(_square_file(tmp_path)), "--bbox", *box, "--name", "x"]
    assert cli.main(argv) == 0
    data = json.loads(capsys.readouterr().out)
    assert data["name"].startswith("x (")
    assert {node["id"] for node in data["nodes"]} == {"a", "b", "e"}


@pytest.mark.parametrize(
    ("extra", "message"),
    [
        (["--bbox", "3", "0", "1", "1"], "bbox west"),
        (["--bbox", "0", "nan", "1", "1"], "bbox south"),
        (["--bbox", "0", "0", "1", "1"], "no street or path"),
    ],
)
def test_cli_import_reports_bad_input(
    tmp_path: Path, capsys: pytest.CaptureFixture[str], extra: list[str], message: str
) -> None:
    assert cli.main(["network", "import-osm", str(_square_file(tmp_path)), *extra]) == 2
    assert message in capsys.readouterr().err


def test_cli_import_reports_a_missing_file(
    tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    assert cli.main(["network", "import-osm", str(tmp_path / "none.osm")]) == 2
    assert "none.osm" in capsys.readouterr().err


def test_cli_import_then_check_in_real_processes(tmp_path: Path) -> None:
    out = tmp_path / "net.json"
    command = [sys.executable, "-m", "app.cli", "network"]
    imported = subprocess.run(
        [*command, "import-osm", str(_square_file(tmp_path)), "-o", str(out)],
        capture_output=True,
        text=True,
        timeout=60,
        check=False,
    )
    assert imported.returncode == 0, imported.stderr
    checked = subprocess.run(
        [*command, "check", str(out)], capture_output=True, text=True, timeout=60, check=False
    )
    assert checked.returncode == 0, checked.stderr
    assert "5 nodes, 16 links (8 street)" in checked.stdout
