"""Tests for app.engine.posterior: conjugate updates and the Welch-Satterthwaite node belief."""

from __future__ import annotations

import dataclasses

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from app.engine.posterior import (
    Beliefs,
    Prior,
    beta_mean_var,
    gamma_mean_var,
    node_rates,
    update_fractions,
    update_link_rates,
)

FAST = settings(max_examples=60, deadline=None)


# ----------------------------------------------------------------------------- Prior


def test_prior_defaults() -> None:
    prior = Prior()
    assert (prior.link_alpha, prior.link_beta) == (1.0, 60.0)
    assert (prior.fraction_a, prior.fraction_b) == (1.0, 1.0)
    assert prior.link_alpha / prior.link_beta == pytest.approx(1.0 / 60.0)  # 1 ped/min


@pytest.mark.parametrize("field", ["link_alpha", "link_beta", "fraction_a", "fraction_b"])
@pytest.mark.parametrize("bad", [0.0, -1.0, float("nan"), float("inf"), True])
def test_prior_rejects_invalid(field: str, bad: float) -> None:
    with pytest.raises(ValueError, match=field):
        Prior(**{field: bad})


def test_prior_is_frozen() -> None:
    with pytest.raises(dataclasses.FrozenInstanceError):
        Prior().link_alpha = 2.0  # type: ignore[misc]


# ----------------------------------------------------------------------------- helpers


def test_gamma_and_beta_moments() -> None:
    mean, var = gamma_mean_var([2.0, 3.0], [4.0, 0.5])
    np.testing.assert_array_equal(mean, [0.5, 6.0])
    np.testing.assert_array_equal(var, [0.125, 12.0])
    mean, var = beta_mean_var([1.0, 2.0], [1.0, 6.0])
    np.testing.assert_allclose(mean, [0.5, 0.25])
    np.testing.assert_allclose(var, [1.0 / 12.0, 12.0 / (64.0 * 9.0)])


@pytest.mark.parametrize(
    ("fn", "args", "name"),
    [
        (gamma_mean_var, ([0.0], [1.0]), "alpha"),
        (gamma_mean_var, ([1.0], [np.nan]), "beta"),
        (gamma_mean_var, ([1.0, 2.0], [1.0]), "alpha"),
        (beta_mean_var, ([-1.0], [1.0]), "a"),
        (beta_mean_var, ([1.0], [np.inf]), "b"),
    ],
)
def test_moment_helpers_validate(fn: object, args: tuple[object, ...], name: str) -> None:
    with pytest.raises(ValueError, match=name):
        fn(*args)  # type: ignore[operator]


# ----------------------------------------------------------------------------- link updates


def test_update_link_rates_hand_worked_with_repeats() -> None:
    alpha0 = np.array([1.0, 2.0, 3.0])
    beta0 = np.array([60.0, 60.0, 30.0])
    link = np.array([0, 2, 0])
    count = np.array([3, 0, 4])
    window = np.array([10.0, 20.0, 5.0])
    saved = [a.copy() for a in (alpha0, beta0, link, count, window)]
    alpha, beta = update_link_rates(alpha0, beta0, link, count, window)
    # alpha = alpha0 + sum m_l, beta = beta0 + sum t_l over each link's observations.
    np.testing.assert_array_equal(alpha, [8.0, 2.0, 3.0])
    np.testing.assert_array_equal(beta, [75.0, 60.0, 50.0])
    for before, after in zip(saved, (alpha0, beta0, link, count, window), strict=True):
        np.testing.assert_array_equal(before, after)
    assert alpha is not alpha0 and beta is not beta0


def test_update_link_rates_float_counts_and_empty_batch() -> None:
    alpha, beta = update_link_rates([1.0], [2.0], [0], [2.5], [0.5])
    assert (alpha.tolist(), beta.tolist()) == ([3.5], [2.5])
    alpha, beta = update_link_rates([1.0, 4.0], [2.0, 3.0], [], [], [])
    assert (alpha.tolist(), beta.tolist()) == ([1.0, 4.0], [2.0, 3.0])


