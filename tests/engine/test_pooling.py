"""Tests for app.engine._pooling: the pooled prior, against its definition as one more link."""

from __future__ import annotations

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from app.engine import Beliefs, Prior, anchored_beliefs, pooled_prior

SETTINGS = settings(max_examples=40, deadline=None)

positive = st.floats(1e-3, 1e3)
counts = st.lists(st.integers(0, 500), min_size=1, max_size=8)


def stats(peds: list[int], windows: list[float], cust: list[int], non: list[int]) -> dict:
    return {
        "pedestrians": np.array(peds, dtype=float),
        "window_s": np.array(windows, dtype=float),
        "customers": np.array(cust, dtype=float),
        "non_customers": np.array(non, dtype=float),
    }


@st.composite
def observed(draw: st.DrawFn) -> tuple[Prior, dict]:
    prior = Prior(draw(positive), draw(positive), draw(positive), draw(positive))
    peds = draw(counts)
    windows = draw(st.lists(st.floats(0.0, 1e4), min_size=len(peds), max_size=len(peds)))
    cust = draw(counts)
    non = draw(st.lists(st.integers(0, 500), min_size=len(cust), max_size=len(cust)))
    return prior, stats(peds, windows, cust, non)


def test_without_observations_it_is_the_prior() -> None:
    prior = Prior(0.0154, 60.0, 1.0, 1.0)
    zero = stats([0, 0], [0.0, 0.0], [0, 0, 0], [0, 0, 0])
    assert pooled_prior(prior, **zero) == prior


@SETTINGS
@given(observed())
def test_it_is_the_prior_counted_as_one_more_link_and_node(case: tuple[Prior, dict]) -> None:
    prior, s = case
    p = pooled_prior(prior, **s)
    # The weights are the configured prior's.
    assert p.link_beta == prior.link_beta
    assert p.fraction_a + p.fraction_b == pytest.approx(prior.fraction_a + prior.fraction_b)
    # The mean: pool the prior's pseudo-observations with every link's (node's) data.
    links = [
        (prior.link_alpha, prior.link_beta),
        *zip(s["pedestrians"], s["window_s"], strict=True),
    ]
    rate = sum(c for c, _ in links) / sum(w for _, w in links)
    assert p.link_alpha / p.link_beta == pytest.approx(rate, rel=1e-12)
    nodes = [
        (prior.fraction_a, prior.fraction_b),
        *zip(s["customers"], s["non_customers"], strict=True),
    ]
    share = sum(k for k, _ in nodes) / sum(k + m for k, m in nodes)
    assert p.fraction_a / (p.fraction_a + p.fraction_b) == pytest.approx(share, rel=1e-12)


@SETTINGS
@given(observed())
def test_it_does_not_depend_on_the_order_of_links_or_nodes(case: tuple[Prior, dict]) -> None:
    prior, s = case
    perm = np.random.default_rng(7).permutation
    shuffled = dict(s)
    i, j = perm(len(s["pedestrians"])), perm(len(s["customers"]))
    shuffled.update(
        pedestrians=s["pedestrians"][i],
        window_s=s["window_s"][i],
        customers=s["customers"][j],
        non_customers=s["non_customers"][j],
    )
    a, b = pooled_prior(prior, **s), pooled_prior(prior, **shuffled)
    assert (a.link_alpha, a.fraction_a, a.fraction_b) == pytest.approx(
        (b.link_alpha, b.fraction_a, b.fraction_b), rel=1e-12
    )


def test_an_unwatched_node_takes_the_network_fraction() -> None:
    prior = Prior(0.0154, 60.0, 1.0, 1.0)
    s = stats([30, 0], [600.0, 0.0], [3, 0, 0], [97, 0, 0])
    p = pooled_prior(prior, **s)
    bel = Beliefs.initial(2, 3, p).observe_nodes([0], [3], [97])
    frac = bel.node_a / (bel.node_a + bel.node_b)
    # The watched node keeps its own evidence; the others move from 1/2 to about 4/102.
    assert frac[0] == pytest.approx((3 + p.fraction_a) / (100 + 2.0), rel=1e-12)
    assert frac[1] == frac[2] == pytest.approx(4 / 102)
    # An undriven link takes the network's rate, 30 / 660 s, instead of the prior's.
    rate = bel.link_alpha / bel.link_beta
    assert rate[1] == pytest.approx((30 + 0.0154) / 660.0)


