"""Pedestrians sampled up front: walking routes, link entries, customers, rate profiles."""

from __future__ import annotations

import bisect
import itertools
import math

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from app.engine import grid_network
from sim_client.world import (
    PedestrianRoute,
    RateProfile,
    constant_profile,
    paper_campus_scenario,
    step_profile,
)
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


# -- time-varying rates (RateProfile) --------------------------------------------------------

_NET = grid_network(3, 3, rng=np.random.default_rng(1))


def _sample(
    profile: RateProfile | None,
    seed: int,
    *,
    gamma: float = 0.05,
    f: float = 0.5,
    duration: float = 600.0,
) -> PedestrianField:
    routes = [
        PedestrianRoute("r0c0", "r2c2", gamma=gamma, customer_fraction=f),
        PedestrianRoute("r2c0", "r0c1", gamma=gamma / 2, customer_fraction=f),
    ]
    rngs = np.random.default_rng(seed).spawn(2)
    return PedestrianField(
        _NET, routes, duration_s=duration, wait_s=30.0, rngs=rngs, profile=profile
    )


def _snapshot(field: PedestrianField) -> tuple[object, ...]:
    return (
        field.link_entries,
        field.node_arrivals,
        field.customer_times,
        [(c.index, c.route, c.node, c.destination, c.time) for c in field.customers],
    )


@pytest.mark.parametrize("seed", [0, 1, 2])
def test_a_constant_profile_draws_exactly_like_none(seed: int) -> None:
    base = _snapshot(_sample(None, seed))
    assert _snapshot(_sample(constant_profile(), seed)) == base
    ones = RateProfile("ones", (0.0, 100.0, 350.0), ((1.0, 1.0, 1.0), (1.0, 1.0, 1.0)))
    assert _snapshot(_sample(ones, seed)) == base
    # ...whereas the piecewise sampler, even with factors 1, draws differently.
    almost = RateProfile("almost", (0.0, 100.0), ((1.0, 1.0), (1.0, 1.0 + 1e-15)))
    assert _snapshot(_sample(almost, seed)) != base


def test_sampling_with_a_profile_is_reproducible() -> None:
    p = step_profile(600.0)
    assert _snapshot(_sample(p, 5)) == _snapshot(_sample(p, 5))
    assert _snapshot(_sample(p, 5)) != _snapshot(_sample(p, 6))


def test_the_warm_up_and_the_tail_follow_the_first_and_last_pieces() -> None:
    route = PedestrianRoute("r0c0", "r2c2", gamma=0.05)

    def starts(p: RateProfile) -> tuple[list[float], list[float]]:
        rngs = [np.random.default_rng(3)]
        field = PedestrianField(_NET, [route], duration_s=600.0, wait_s=30.0, rngs=rngs, profile=p)
        (links,) = field.route_links
        return field.node_arrivals[field._link_origin[links[0]]], field.link_entries[links[-1]]

    # Nobody starts before 100 s nor after 400 s: the warm-up and the tail are empty.
    first, last = starts(RateProfile("window", (0.0, 100.0, 400.0), ((0.0, 3.0, 0.0),)))
    assert first and all(100.0 <= t < 400.0 for t in first)
    assert all(t > 100.0 for t in last)
    # A busy first piece fills the warm-up, an empty last piece leaves the tail empty.
    first, last = starts(RateProfile("busy", (0.0, 300.0), ((5.0, 0.0),)))
    assert first[0] < 0.0 and all(t < 300.0 for t in first)
    assert last[0] < 0.0
    # ...and the other way round.
    first, _ = starts(RateProfile("late", (0.0, 300.0), ((0.0, 5.0),)))
    assert first[0] >= 300.0 and first[-1] >= 600.0


_FACTORS = st.floats(0.0, 3.0, allow_nan=False)


@settings(max_examples=12, deadline=None, derandomize=True)
@given(
    cuts=st.lists(st.floats(20.0, 580.0), min_size=1, max_size=3, unique=True),
    data=st.data(),
    gamma=st.floats(0.02, 0.1),
)
def test_counts_per_piece_match_the_intensity(
    cuts: list[float], data: st.DataObject, gamma: float
) -> None:
    """Over 100 seeds, each piece's customers (all pedestrians are) total ~ Poisson(N m)."""
    breaks = (0.0, *sorted(cuts))
    factors = tuple(data.draw(st.tuples(*[_FACTORS] * len(breaks))) for _ in range(2))
    p = RateProfile("random", breaks, factors)
    n_seeds = 100
    totals: dict[tuple[int, int], int] = {}
    for seed in range(n_seeds):
        field = _sample(p, seed, gamma=gamma, f=1.0)
        for c in field.customers:
            key = (c.route, max(bisect.bisect_right(breaks, c.time) - 1, 0))
            totals[key] = totals.get(key, 0) + 1
    for r, rate in enumerate((gamma, gamma / 2)):
        for k, (t0, t1, f) in enumerate(p.pieces(r, 0.0, 600.0)):
            expected = n_seeds * rate * f * (t1 - t0)
            got = totals.get((r, k), 0)
            if expected == 0.0:
                assert got == 0
            else:
                assert abs(got - expected) <= 5.0 * math.sqrt(expected) + 1.0, (r, k, f)


def test_node_rates_follow_the_profile() -> None:
    routes = [
        PedestrianRoute("r0c0", "r2c2", gamma=0.05, customer_fraction=1.0),
        PedestrianRoute("r2c0", "r0c1", gamma=0.02, customer_fraction=0.5),
    ]
    net = grid_network(3, 3)
    base = node_customer_rates(net, routes)
    p = step_profile(600.0)
    assert node_customer_rates(net, routes, profile=constant_profile(), at=5.0) == base
    early = node_customer_rates(net, routes, profile=p, at=10.0)
    late = node_customer_rates(net, routes, profile=p, at=300.0)
    assert early[0] == pytest.approx(1.5 * base[0]) and late[0] == pytest.approx(0.5 * base[0])
    assert early[6] == pytest.approx(0.5 * base[6]) and late[6] == pytest.approx(1.5 * base[6])
    assert node_customer_rates(net, routes, profile=p, duration_s=600.0) == pytest.approx(base)
    with pytest.raises(ValueError, match="at or duration_s"):
        node_customer_rates(net, routes, profile=p)
