"""Tests for app.engine._served: the served-hails planner's model, against independent references.

References: Erlang B by its explicit sum in exact rationals; posterior expectations by sampling
the posterior itself, and for smooth integrands by Gaussian quadrature of it (generalised
Gauss-Laguerre for the Gamma rate, Gauss-Jacobi for the Beta fraction, their singular weights
built in), not of the size-biased law the grid uses; allocations by enumerating every plan.
"""

from __future__ import annotations

import itertools
import math
from fractions import Fraction

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st
from scipy import special

from app.engine import (
    HailModel,
    RateGrid,
    allocate,
    explorer_value,
    grid_network,
    hail_model,
    posterior_grid,
    random_city_network,
    served_cost,
)

SETTINGS = settings(max_examples=25, deadline=None)
MODEL = HailModel(wait_s=30.0, refill_s=72.0, pass_s=25.0)

log_uniform = st.floats(-2.0, 3.0).map(lambda e: 10.0**e)


def erlang_b(servers: int, load: float) -> float:
    """``B(v, r) = (r**v / v!) / sum_{k <= v} r**k / k!`` in exact rational arithmetic."""
    r = Fraction(load)
    terms = [r**k / math.factorial(k) for k in range(servers + 1)]
    return float(terms[-1] / sum(terms))


def posterior_expectation(
    g: object, alpha: float, beta: float, a: float, b: float, n: int = 120
) -> float:
    """``E[g(f * lambda)]`` under ``Gamma(alpha, beta) x Beta(a, b)`` by Gaussian quadrature."""
    x, wx = special.roots_genlaguerre(n, alpha - 1.0)
    lam = x / beta
    w_lam = wx / np.sum(wx)
    y, wy = special.roots_jacobi(n, b - 1.0, a - 1.0)
    frac = (1.0 + y) / 2.0
    w_frac = wy / np.sum(wy)
    mu = frac[:, None] * lam[None, :]
    return float(np.sum(w_frac[:, None] * w_lam[None, :] * g(mu)))  # type: ignore[operator]


# -- the street model of a network -------------------------------------------------------------


def test_hail_model_follows_its_rules_on_a_line() -> None:
    net = grid_network(1, 3)
    m = hail_model(net, wait_s=20.0)
    t = net.travel_time
    assert m.refill_s == pytest.approx(
        np.mean([t[i, j] for i in range(3) for j in range(3) if i != j])
    )
    assert m.pass_s == pytest.approx(float(np.mean(net.link_time)))
    assert m.wait_s == 20.0


def test_hail_model_of_a_city_is_its_mean_trip() -> None:
    net = random_city_network(40, rng=np.random.default_rng(3))
    m = hail_model(net)
    t = net.travel_time
    off = t[~np.eye(40, dtype=bool)]
    assert m.refill_s == pytest.approx(float(off[np.isfinite(off)].mean()))
    assert m.wait_s == 30.0


@pytest.mark.parametrize(
    ("field", "value"),
    [("wait_s", -1.0), ("refill_s", math.inf), ("pass_s", 0.0), ("wait_s", True)],
)
def test_hail_model_names_a_bad_field(field: str, value: object) -> None:
    fields: dict[str, object] = {"wait_s": 30.0, "refill_s": 60.0, "pass_s": 20.0, field: value}
    with pytest.raises(ValueError, match=field):
        HailModel(**fields)  # type: ignore[arg-type]


# -- the posterior grid ------------------------------------------------------------------------


@SETTINGS
@given(log_uniform, log_uniform, log_uniform, log_uniform, st.integers(1, 24))
def test_grid_mean_is_exact(alpha: float, beta: float, a: float, b: float, points: int) -> None:
    g = posterior_grid([alpha], [beta], [a], [b], points=points)
    assert g.mean[0] == pytest.approx(a / (a + b) * alpha / beta, rel=1e-12)
    assert g.biased.shape == (1, points * points)
    assert np.all(np.isfinite(g.biased)) and np.all(g.biased >= 0.0)


