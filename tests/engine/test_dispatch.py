"""One planning step end to end: forecast, allocation, assignment."""

from __future__ import annotations

import itertools

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from app.engine import (
    PLANNERS,
    POOLED_PLANNERS,
    Beliefs,
    Prior,
    RateGrid,
    allocate,
    arrival_cdf,
    chance_cost_matrix,
    forecast,
    grid_network,
    hail_model,
    plan_allocation,
    plan_step,
    planning_prior,
    pooled_prior,
    posterior_grid,
    served_cost,
)


@pytest.fixture
def net():  # type: ignore[no-untyped-def]
    return grid_network(3, 3, rng=np.random.default_rng(1))


def busy_beliefs(net, hot: int = 4) -> Beliefs:  # type: ignore[no-untyped-def]
    """An hour of counts: pedestrians busy on the hot node's out-links, many customers there."""
    beliefs = Beliefs.initial(net.n_links, net.n_nodes)
    links = np.arange(net.n_links)
    busy = np.isin(links, net.out_links(hot))
    counts = np.where(busy, 120, 2)
    beliefs = beliefs.observe_links(links, counts, np.full(net.n_links, 3600.0))
    return beliefs.observe_nodes([hot, 0], [30, 0], [10, 50])


def test_forecast_mean_and_cdf_mass(net) -> None:  # type: ignore[no-untyped-def]
    beliefs = busy_beliefs(net)
    fc = forecast(net, beliefs, horizon=300.0, min_count=5)
    alpha, beta = beliefs.node_rates(net.link_origin)
    a, b = beliefs.node_a, beliefs.node_b
    np.testing.assert_allclose(fc.mean, a / (a + b) * alpha / beta * 300.0)
    assert fc.cdf.shape[1] >= 6
    assert np.all(fc.cdf[:, -1] >= 1 - 1e-9)
    np.testing.assert_allclose(fc.cdf, arrival_cdf(alpha, beta, a, b, 300.0, fc.cdf.shape[1] - 1))


def test_forecast_grows_the_count_range_until_the_mass_is_covered(net) -> None:  # type: ignore[no-untyped-def]
    beliefs = busy_beliefs(net).observe_nodes([4], [5000], [0])
    fc = forecast(net, beliefs, horizon=3600.0)
    assert fc.mean[4] > 50
    assert fc.cdf[4, -1] >= 1 - 1e-9


def test_forecast_validates(net) -> None:  # type: ignore[no-untyped-def]
    beliefs = Beliefs.initial(net.n_links, net.n_nodes)
    with pytest.raises(ValueError, match="horizon"):
        forecast(net, beliefs, horizon=0.0)
    with pytest.raises(ValueError, match="min_count"):
        forecast(net, beliefs, horizon=1.0, min_count=-1)
    with pytest.raises(ValueError, match="beliefs"):
        forecast(net, Beliefs.initial(3, 3), horizon=1.0)


def brute_force(cost: np.ndarray, n_vehicles: int) -> float:
    best = np.inf
    for combo in itertools.product(range(n_vehicles + 1), repeat=cost.shape[0]):
        if sum(combo) <= n_vehicles:
            best = min(best, sum(cost[n, v] for n, v in enumerate(combo)))
    return float(best)


@pytest.mark.parametrize("planner", ["chance_constrained", "expected_value"])
def test_allocation_is_optimal_for_the_planners_costs(planner: str) -> None:
    net = grid_network(2, 3, rng=np.random.default_rng(3))
    fc = forecast(net, busy_beliefs(net, hot=1), horizon=600.0, min_count=3)
    plan = plan_allocation(fc, planner=planner, n_vehicles=3, eta=0.8)  # type: ignore[arg-type]
    assert plan.vehicles.sum() <= 3
    assert plan.objective == pytest.approx(brute_force(plan.cost, 3))
    if planner == "chance_constrained":
        np.testing.assert_array_equal(plan.cost, chance_cost_matrix(fc.cdf, 0.8)[:, :4])
        assert plan.eta == 0.8
    else:
        np.testing.assert_allclose(plan.cost, (fc.mean[:, None] - np.arange(4)) ** 2)
        assert plan.eta is None


def test_the_busy_node_gets_a_vehicle_and_sensing_gets_none(net) -> None:  # type: ignore[no-untyped-def]
    fc = forecast(net, busy_beliefs(net), horizon=300.0, min_count=2)
    for planner in ("chance_constrained", "expected_value"):
        plan = plan_allocation(fc, planner=planner, n_vehicles=2)  # type: ignore[arg-type]
        assert plan.vehicles[4] >= 1
    assert plan_allocation(fc, planner="sensing", n_vehicles=2).vehicles.sum() == 0


