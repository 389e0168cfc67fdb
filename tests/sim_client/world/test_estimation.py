"""True rates, the dispatcher's and the stationary counter's estimates, and horizon costs."""

from __future__ import annotations

import dataclasses

import pytest

from app.engine import Prior, grid_network
from sim_client.world import paper_campus_scenario, step_profile
from sim_client.world._estimation import (
    StationaryCounter,
    TrueRates,
    horizon_costs,
    mean_squared_error,
    posterior_rates,
)
from sim_client.world._pedestrians import PedestrianField

NET = grid_network(2, 2)  # every node has two outgoing links


def _empty_field() -> PedestrianField:
    return PedestrianField(NET, (), duration_s=600.0, wait_s=60.0, rngs=())


def test_the_stationary_counter_adds_every_arrival_to_the_prior() -> None:
    field = _empty_field()
    prior = Prior(link_alpha=2.0, link_beta=30.0, fraction_a=1.0, fraction_b=3.0)
    counter = StationaryCounter(NET, prior, field)
    # No arrivals: the prior's mean, a node's rate Gamma(2 * 2, 30) and fraction Beta(1, 3).
    assert counter.customer_rates(0.0) == pytest.approx([4 / 30 * 0.25 * 60] * 4)
    field.customer_times[1].extend([10.0, 20.0])
    field.node_arrivals[1].extend([-5.0, 5.0, 15.0, 95.0])  # before 0 and after t: not seen
    rates = counter.customer_rates(60.0)
    cus, non = 2, 2
    expected = (4 + cus + non) / (30 + 60.0) * (1 + cus) / (1 + 3 + cus + non) * 60.0
    assert rates[1] == pytest.approx(expected)
    assert rates[0] == rates[2] == rates[3] == pytest.approx(4 / 90 * 0.25 * 60)


def test_posterior_rates_follow_the_node_order_and_miss_nothing() -> None:
    posteriors = [
        {"node": "b", "fraction_mean": 0.5, "rate_mean": 0.2},
        {"node": "a", "fraction_mean": 0.25, "rate_mean": 0.1},
    ]
    assert posterior_rates(posteriors, ["a", "b"]) == pytest.approx([1.5, 6.0])
    with pytest.raises(ValueError, match="no posterior for node 'c'"):
        posterior_rates(posteriors, ["a", "c"])


def test_mean_squared_error() -> None:
    assert mean_squared_error([1.0, 2.0, 3.0], [1.0, 0.0, 6.0]) == pytest.approx(13 / 3)
    with pytest.raises(ValueError):
        mean_squared_error([1.0], [1.0, 2.0])


def test_horizon_costs_compare_each_plan_with_its_customers() -> None:
    field = _empty_field()
    field.customer_times[0].extend([10.0, 299.0, 300.0])
    field.customer_times[3].extend([450.0, 599.0])
    plans = [{"r0c0": 1}, {"r1c1": 3, "r0c0": 1}]
    # Horizon 0 [0, 300): node 0 has 2 customers, 1 vehicle -> 1.  Horizon 1 [300, 500):
    # node 0 has 1 and 1 vehicle, node 3 has 1 (599 is after until) and 3 vehicles -> 4.
    assert horizon_costs(field, plans, NET.node_ids, horizon_s=300.0, until=500.0) == [1.0, 4.0]
    assert horizon_costs(field, [], NET.node_ids, horizon_s=300.0, until=500.0) == []


def test_true_rates_follow_the_profile() -> None:
    sc = paper_campus_scenario()
    flat = TrueRates(sc.network(), sc)
    assert not flat.varying and flat.at(1234.0) is flat.mean
    assert sum(flat.mean) == pytest.approx(1.5)  # three routes at 1 ped/min, fraction 0.5
    step = dataclasses.replace(sc, profile=step_profile(sc.duration_s))
    rates = TrueRates(step.network(), step)
    assert rates.varying and rates.mean == pytest.approx(flat.mean)
    early, late = rates.at(0.0), rates.at(3000.0)
    assert early != late
    assert [(e + lt) / 2 for e, lt in zip(early, late, strict=True)] == pytest.approx(flat.mean)