@SETTINGS
@given(
    st.floats(-1.8, 3.0).map(lambda e: 10.0**e),
    st.floats(0.0, 4.0).map(lambda e: 10.0**e),
    st.floats(-1.3, 2.5).map(lambda e: 10.0**e),
    st.floats(-1.3, 2.5).map(lambda e: 10.0**e),
    st.floats(0.5, 2.5).map(lambda e: 10.0**e),
    st.integers(0, 2**32 - 1),
)
def test_grid_expectations_match_sampling_of_the_posterior(
    alpha: float, beta: float, a: float, b: float, refill: float, seed: int
) -> None:
    # Monte Carlo of the posterior itself (not of its size-biased law): one slot serves
    # mu T / (1 + mu r) (Erlang B with one server); an explorer hits with 1 - exp(-mu t).
    rng = np.random.default_rng(seed)
    mu = rng.beta(a, b, 400_000) * rng.gamma(alpha, 1.0 / beta, 400_000)
    g = posterior_grid([alpha], [beta], [a], [b], points=16)
    model = HailModel(wait_s=30.0, refill_s=0.0, pass_s=1.0)
    for sample, grid_value in (
        (mu / (1.0 + mu * refill), g.mean[0] * g.expect(1.0 / (1.0 + g.biased * refill))[0]),
        (-np.expm1(-30.0 * mu), explorer_value(g, horizon=1.0, model=model)),
    ):
        mean, se = sample.mean(), sample.std() / math.sqrt(sample.size)
        # 4 SE of sampling noise, and 2% for the grid: its measured worst over the range
        # is 1.5%, at saturated nodes (mu * refill ~ 1e5) with U-shaped fractions.
        assert abs(grid_value - mean) <= 4.0 * se + 0.02 * mean


def test_grid_converges_on_a_weak_prior() -> None:
    # The exploring prior's regime: a node rate of shape 0.05, the paper's uniform fraction.
    args = (0.05, 60.0, 1.0, 1.0)
    ref = posterior_expectation(lambda mu: mu / (1.0 + mu * 72.0), *args, n=200)
    errors = []
    for points in (4, 8, 16):
        g = posterior_grid(*([x] for x in args), points=points)
        errors.append(abs(g.mean[0] * g.expect(1.0 / (1.0 + g.biased * 72.0))[0] / ref - 1.0))
    assert errors[-1] < 1e-4
    assert errors == sorted(errors, reverse=True)


def test_grid_validates_its_arguments() -> None:
    with pytest.raises(ValueError, match="points"):
        posterior_grid([1.0], [1.0], [1.0], [1.0], points=0)
    with pytest.raises(ValueError, match="alpha"):
        posterior_grid([0.0], [1.0], [1.0], [1.0])
    with pytest.raises(ValueError, match="b"):
        posterior_grid([1.0], [1.0], [1.0], [1.0, 2.0])
    with pytest.raises(ValueError, match="mu"):
        RateGrid.known([-1.0])


# -- served hails ------------------------------------------------------------------------------


rates = st.lists(st.floats(0.0, 0.2), min_size=1, max_size=5)


def exact_rows(
    mu: list[float], fleet: int, horizon: float, model: HailModel
) -> tuple[np.ndarray, np.ndarray, float]:
    """Cost ``v x - S_n(v)``, served ``S_n(v)`` and ``x``, from Erlang B's explicit sum."""
    hit = float(np.mean([1.0 - math.exp(-m * model.wait_s) for m in mu])) / model.pass_s
    x = horizon * hit / (1.0 + hit * model.refill_s)
    served = np.array(
        [
            [m * horizon * (1.0 - erlang_b(v, m * model.refill_s)) for v in range(fleet + 1)]
            for m in mu
        ]
    )
    return x * np.arange(fleet + 1) - served, served, x


@SETTINGS
@given(rates, st.integers(0, 7), st.floats(0.0, 600.0), st.floats(1.0, 900.0))
def test_served_cost_is_erlang_b_less_the_explorers_value(
    mu: list[float], fleet: int, refill: float, horizon: float
) -> None:
    model = HailModel(wait_s=30.0, refill_s=refill, pass_s=20.0)
    cost = served_cost(RateGrid.known(mu), fleet, horizon=horizon, model=model)
    exact, served, x = exact_rows(mu, fleet, horizon, model)
    for n in range(len(mu)):
        # Exact up to the first vehicle that adds less than the explorer's value x, then
        # held: the row rises by x per vehicle, never below the true row.
        gains = np.diff(served[n])
        stop = next((v for v in range(1, fleet + 1) if gains[v - 1] < x), fleet)
        tol = 1e-8 * (1.0 + served[n, -1])
        np.testing.assert_allclose(cost[n, : stop + 1], exact[n, : stop + 1], rtol=1e-9, atol=tol)
        assert np.all(cost[n, stop:] >= exact[n, stop:] - tol)
        held = cost[n, stop] + x * np.arange(fleet + 1 - stop)
        np.testing.assert_allclose(cost[n, stop:], held, rtol=1e-9, atol=tol)