@given(
    n_links=st.integers(1, 6),
    batch=st.lists(
        st.tuples(st.integers(0, 5), st.integers(0, 20), st.floats(0.5, 300.0)), max_size=12
    ),
)
@FAST
def test_update_link_rates_matches_sequential_updates(
    n_links: int, batch: list[tuple[int, int, float]]
) -> None:
    batch = [(link % n_links, m, t) for link, m, t in batch]
    alpha0 = np.linspace(1.0, 2.0, n_links)
    beta0 = np.linspace(30.0, 90.0, n_links)
    expect_a, expect_b = alpha0.tolist(), beta0.tolist()
    for link, m, t in batch:
        expect_a[link] += m
        expect_b[link] += t
    alpha, beta = update_link_rates(
        alpha0,
        beta0,
        [b[0] for b in batch],
        [b[1] for b in batch],
        [b[2] for b in batch],
    )
    np.testing.assert_allclose(alpha, expect_a, rtol=1e-12)
    np.testing.assert_allclose(beta, expect_b, rtol=1e-12)


@pytest.mark.parametrize(
    ("args", "name"),
    [
        (([1.0], [1.0], [0], [np.nan], [1.0]), "count"),
        (([1.0], [1.0], [0], [-1], [1.0]), "count"),
        (([1.0], [1.0], [0], [1], [0.0]), "window"),
        (([1.0], [1.0], [0], [1], [-5.0]), "window"),
        (([1.0], [1.0], [0], [1], [np.inf]), "window"),
        (([1.0], [1.0], [1], [1], [1.0]), "link"),
        (([1.0], [1.0], [-1], [1], [1.0]), "link"),
        (([1.0], [1.0], [0.5], [1], [1.0]), "link"),
        (([1.0], [1.0], [True], [1], [1.0]), "link"),
        (([1.0], [1.0], [0, 0], [1], [1.0, 2.0]), "link, count, window"),
        (([0.0], [1.0], [0], [1], [1.0]), "alpha"),
        (([1.0], [np.nan], [0], [1], [1.0]), "beta"),
        (([1.0, 1.0], [1.0], [0], [1], [1.0]), "alpha, beta"),
        (([[1.0]], [[1.0]], [0], [1], [1.0]), "alpha"),
    ],
)
def test_update_link_rates_validates(args: tuple[object, ...], name: str) -> None:
    with pytest.raises(ValueError, match=name):
        update_link_rates(*args)  # type: ignore[arg-type]


# ----------------------------------------------------------------------------- fraction updates


def test_update_fractions_hand_worked_with_repeats() -> None:
    a0 = np.array([1.0, 1.0, 2.0])
    b0 = np.array([1.0, 3.0, 1.0])
    node = np.array([2, 0, 2, 2])
    customers = np.array([1, 0, 2, 0])
    others = np.array([4, 7, 0, 1])
    a, b = update_fractions(a0, b0, node, customers, others)
    # a = a0 + c, b = b0 + not-c, summed over each node's observations.
    np.testing.assert_array_equal(a, [1.0, 1.0, 5.0])
    np.testing.assert_array_equal(b, [8.0, 3.0, 6.0])
    np.testing.assert_array_equal(a0, [1.0, 1.0, 2.0])
    np.testing.assert_array_equal(b0, [1.0, 3.0, 1.0])


@pytest.mark.parametrize(
    ("args", "name"),
    [
        (([1.0], [1.0], [0], [-1], [0]), "successes"),
        (([1.0], [1.0], [0], [1], [np.nan]), "failures"),
        (([1.0], [1.0], [3], [1], [0]), "node"),
        (([1.0], [1.0], [0], [1, 1], [0]), "node, successes, failures"),
        (([-1.0], [1.0], [0], [1], [0]), "a"),
        (([1.0], [0.0], [0], [1], [0]), "b"),
    ],
)
def test_update_fractions_validates(args: tuple[object, ...], name: str) -> None:
    with pytest.raises(ValueError, match=name):
        update_fractions(*args)  # type: ignore[arg-type]


def test_update_fractions_allows_zero_failures_and_successes() -> None:
    a, b = update_fractions([1.0], [1.0], [0, 0], [0, 0], [0, 0])
    assert (a.tolist(), b.tolist()) == ([1.0], [1.0])


# ----------------------------------------------------------------------------- node rates