def test_oracle_uses_the_true_counts(net) -> None:  # type: ignore[no-untyped-def]
    fc = forecast(net, Beliefs.initial(net.n_links, net.n_nodes), horizon=300.0)
    truth = np.zeros(net.n_nodes)
    truth[7] = 2
    plan = plan_allocation(fc, planner="oracle", n_vehicles=3, true_counts=truth)
    assert plan.vehicles.tolist() == [0, 0, 0, 0, 0, 0, 0, 2, 0]
    with pytest.raises(ValueError, match="true_counts"):
        plan_allocation(fc, planner="oracle", n_vehicles=3)
    with pytest.raises(ValueError, match="true_counts"):
        plan_allocation(fc, planner="oracle", n_vehicles=3, true_counts=[1, 2])


def test_plan_allocation_validates(net) -> None:  # type: ignore[no-untyped-def]
    fc = forecast(net, Beliefs.initial(net.n_links, net.n_nodes), horizon=300.0)
    with pytest.raises(ValueError, match="planner"):
        plan_allocation(fc, planner="greedy", n_vehicles=1)  # type: ignore[arg-type]
    with pytest.raises(ValueError, match="eta"):
        plan_allocation(fc, planner="chance_constrained", n_vehicles=1, eta=1.0)
    with pytest.raises(ValueError, match="n_vehicles"):
        plan_allocation(fc, planner="expected_value", n_vehicles=-1)


def test_the_served_planners_plan_on_their_cost(net) -> None:  # type: ignore[no-untyped-def]
    fc = forecast(net, busy_beliefs(net), horizon=300.0, with_cdf=False)
    hail = hail_model(net)
    grid = posterior_grid(fc.alpha, fc.beta, fc.a, fc.b)
    want = served_cost(grid, 3, horizon=300.0, model=hail)
    for planner in ("served", "pooled_served"):
        plan = plan_allocation(fc, planner=planner, n_vehicles=3, hail=hail)  # type: ignore[arg-type]
        np.testing.assert_array_equal(plan.cost, want)
        assert plan.objective == pytest.approx(brute_force(plan.cost, 3))
        assert plan.vehicles[4] >= 1
    finer = plan_allocation(fc, planner="served", n_vehicles=3, hail=hail, points=32)
    assert finer.cost.shape == want.shape and not np.array_equal(finer.cost, want)


def test_thompson_plans_served_hails_on_one_draw(net) -> None:  # type: ignore[no-untyped-def]
    # Flat beliefs: every node is as likely to be drawn busiest.
    fc = forecast(net, Beliefs.initial(net.n_links, net.n_nodes), horizon=300.0, with_cdf=False)
    hail = hail_model(net)
    plans = []
    for seed in range(6):
        plan = plan_allocation(
            fc, planner="thompson", n_vehicles=3, hail=hail, rng=np.random.default_rng(seed)
        )
        draws = np.random.default_rng(seed)
        mu = draws.beta(fc.a, fc.b) * draws.gamma(fc.alpha, 1.0 / fc.beta)
        cost = served_cost(RateGrid.known(mu), 3, horizon=300.0, model=hail)
        np.testing.assert_array_equal(plan.cost, cost)
        np.testing.assert_array_equal(plan.vehicles, allocate(cost, 3))
        plans.append(tuple(plan.vehicles))
    assert len(set(plans)) > 1  # the draws differ, and so do some plans
    again = plan_allocation(
        fc, planner="thompson", n_vehicles=3, hail=hail, rng=np.random.default_rng(0)
    )
    assert tuple(again.vehicles) == plans[0]


def test_new_planners_need_their_arguments(net) -> None:  # type: ignore[no-untyped-def]
    fc = forecast(net, busy_beliefs(net), horizon=300.0, with_cdf=False)
    for planner in ("served", "pooled_served", "thompson"):
        with pytest.raises(ValueError, match="hail"):
            plan_allocation(fc, planner=planner, n_vehicles=2)  # type: ignore[arg-type]
    with pytest.raises(ValueError, match="rng"):
        plan_allocation(fc, planner="thompson", n_vehicles=2, hail=hail_model(net))


def test_planning_prior_pools_for_the_pooled_planners_only() -> None:
    prior = Prior(0.0154, 60.0, 1.0, 1.0)
    stats = {
        "pedestrians": [40.0, 0.0],
        "window_s": [300.0, 0.0],
        "customers": [2.0, 0.0],
        "non_customers": [30.0, 0.0],
    }
    for planner in PLANNERS:
        got = planning_prior(planner, prior, **stats)
        assert got == (pooled_prior(prior, **stats) if planner in POOLED_PLANNERS else prior)
    assert {"pooled_expected_value", "pooled_served", "thompson"} == POOLED_PLANNERS
    with pytest.raises(ValueError, match="planner"):
        planning_prior("greedy", prior, **stats)  # type: ignore[arg-type]


