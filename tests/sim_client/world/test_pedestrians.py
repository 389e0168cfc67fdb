"""Pedestrians sampled up front: walking routes, link entries, customers."""

from __future__ import annotations

import itertools

import numpy as np
import pytest

from app.engine import grid_network
from sim_client.world import PedestrianRoute, paper_campus_scenario
from sim_client.world._pedestrians import PedestrianField, node_customer_rates, walk_path


def test_walk_path_is_a_fastest_walk() -> None:
    net = paper_campus_scenario().network()
    for o, d in [(0, 32), (5, 17), (30, 2), (11, 12)]:
        links = walk_path(net, o, d)
        assert int(net.link_origin[links[0]]) == o
        assert int(net.link_destination[links[-1]]) == d
        for a, b in itertools.pairwise(links):
            assert net.link_destination[a] == net.link_origin[b]
        total = float(net.link_walk_time[links].sum())
        assert total == pytest.approx(float(net.walk_time[o, d]))
    assert walk_path(net, 3, 3) == []


def _field(f: float, seed: int = 0) -> tuple[PedestrianField, list[PedestrianRoute]]:
    net = grid_network(3, 3, rng=np.random.default_rng(1))
    routes = [
        PedestrianRoute("r0c0", "r2c2", gamma=0.05, customer_fraction=f),
        PedestrianRoute("r2c0", "r0c1", gamma=0.02, customer_fraction=0.0),
    ]
    rngs = np.random.default_rng(seed).spawn(2)
    return PedestrianField(net, routes, duration_s=600.0, wait_s=30.0, rngs=rngs), routes


def test_entries_follow_each_route_and_start_before_the_episode() -> None:
    field, _ = _field(0.0)
    for links in field.route_links:
        for link in links:
            entries = field.link_entries[link]
            assert entries == sorted(entries)
            assert entries[0] < 0.0 < entries[-1]
    used = {link for links in field.route_links for link in links}
    assert all(not field.link_entries[k] for k in range(len(field.link_entries)) if k not in used)
    assert field.customers == []


def test_counting_intervals() -> None:
    field, _ = _field(0.0)
    link = field.route_links[0][1]
    entries = field.link_entries[link]
    a, b = entries[3], entries[7]
    assert field.link_count(link, a, b) == 4  # half-open (a, b], like node_count
    node = field._link_origin[link]
    arrivals = field.node_arrivals[node]
    assert len(arrivals) >= 8
    assert field.node_count(node, arrivals[3], arrivals[7]) == 4  # half-open (a, b]


def test_customers_wait_at_their_origin_and_walk_later() -> None:
    field, routes = _field(1.0, seed=4)
    origin = field.route_links[0][0]
    first_node = 0  # r0c0
    assert field.customers and all(c.node == first_node for c in field.customers)
    assert all(0.0 <= c.time < 600.0 for c in field.customers)
    assert [c.time for c in field.customers] == sorted(c.time for c in field.customers)
    # With every pedestrian of route 0 a customer, the origin sees no episode arrivals.
    assert all(t < 0.0 for t in field.node_arrivals[first_node])
    c = field.customers[0]
    before = field.link_count(origin, c.time, c.time + 1e9)
    second = field.route_links[0][1]
    nodes_before = len(field.node_arrivals[int(field._link_origin[second])])
    field.walk_customer(c)
    assert field.link_count(origin, c.time, c.time + 1e9) == before + 1
    assert c.time + 30.0 in field.link_entries[origin]
    assert field.link_entries[origin] == sorted(field.link_entries[origin])
    assert all(t < 0.0 for t in field.node_arrivals[first_node])
    assert len(field.node_arrivals[int(field._link_origin[second])]) == nodes_before + 1
    assert field.customers_between(first_node, 0.0, 600.0) == len(field.customers)
    rates = node_customer_rates(grid_network(3, 3), routes)
    assert rates[0] == pytest.approx(3.0) and sum(rates) == pytest.approx(3.0)