def test_node_rates_hand_worked() -> None:
    # Node 0: links Gamma(1, 2) and Gamma(2, 2): M = 0.5 + 1 = 1.5, V = 0.25 + 0.5 = 0.75,
    # alpha_n = M^2 / V = 3, beta_n = M / V = 2.  Node 1: a single link Gamma(3, 1).
    alpha, beta = node_rates([1.0, 3.0, 2.0], [2.0, 1.0, 2.0], [0, 1, 0], 2)
    np.testing.assert_allclose(alpha, [3.0, 3.0], rtol=1e-14)
    np.testing.assert_allclose(beta, [2.0, 1.0], rtol=1e-14)


def test_node_rates_unequal_rates() -> None:
    # Gamma(2, 1) + Gamma(1, 4): M = 2.25, V = 2 + 1/16 = 2.0625.
    alpha, beta = node_rates([2.0, 1.0], [1.0, 4.0], [0, 0], 1)
    assert alpha[0] == pytest.approx(2.25**2 / 2.0625, rel=1e-14)
    assert beta[0] == pytest.approx(2.25 / 2.0625, rel=1e-14)


@given(
    data=st.lists(
        st.tuples(st.floats(0.1, 50.0), st.floats(1.0, 3600.0), st.integers(0, 3)),
        min_size=4,
        max_size=12,
    )
)
@FAST
def test_node_rates_match_moments_of_the_sum(data: list[tuple[float, float, int]]) -> None:
    alpha = np.array([d[0] for d in data])
    beta = np.array([d[1] for d in data])
    origin = np.array([i % 4 if i < 4 else d[2] for i, d in enumerate(data)])
    alpha_n, beta_n = node_rates(alpha, beta, origin, 4)
    mean_n, var_n = gamma_mean_var(alpha_n, beta_n)
    for n in range(4):
        sel = origin == n
        assert mean_n[n] == pytest.approx(np.sum(alpha[sel] / beta[sel]), rel=1e-10)
        assert var_n[n] == pytest.approx(np.sum(alpha[sel] / beta[sel] ** 2), rel=1e-10)


def test_node_rates_equal_betas_are_exact_sum() -> None:
    alpha, beta = node_rates([0.5, 2.0, 4.5], [30.0, 30.0, 30.0], [0, 0, 0], 1)
    np.testing.assert_allclose(alpha, [7.0], rtol=1e-14)
    np.testing.assert_allclose(beta, [30.0], rtol=1e-14)


def test_node_rates_monte_carlo() -> None:
    rng = np.random.default_rng(20240601)
    alpha = np.array([2.0, 5.0, 0.7, 3.0, 1.5])
    beta = np.array([60.0, 300.0, 20.0, 90.0, 45.0])
    origin = np.array([0, 0, 0, 1, 1])
    samples = rng.gamma(shape=alpha, scale=1.0 / beta, size=(200_000, alpha.size))
    sums = np.stack([samples[:, origin == n].sum(axis=1) for n in range(2)], axis=1)
    alpha_n, beta_n = node_rates(alpha, beta, origin, 2)
    np.testing.assert_allclose(sums.mean(axis=0), alpha_n / beta_n, rtol=0.01)
    np.testing.assert_allclose(sums.var(axis=0), alpha_n / beta_n**2, rtol=0.03)


@pytest.mark.parametrize(
    ("args", "name"),
    [
        (([1.0, 1.0], [1.0, 1.0], [0, 0], 2), "link_origin"),  # node 1 has no link
        (([1.0], [1.0], [2], 2), "link_origin"),
        (([1.0, 1.0], [1.0, 1.0], [0], 1), "link_origin"),
        (([1.0], [1.0], [0], 0), "n_nodes"),
        (([1.0], [1.0], [0], -1), "n_nodes"),
        (([1.0], [1.0], [0], 1.0), "n_nodes"),
        (([np.nan], [1.0], [0], 1), "alpha"),
        (([1.0], [-2.0], [0], 1), "beta"),
    ],
)
def test_node_rates_validates(args: tuple[object, ...], name: str) -> None:
    with pytest.raises(ValueError, match=name):
        node_rates(*args)  # type: ignore[arg-type]


# ----------------------------------------------------------------------------- Beliefs