@pytest.mark.parametrize("planner", [p for p in PLANNERS if p != "oracle"])
def test_plan_step_runs_every_planner(net, planner: str) -> None:  # type: ignore[no-untyped-def]
    step = plan_step(
        net,
        busy_beliefs(net),
        [0, 8, 2],
        [True, True, True],
        [-1, -1, -1],
        planner=planner,  # type: ignore[arg-type]
        rng=np.random.default_rng(0),
    )
    assert step.plan.planner == planner
    assert int(step.plan.vehicles.sum()) <= 3
    assert (step.forecast.cdf.shape[1] > 0) == (planner == "chance_constrained")


def test_plan_step_orders_every_vehicle(net) -> None:  # type: ignore[no-untyped-def]
    beliefs = busy_beliefs(net)
    nodes = [0, 8, 2, 6]
    step = plan_step(net, beliefs, nodes, [True, True, False, True], [-1, -1, -1, -1])
    kinds = step.assignment.kind
    assert kinds[2] == "serve"
    waiting = [v for v, k in enumerate(kinds) if k == "wait"]
    assert len(waiting) == int(step.plan.vehicles.sum())
    assert np.bincount(step.assignment.slot[waiting], minlength=net.n_nodes).tolist() == (
        step.plan.vehicles.tolist()
    )
    for v, k in enumerate(kinds):
        if k == "explore":
            route = net.routes[step.assignment.route[v]]
            assert net.link_origin[route[0]] == nodes[v]
    again = plan_step(net, beliefs, nodes, [True, True, False, True], [-1, -1, -1, -1])
    assert again.assignment.kind == kinds
    np.testing.assert_array_equal(again.assignment.route, step.assignment.route)


def test_forecast_without_cdf_keeps_the_mean_and_refuses_the_chance_planner() -> None:
    net = grid_network(3, 3)
    bel = Beliefs.initial(net.n_links, net.n_nodes)
    full = forecast(net, bel, horizon=300.0, min_count=4)
    lean = forecast(net, bel, horizon=300.0, min_count=4, with_cdf=False)
    assert lean.cdf.shape == (net.n_nodes, 0)
    np.testing.assert_array_equal(lean.mean, full.mean)
    for planner in ("expected_value", "sensing"):
        a = plan_allocation(full, planner=planner, n_vehicles=4)
        b = plan_allocation(lean, planner=planner, n_vehicles=4)
        np.testing.assert_array_equal(a.vehicles, b.vehicles)
    with pytest.raises(ValueError, match="with_cdf"):
        plan_allocation(lean, planner="chance_constrained", n_vehicles=4)


@settings(max_examples=40, deadline=None)
@given(
    seed=st.integers(0, 2**32 - 1),
    eta=st.floats(0.05, 0.995),
    n_vehicles=st.integers(0, 12),
    scale=st.floats(0.01, 50.0),
)
def test_chance_costs_from_a_cdf_cut_at_eta_are_exact(
    seed: int, eta: float, n_vehicles: int, scale: float
) -> None:
    net = grid_network(3, 4)
    rng = np.random.default_rng(seed)
    bel = Beliefs(
        link_alpha=rng.uniform(0.2, 20.0, net.n_links),
        link_beta=rng.uniform(5.0, 600.0, net.n_links) / scale,
        node_a=rng.uniform(0.2, 10.0, net.n_nodes),
        node_b=rng.uniform(0.2, 30.0, net.n_nodes),
    )
    full = forecast(net, bel, horizon=300.0, min_count=n_vehicles)
    cut = forecast(net, bel, horizon=300.0, min_count=2 * n_vehicles, mass=eta)
    assert cut.cdf.shape[1] <= max(full.cdf.shape[1], 2 * n_vehicles + 1)
    if np.any(full.cdf[:, -1] < eta):
        # Rates so high that even 2**14 counts do not reach eta (the forecast's cap): neither
        # forecast can be planned on, and both say so.
        assert cut.cdf.shape[1] == full.cdf.shape[1]
        for fc in (full, cut):
            with pytest.raises(ValueError, match="reach eta"):
                plan_allocation(fc, planner="chance_constrained", n_vehicles=n_vehicles, eta=eta)
        return
    a = plan_allocation(full, planner="chance_constrained", n_vehicles=n_vehicles, eta=eta)
    b = plan_allocation(cut, planner="chance_constrained", n_vehicles=n_vehicles, eta=eta)
    np.testing.assert_array_equal(a.cost, b.cost)
    np.testing.assert_array_equal(a.vehicles, b.vehicles)
