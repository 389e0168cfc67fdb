"""Tests for app.engine._priors: the exploring prior's rule, against an independent reference."""

from __future__ import annotations

import math

import mpmath
import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from app.engine import Beliefs, Prior, exploring_prior, forecast, grid_network, plan_allocation
from app.engine.network import Network, random_city_network
from app.scenarios import mit_tech_square_network, paper_campus_network

SETTINGS = settings(max_examples=10, deadline=None)


def p_count(k: int, alpha: float, beta: float, a: float, b: float, horizon: float) -> float:
    """``P(c = k)`` by mpmath quadrature of its defining integral over the fraction: the
    negative binomial of ``Gamma(alpha, beta)`` at rate ``p``, weighted by ``Beta(p; a, b)``."""
    mpmath.mp.dps = 30

    def f(p: mpmath.mpf) -> mpmath.mpf:
        q = beta / (beta + p * horizon)
        nb = mpmath.gamma(alpha + k) / (mpmath.factorial(k) * mpmath.gamma(alpha))
        return p ** (a - 1) * (1 - p) ** (b - 1) * nb * q**alpha * (1 - q) ** k / mpmath.beta(a, b)

    return float(mpmath.quad(f, [0, 0.5, 1]))


def p_zero(alpha: float, beta: float, a: float, b: float, horizon: float) -> float:
    return p_count(0, alpha, beta, a, b, horizon)


def conditions(net: Network, prior: Prior, horizon: float, eta: float) -> tuple[bool, bool]:
    """The rule's two conditions at the busiest node: (EV wants nobody, CC wants nobody)."""
    degree = int(np.bincount(net.link_origin, minlength=net.n_nodes).max())
    a, b = prior.fraction_a, prior.fraction_b
    mean = a / (a + b) * degree * prior.link_alpha / prior.link_beta * horizon
    args = (degree * prior.link_alpha, prior.link_beta, a, b, horizon)
    ok = p_zero(*args) >= eta
    if eta <= 0.5:  # no count of one or more vehicles may tie with zero at cost 0
        ok = ok and all(p_count(k, *args) < eta for k in (1, 2, 3))
    return mean <= 0.5, ok


def plans(net: Network, prior: Prior, horizon: float, eta: float, fleet: int) -> list[int]:
    """Vehicles the horizon-0 expected-value and chance-constrained plans keep waiting."""
    fc = forecast(
        net, Beliefs.initial(net.n_links, net.n_nodes, prior), horizon=horizon, min_count=2 * fleet
    )
    return [
        int(plan_allocation(fc, planner=p, n_vehicles=fleet, eta=eta).vehicles.sum())
        for p in ("expected_value", "chance_constrained")
    ]


@st.composite
def _networks(draw: st.DrawFn) -> Network:
    if draw(st.booleans()):
        return grid_network(draw(st.integers(1, 4)), draw(st.integers(2, 4)))
    seed = draw(st.integers(0, 2**16))
    return random_city_network(draw(st.integers(4, 30)), rng=np.random.default_rng(seed))


@SETTINGS
@given(
    net=_networks(),
    horizon=st.floats(30.0, 1800.0),
    eta=st.floats(0.05, 0.99),
    weight=st.floats(5.0, 600.0),
    a=st.floats(0.3, 5.0),
    b=st.floats(0.3, 5.0),
)
def test_the_prior_sits_on_the_boundary_of_the_rule(
    net: Network, horizon: float, eta: float, weight: float, a: float, b: float
) -> None:
    prior = exploring_prior(
        net, horizon=horizon, eta=eta, weight_s=weight, fraction_a=a, fraction_b=b
    )
    assert (prior.link_beta, prior.fraction_a, prior.fraction_b) == (weight, a, b)
    assert conditions(net, prior, horizon, eta) == (True, True)
    # Tight: a slightly larger mean breaks one of the two conditions.
    above = Prior(prior.link_alpha * (1 + 1e-4), weight, a, b)
    assert conditions(net, above, horizon, eta) != (True, True)
    # And the planners themselves keep every vehicle exploring, whatever the fleet.
    for fleet in (1, 5):
        assert plans(net, prior, horizon, eta, fleet) == [0, 0]


@pytest.mark.parametrize("name", ["paper-campus", "mit-tech-square"])
def test_on_the_shipped_networks_the_first_plans_explore_and_a_flat_prior_does_not(
    name: str,
) -> None:
    net = paper_campus_network() if name == "paper-campus" else mit_tech_square_network()
    prior = exploring_prior(net, horizon=300.0, eta=0.9)
    assert plans(net, prior, 300.0, 0.9, 5) == [0, 0]
    # Today's flat Gamma(1, 60 s) makes every node look busy: all five vehicles wait.
    assert plans(net, Prior(), 300.0, 0.9, 5) == [5, 5]
    # Worth one minute of observation, a mean well below one pedestrian a minute.
    assert prior.link_beta == 60.0 and 0.0 < prior.link_alpha < 0.05


def test_the_binding_condition_follows_eta() -> None:
    net = grid_network(3, 3)
    # A low eta tolerates the tail: only expected value binds, E[c] = 1/2 at the busiest node.
    low = exploring_prior(net, horizon=300.0, eta=0.1)
    assert math.isclose(4 * low.link_alpha / 60.0 * 300.0 * 0.5, 0.5, rel_tol=1e-5)
    # A high one needs P(c = 0) >= eta: a smaller mean.
    high = exploring_prior(net, horizon=300.0, eta=0.99)
    assert high.link_alpha < low.link_alpha / 10
    assert math.isclose(p_zero(4 * high.link_alpha, 60.0, 1.0, 1.0, 300.0), 0.99, rel_tol=1e-6)


@pytest.mark.parametrize(
    ("kwargs", "field"),
    [
        ({"horizon": 0.0, "eta": 0.9}, "horizon"),
        ({"horizon": 300.0, "eta": 1.0}, "eta"),
        ({"horizon": 300.0, "eta": True}, "eta"),
        ({"horizon": 300.0, "eta": 0.9, "weight_s": -1.0}, "weight_s"),
        ({"horizon": 300.0, "eta": 0.9, "fraction_a": math.nan}, "fraction_a"),
        ({"horizon": 300.0, "eta": 0.9, "fraction_b": 0}, "fraction_b"),
    ],
)
def test_bad_arguments_are_named(kwargs: dict[str, object], field: str) -> None:
    with pytest.raises(ValueError, match=field):
        exploring_prior(grid_network(2, 2), **kwargs)  # type: ignore[arg-type]


def test_the_network_must_be_a_network() -> None:
    with pytest.raises(ValueError, match="network"):
        exploring_prior({"nodes": []}, horizon=300.0, eta=0.9)  # type: ignore[arg-type]