def test_beliefs_initial_uses_prior() -> None:
    prior = Prior(link_alpha=2.0, link_beta=30.0, fraction_a=0.5, fraction_b=4.0)
    beliefs = Beliefs.initial(3, 2, prior)
    np.testing.assert_array_equal(beliefs.link_alpha, [2.0, 2.0, 2.0])
    np.testing.assert_array_equal(beliefs.link_beta, [30.0, 30.0, 30.0])
    np.testing.assert_array_equal(beliefs.node_a, [0.5, 0.5])
    np.testing.assert_array_equal(beliefs.node_b, [4.0, 4.0])
    assert (beliefs.n_links, beliefs.n_nodes) == (3, 2)
    default = Beliefs.initial(1, 1)
    assert (default.link_alpha[0], default.link_beta[0]) == (1.0, 60.0)


def test_beliefs_arrays_are_read_only_copies() -> None:
    source = np.array([1.0, 2.0])
    one = np.ones(1)
    beliefs = Beliefs(link_alpha=source, link_beta=source, node_a=one, node_b=one)
    source[0] = 99.0
    assert beliefs.link_alpha[0] == 1.0
    with pytest.raises(ValueError):
        beliefs.link_alpha[0] = 5.0
    with pytest.raises(dataclasses.FrozenInstanceError):
        beliefs.node_a = np.ones(1)  # type: ignore[misc]


def test_beliefs_updates_return_new_objects() -> None:
    b0 = Beliefs.initial(2, 2)
    b1 = b0.observe_links([1, 1], [2, 3], [30.0, 30.0])
    b2 = b1.observe_nodes([0], [2], [5])
    np.testing.assert_array_equal(b0.link_alpha, [1.0, 1.0])
    np.testing.assert_array_equal(b1.link_alpha, [1.0, 6.0])
    np.testing.assert_array_equal(b1.link_beta, [60.0, 120.0])
    np.testing.assert_array_equal(b1.node_a, [1.0, 1.0])
    np.testing.assert_array_equal(b2.node_a, [3.0, 1.0])
    np.testing.assert_array_equal(b2.node_b, [6.0, 1.0])
    np.testing.assert_array_equal(b2.link_alpha, b1.link_alpha)


def test_beliefs_node_rates() -> None:
    beliefs = Beliefs.initial(3, 2).observe_links([0, 2], [4, 1], [60.0, 30.0])
    alpha, beta = beliefs.node_rates([0, 0, 1])
    expect = node_rates(beliefs.link_alpha, beliefs.link_beta, [0, 0, 1], 2)
    np.testing.assert_array_equal(alpha, expect[0])
    np.testing.assert_array_equal(beta, expect[1])
    np.testing.assert_allclose(alpha[1] / beta[1], 2.0 / 90.0)
    with pytest.raises(ValueError, match="link_origin"):
        beliefs.node_rates([0, 0])


@pytest.mark.parametrize(
    ("call", "name"),
    [
        (lambda b: b.observe_links([5], [1], [1.0]), "link"),
        (lambda b: b.observe_links([0], [-1], [1.0]), "count"),
        (lambda b: b.observe_links([0], [1], [0.0]), "window"),
        (lambda b: b.observe_nodes([0], [-1], [1]), "customers"),
        (lambda b: b.observe_nodes([0], [1], [np.nan]), "non_customers"),
        (lambda b: b.observe_nodes([2], [1], [1]), "node"),
    ],
)
def test_beliefs_validate_observations(call: object, name: str) -> None:
    with pytest.raises(ValueError, match=name):
        call(Beliefs.initial(2, 2))  # type: ignore[operator]


@pytest.mark.parametrize(
    ("kwargs", "name"),
    [
        ({"link_alpha": [0.0], "link_beta": [1.0], "node_a": [1.0], "node_b": [1.0]}, "link_alpha"),
        ({"link_alpha": [1.0], "link_beta": [1.0, 2.0], "node_a": [1.0], "node_b": [1.0]}, "link"),
        ({"link_alpha": [1.0], "link_beta": [1.0], "node_a": [np.nan], "node_b": [1.0]}, "node_a"),
    ],
)
def test_beliefs_validate_construction(kwargs: dict[str, object], name: str) -> None:
    with pytest.raises(ValueError, match=name):
        Beliefs(**kwargs)  # type: ignore[arg-type]


@pytest.mark.parametrize(
    ("args", "name"), [((-1, 2), "n_links"), ((1, 1.5), "n_nodes"), ((1, 1, "x"), "prior")]
)
def test_beliefs_initial_validates(args: tuple[object, ...], name: str) -> None:
    with pytest.raises(ValueError, match=name):
        Beliefs.initial(*args)  # type: ignore[arg-type]