@pytest.mark.parametrize(
    ("field", "value"),
    [("pedestrians", [-1.0, 0.0]), ("window_s", [0.0]), ("customers", [np.nan, 0, 0])],
)
def test_bad_statistics_name_the_field(field: str, value: list[float]) -> None:
    s = stats([1, 1], [1.0, 1.0], [0, 0, 0], [0, 0, 0])
    s[field] = np.array(value)
    with pytest.raises(ValueError, match=field):
        pooled_prior(Prior(), **s)
    with pytest.raises(ValueError, match="prior"):
        pooled_prior(None, **stats([1], [1.0], [0], [0]))  # type: ignore[arg-type]


_positive = st.floats(1e-3, 1e4)


@settings(max_examples=200, deadline=None)
@given(
    alpha=st.lists(_positive, min_size=1, max_size=6),
    a=st.lists(_positive, min_size=1, max_size=4),
    beta0=_positive,
    weight=st.floats(1e-2, 100.0),
    seen=st.floats(0.0, 1e6),
)
def test_anchored_beliefs_keep_the_long_run_means_without_recent_evidence(
    alpha: list[float], a: list[float], beta0: float, weight: float, seen: float
) -> None:
    """No recent evidence: every mean is the long-run one, at the prior's weight; evidence
    that is recent only (a long-run equal to it) moves the mean to it as it grows."""
    n_links, n_nodes = len(alpha), len(a)
    long_run = Beliefs(
        np.array(alpha), np.linspace(1.0, 50.0, n_links), np.array(a), np.full(n_nodes, 2.0)
    )
    prior = Prior(1.0, beta0, weight / 2, weight / 2)
    zero_l, zero_n = np.zeros(n_links), np.zeros(n_nodes)
    b = anchored_beliefs(
        long_run, prior, pedestrians=zero_l, window_s=zero_l, customers=zero_n, non_customers=zero_n
    )
    np.testing.assert_allclose(
        b.link_alpha / b.link_beta, long_run.link_alpha / long_run.link_beta, rtol=1e-12
    )
    np.testing.assert_allclose(b.link_beta, beta0)
    np.testing.assert_allclose(b.node_a + b.node_b, weight, rtol=1e-12)
    np.testing.assert_allclose(
        b.node_a / (b.node_a + b.node_b), long_run.node_a / (long_run.node_a + long_run.node_b)
    )
    # Recent evidence at 2 pedestrians a second over `seen` seconds: the mean is the
    # weighted average of the anchor's and 2, by weight beta0 against seen.
    b = anchored_beliefs(
        long_run,
        prior,
        pedestrians=np.full(n_links, 2.0 * seen),
        window_s=np.full(n_links, seen),
        customers=zero_n,
        non_customers=zero_n,
    )
    anchor = long_run.link_alpha / long_run.link_beta
    want = (beta0 * anchor + 2.0 * seen) / (beta0 + seen)
    np.testing.assert_allclose(b.link_alpha / b.link_beta, want, rtol=1e-9)


def test_anchored_beliefs_name_a_bad_argument() -> None:
    long_run = Beliefs.initial(2, 1)
    ok = {"pedestrians": [0, 0], "window_s": [0, 0], "customers": [0], "non_customers": [0]}
    with pytest.raises(ValueError, match="long_run"):
        anchored_beliefs(object(), Prior(), **ok)  # type: ignore[arg-type]
    with pytest.raises(ValueError, match="window_s"):
        anchored_beliefs(long_run, Prior(), **{**ok, "window_s": [0, -1]})
    with pytest.raises(ValueError, match="customers"):
        anchored_beliefs(long_run, Prior(), **{**ok, "customers": [0, 0]})
