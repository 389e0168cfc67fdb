"""Tests for app.engine.watched_node_rates and forecast's node evidence: the pooled_served trap.

The trap (docs/experiments/drift.md): on a long day with no customer seen, the pooled planner
parked every vehicle at nodes where nobody ever arrives.  Their links had been driven for
seconds only, so each node's rate was its links' (pooled) prior, and a vehicle waiting there
saw nobody: an empty node window counts nothing in the fraction's Beta, so the beliefs, and
so the plan, never changed again.  The reference for the update is numerical integration of
the Gamma prior times the Poisson likelihood, not the conjugate formula.
"""

from __future__ import annotations

import math

import numpy as np
import pytest
from hypothesis import assume, given, settings
from hypothesis import strategies as st
from scipy import integrate, special

from app.engine import (
    Beliefs,
    forecast,
    grid_network,
    hail_model,
    plan_allocation,
    watched_node_rates,
)

SETTINGS = settings(max_examples=40, deadline=None)
HORIZON = 300.0


def posterior_moments(alpha: float, beta: float, k: int, w: float) -> tuple[float, float]:
    """Mean and variance of ``lambda`` given ``k ~ Pois(lambda w)`` and a ``Gamma(alpha, beta)``
    prior, by quadrature of the unnormalised posterior (log-density shifted by its maximum)."""
    shape = alpha + k
    rate = beta + w

    def log_density(lam: float) -> float:
        return (
            (alpha - 1.0) * math.log(lam)
            - beta * lam
            + k * math.log(lam * w if w > 0 else 1.0)
            - (lam * w)
        ) - (k * math.log(w) if w > 0 else 0.0)

    # The density is unimodal; integrate on a range that holds all of its mass.
    hi = special.gammaincinv(shape, 1.0 - 1e-13) / rate
    peak = max((shape - 1.0) / rate, 0.0)
    top = log_density(peak) if peak > 0 else log_density(hi * 1e-9)
    moments = []
    for j in range(3):

        def f(lam: float, j: int = j) -> float:
            return lam**j * math.exp(log_density(lam) - top) if lam > 0 else 0.0

        value, _ = integrate.quad(f, 0.0, hi, points=[peak] if peak > 0 else None, limit=400)
        moments.append(value)
    mean = moments[1] / moments[0]
    return mean, moments[2] / moments[0] - mean * mean


@SETTINGS
@given(
    alpha=st.floats(1.2, 20.0),
    beta=st.floats(1.0, 600.0),
    k=st.integers(0, 40),
    w=st.floats(0.0, 4000.0),
)
def test_update_matches_integrated_posterior(alpha: float, beta: float, k: int, w: float) -> None:
    """Weak and strong priors, empty and long watches.  Arrivals seen in no time (``w = 0``,
    ``k > 0``) cannot happen under the model (their likelihood is 0)."""
    assume(w > 0 or k == 0)
    al, be = watched_node_rates([alpha], [beta], [k], [w])
    mean, var = posterior_moments(alpha, beta, k, w)
    assert al[0] / be[0] == pytest.approx(mean, rel=1e-6)
    assert al[0] / be[0] ** 2 == pytest.approx(var, rel=1e-5)


@SETTINGS
@given(
    arrivals=st.lists(st.integers(0, 30), min_size=4, max_size=4),
    windows=st.lists(st.floats(0.0, 5000.0), min_size=4, max_size=4),
)
def test_forecast_uses_node_evidence(arrivals: list[int], windows: list[float]) -> None:
    net = grid_network(2, 2)
    bel = Beliefs.initial(net.n_links, net.n_nodes)
    plain = forecast(net, bel, horizon=HORIZON, with_cdf=False)
    watched = forecast(
        net, bel, horizon=HORIZON, with_cdf=False, node_arrivals=arrivals, node_window_s=windows
    )
    np.testing.assert_allclose(watched.alpha, plain.alpha + np.array(arrivals))
    np.testing.assert_allclose(watched.beta, plain.beta + np.array(windows))
    frac = bel.node_a / (bel.node_a + bel.node_b)
    np.testing.assert_allclose(watched.mean, frac * watched.alpha / watched.beta * HORIZON)


