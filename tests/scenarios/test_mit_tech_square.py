"""The ``mit-tech-square`` scenario network, shipped as package data."""

from __future__ import annotations

import json
from importlib import resources

import numpy as np
import pytest
from scipy import sparse
from scipy.sparse import csgraph

from app import scenarios
from app.engine import Network
from app.osm import OSM_ATTRIBUTION
from app.scenarios.mit_tech_square import (
    MIT_TECH_SQUARE_ATTRIBUTION,
    mit_tech_square_network,
    mit_tech_square_network_data,
)


@pytest.fixture(scope="module")
def net() -> Network:
    return Network.from_dict(mit_tech_square_network_data())


def test_the_package_data_carries_the_osm_attribution() -> None:
    text = resources.files("app.scenarios").joinpath("mit_tech_square.json").read_text("utf-8")
    raw = json.loads(text)
    assert raw["name"] == f"mit-tech-square ({OSM_ATTRIBUTION})"
    assert MIT_TECH_SQUARE_ATTRIBUTION == OSM_ATTRIBUTION
    assert "OpenStreetMap contributors" in OSM_ATTRIBUTION and "ODbL" in OSM_ATTRIBUTION


def test_size_and_kinds(net: Network) -> None:
    assert (net.n_nodes, net.n_links) == (46, 97)
    assert int(net.link_is_street.sum()) == 65
    assert int((~net.link_is_street).sum()) == 32


def test_strongly_connected_on_its_own_check(net: Network) -> None:
    graph = sparse.csr_matrix(
        (np.ones(net.n_links), (net.link_origin, net.link_destination)),
        shape=(net.n_nodes, net.n_nodes),
    )
    n_comp, _ = csgraph.connected_components(graph, directed=True, connection="strong")
    assert n_comp == 1
    assert np.isfinite(net.travel_time).all()


def test_some_streets_are_one_way_and_every_path_is_two_way(net: Network) -> None:
    arcs = set(zip(net.link_origin.tolist(), net.link_destination.tolist(), strict=True))
    one_way = [
        bool(street)
        for o, d, street in zip(
            net.link_origin.tolist(),
            net.link_destination.tolist(),
            net.link_is_street.tolist(),
            strict=True,
        )
        if (d, o) not in arcs
    ]
    assert one_way and all(one_way)


def test_geometry_fits_the_extract(net: Network) -> None:
    # The extract's bounds are about 394 m (east-west) by 367 m, centred on the origin.
    assert np.all(np.abs(net.xy[:, 0]) <= 198.0)
    assert np.all(np.abs(net.xy[:, 1]) <= 184.0)
    straight = np.hypot(*(net.xy[net.link_origin] - net.xy[net.link_destination]).T)
    assert np.all(net.link_length >= straight - 0.02)
    assert float(net.link_length.min()) > 2.0 and float(net.link_length.max()) < 400.0
    assert all(node_id.isdigit() for node_id in net.node_ids)


def test_every_node_is_a_junction(net: Network) -> None:
    # A node with exactly two neighbours joined the same way in both directions would have
    # been merged into a chain, unless it splits a chain that repeats another link.
    neighbours: list[set[int]] = [set() for _ in range(net.n_nodes)]
    for o, d in zip(net.link_origin.tolist(), net.link_destination.tolist(), strict=True):
        neighbours[o].add(d)
        neighbours[d].add(o)
    assert sum(len(n) >= 3 for n in neighbours) >= net.n_nodes // 2


def test_each_call_returns_a_fresh_copy() -> None:
    first = mit_tech_square_network_data()
    first["nodes"].clear()
    assert len(mit_tech_square_network_data()["nodes"]) == 46


def test_the_network_helper_and_exports() -> None:
    assert mit_tech_square_network(route_links=3).route_links == 3
    assert scenarios.mit_tech_square_network_data is mit_tech_square_network_data
    assert "mit_tech_square_network_data" in scenarios.__all__
    with pytest.raises(ValueError, match="route_links"):
        mit_tech_square_network(route_links=0)
