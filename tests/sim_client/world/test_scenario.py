"""Scenarios: the paper-campus routes and argument checks."""

from __future__ import annotations

import dataclasses

import pytest

from app.scenarios import paper_campus_network_data
from sim_client.world import (
    PedestrianRoute,
    Scenario,
    constant_profile,
    diurnal_profile,
    paper_campus_scenario,
    random_routes_scenario,
    step_profile,
)


def test_paper_campus_routes_follow_the_paper() -> None:
    s = paper_campus_scenario()
    assert s.name == "paper-campus"
    assert (s.n_vehicles, s.duration_s, s.horizon_s, s.route_links) == (5, 3600.0, 300.0, 5)
    assert (s.walk_speed, s.wait_s, s.pickup_radius_m) == (1.5, 30.0, 20.0)
    assert len(s.routes) == 10
    assert len({r.origin for r in s.routes}) == 10
    assert all(r.origin != r.destination for r in s.routes)
    assert all(r.gamma == pytest.approx(1 / 60) for r in s.routes)
    assert sorted(r.customer_fraction for r in s.routes) == [0.0] * 7 + [0.5] * 3
    nodes = {n["id"] for n in s.network_data["nodes"]}
    assert {r.origin for r in s.routes} | {r.destination for r in s.routes} <= nodes
    assert s.network().n_links == 106


def test_paper_campus_is_fixed_by_its_seeds() -> None:
    assert paper_campus_scenario(seed=3) == paper_campus_scenario(seed=3)
    assert paper_campus_scenario(seed=3).routes != paper_campus_scenario(seed=4).routes
    other = paper_campus_scenario(network_seed=5)
    assert other.network_data == paper_campus_network_data(5)
    with pytest.raises(ValueError, match="seed"):
        paper_campus_scenario(seed=-1)


def test_route_and_scenario_arguments_are_checked() -> None:
    with pytest.raises(ValueError, match="destination"):
        PedestrianRoute("a", "a", gamma=1.0)
    with pytest.raises(ValueError, match="gamma"):
        PedestrianRoute("a", "b", gamma=-1.0)
    with pytest.raises(ValueError, match="customer_fraction"):
        PedestrianRoute("a", "b", gamma=1.0, customer_fraction=1.5)
    s = paper_campus_scenario()
    with pytest.raises(ValueError, match="unknown node 'zz'"):
        dataclasses.replace(s, routes=(PedestrianRoute("zz", "n00", gamma=1.0),))
    with pytest.raises(ValueError, match="n_vehicles"):
        dataclasses.replace(s, n_vehicles=0)
    with pytest.raises(ValueError, match="exceeds"):
        dataclasses.replace(s, n_vehicles=34)
    with pytest.raises(ValueError, match="duration_s"):
        dataclasses.replace(s, duration_s=0.0)
    with pytest.raises(ValueError, match="wait_s"):
        dataclasses.replace(s, wait_s=-1.0)
    with pytest.raises(ValueError, match="network_data"):
        Scenario(network_data=[], routes=())  # type: ignore[arg-type]


def test_random_routes_on_any_network() -> None:
    data = paper_campus_network_data(7)
    s = random_routes_scenario(data, name="x", seed=3)
    assert s.name == "x" and s.network_data == data
    assert s.routes == paper_campus_scenario(seed=3, network_seed=7).routes
    small = {"nodes": data["nodes"][:9], "links": []}
    with pytest.raises(ValueError, match="at least 10 nodes"):
        random_routes_scenario(small, seed=0)


def test_the_profile_is_checked_against_the_duration() -> None:
    s = paper_campus_scenario()
    assert s.profile is None
    assert dataclasses.replace(s, profile=constant_profile()).profile == constant_profile()
    long = dataclasses.replace(s, duration_s=4 * 3600.0, profile=diurnal_profile(4 * 3600.0))
    assert long.profile is not None and long.profile.name == "diurnal"
    with pytest.raises(ValueError, match=r"Scenario\.profile must be a RateProfile"):
        dataclasses.replace(s, profile="step")  # type: ignore[arg-type]
    with pytest.raises(ValueError, match=r"Scenario\.profile: its last break"):
        dataclasses.replace(s, profile=step_profile(8000.0))
    with pytest.raises(ValueError, match=r"Scenario\.profile: its last break"):
        dataclasses.replace(long, duration_s=3600.0)