def test_no_node_evidence_is_the_papers_forecast() -> None:
    net = grid_network(2, 3)
    bel = Beliefs.initial(net.n_links, net.n_nodes)
    zeros = np.zeros(net.n_nodes)
    a = forecast(net, bel, horizon=HORIZON)
    b = forecast(net, bel, horizon=HORIZON, node_arrivals=zeros, node_window_s=zeros)
    np.testing.assert_array_equal(a.alpha, b.alpha)
    np.testing.assert_array_equal(a.cdf, b.cdf)


def test_node_evidence_comes_in_pairs() -> None:
    net = grid_network(2, 2)
    bel = Beliefs.initial(net.n_links, net.n_nodes)
    with pytest.raises(ValueError, match="together"):
        forecast(net, bel, horizon=HORIZON, node_window_s=np.zeros(4))
    with pytest.raises(ValueError, match="arrivals"):
        watched_node_rates([1.0], [60.0], [-1.0], [10.0])
    with pytest.raises(ValueError, match="window_s"):
        watched_node_rates([1.0, 1.0], [60.0, 60.0], [0.0, 0.0], [10.0])


def _trap_beliefs() -> tuple[Beliefs, np.ndarray]:
    """The trap of drift run 9 in small: no customer seen anywhere (a pooled fraction of
    1 in 100), every link at the pooled prior's rate and barely driven, the outer nodes
    watched with many non-customers, the centre (its four links, the highest degree) never
    watched with anybody there.  Returns the beliefs and the empty nodes."""
    net = grid_network(3, 3)
    share = 0.01
    link_alpha = np.full(net.n_links, 0.2)  # 0.2 pedestrians a minute, 60 s of weight
    link_beta = np.full(net.n_links, 60.0)
    node_a = np.full(net.n_nodes, 2.0 * share)
    node_b = np.full(net.n_nodes, 2.0 * (1.0 - share) + 50.0)
    centre = 4
    node_b[centre] = 2.0 * (1.0 - share)
    return Beliefs(link_alpha, link_beta, node_a, node_b), np.array([centre])


def _play(horizons: int, *, watch: bool) -> list[list[int]]:
    """Plan `horizons` horizons of pooled_served on the trap's beliefs, vehicles waiting where
    planned and seeing nobody (the nodes are empty); returns every horizon's plan."""
    net = grid_network(3, 3)
    bel, _ = _trap_beliefs()
    hail = hail_model(net)
    arrivals = np.zeros(net.n_nodes)
    window = np.zeros(net.n_nodes)
    plans = []
    for _ in range(horizons):
        extra = {"node_arrivals": arrivals, "node_window_s": window} if watch else {}
        fc = forecast(net, bel, horizon=HORIZON, with_cdf=False, **extra)
        plan = plan_allocation(fc, planner="pooled_served", n_vehicles=1, hail=hail)
        plans.append(plan.vehicles.tolist())
        # A waiting vehicle watches its node for the horizon; nobody arrives.
        window = window + HORIZON * (plan.vehicles > 0)
    return plans


def test_trap_parks_the_fleet_without_node_evidence() -> None:
    """The old planner's fixed point: the whole fleet waits at the empty centre, every horizon
    of the day, since waiting there adds nothing to the beliefs."""
    _, empty = _trap_beliefs()
    plans = _play(40, watch=False)
    assert all(p == plans[0] for p in plans)
    assert plans[0][int(empty[0])] == 1 and sum(plans[0]) == 1


def test_watching_an_empty_node_sends_the_fleet_exploring() -> None:
    """With what waiting sees counted, the empty centre is given up within a few horizons and
    the vehicle explores (no node is worth it any more)."""
    _, empty = _trap_beliefs()
    plans = _play(40, watch=True)
    assert plans[0][int(empty[0])] == 1  # the first plan is the paper's
    left = next(h for h, p in enumerate(plans) if p[int(empty[0])] == 0)
    assert left <= 10
    assert all(sum(p) == 0 for p in plans[left:])