@SETTINGS
@given(rates, st.integers(0, 4), st.floats(0.0, 300.0))
def test_the_held_rows_keep_the_optimum_of_the_true_ones(
    mu: list[float], fleet: int, refill: float
) -> None:
    model = HailModel(wait_s=30.0, refill_s=refill, pass_s=20.0)
    cost = served_cost(RateGrid.known(mu), fleet, horizon=300.0, model=model)
    exact, _, _ = exact_rows(mu, fleet, 300.0, model)
    plan = allocate(cost, fleet)
    best = min(
        sum(exact[n, v] for n, v in enumerate(vs))
        for vs in itertools.product(range(fleet + 1), repeat=len(mu))
        if sum(vs) <= fleet
    )
    assert float(exact[np.arange(len(mu)), plan].sum()) == pytest.approx(best, abs=1e-8)
    assert float(cost[np.arange(len(mu)), plan].sum()) == pytest.approx(best, abs=1e-8)


@SETTINGS
@given(
    st.lists(st.tuples(log_uniform, log_uniform, log_uniform, log_uniform), min_size=1, max_size=4),
    st.integers(0, 6),
)
def test_served_rows_are_convex_and_bounded(
    params: list[tuple[float, float, float, float]], fleet: int
) -> None:
    al, be, a, b = (np.array(p) for p in zip(*params, strict=True))
    grid = posterior_grid(al, be, a, b, points=8)
    cost = served_cost(grid, fleet, horizon=300.0, model=MODEL)
    x = explorer_value(grid, horizon=300.0, model=MODEL)
    served = x * np.arange(fleet + 1) - cost
    assert np.all(np.diff(served, axis=1) >= -1e-9 * (1.0 + np.abs(served[:, 1:])))
    assert np.all(served <= grid.mean[:, None] * 300.0 * (1.0 + 1e-12))
    if fleet >= 2:
        assert np.all(np.diff(cost, n=2, axis=1) >= -1e-9 * (1.0 + np.abs(cost[:, 2:])))


def test_a_node_that_needs_many_vehicles_gets_every_column() -> None:
    # 50 customers a horizon at the busy node: each of the first dozens of vehicles adds more
    # than an explorer would, and the row is exact until it converges to every customer.
    model = HailModel(wait_s=30.0, refill_s=72.0, pass_s=1e15)  # explorers worth nothing
    grid = RateGrid.known([1 / 60, 0.0, 1 / 6])
    cost = served_cost(grid, 60, horizon=300.0, model=model)
    x = explorer_value(grid, horizon=300.0, model=model)
    served = x * np.arange(61) - cost
    want = [50.0 * (1.0 - erlang_b(v, 12.0)) for v in range(61)]
    np.testing.assert_allclose(served[2], want, rtol=1e-9, atol=1e-7)
    assert served[1].tolist() == [0.0] * 61


def test_explorer_value_is_the_renewal_rate() -> None:
    m = HailModel(wait_s=30.0, refill_s=60.0, pass_s=30.0)
    # A hit every 60 s of exploring, then a 60 s trip: one customer per two minutes.
    assert explorer_value(RateGrid.known([0.0, 1e9]), horizon=600.0, model=m) == pytest.approx(
        5.0, rel=1e-9
    )
    assert explorer_value(RateGrid.known([]), horizon=600.0, model=m) == 0.0


def test_served_cost_validates_its_arguments() -> None:
    grid = RateGrid.known([0.1])
    with pytest.raises(ValueError, match="grid"):
        served_cost([[0.1]], 2, horizon=300.0, model=MODEL)  # type: ignore[arg-type]
    with pytest.raises(ValueError, match="horizon"):
        served_cost(grid, 2, horizon=0.0, model=MODEL)
    with pytest.raises(ValueError, match="n_vehicles"):
        served_cost(grid, -1, horizon=300.0, model=MODEL)
