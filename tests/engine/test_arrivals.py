"""Predictive arrival distribution: accuracy against mpmath over the whole supported box."""

from __future__ import annotations

import math

import mpmath as mp
import numpy as np
import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from app.engine import _arrivals, arrival_cdf, arrival_pmf
from tests.engine import mp_reference


def log_uniform(lo: float, hi: float) -> st.SearchStrategy[float]:
    return st.floats(math.log(lo), math.log(hi)).map(math.exp)


@st.composite
def box_params(draw: st.DrawFn) -> tuple[float, float, float, float, float]:
    """A point of the box the issue specifies, log-uniform in every coordinate."""
    beta = draw(log_uniform(0.01, 5000.0))
    alpha = max(draw(log_uniform(0.001, 100.0)) * beta, 0.05)
    total = draw(log_uniform(0.2, 10_000.0))
    frac = draw(log_uniform(1e-4, 1.0))
    a = max(frac * total, 0.1)
    b = max(total - a, 0.1)
    horizon = draw(log_uniform(0.1, 60.0))
    return alpha, beta, a, b, horizon


def reference(alpha: float, beta: float, a: float, b: float, horizon: float, c: int) -> float:
    """mpmath's closed form, or its quadrature of the defining integral where hyp2f1 fails."""
    try:
        value = mp_reference.closed_form(alpha, beta, a, b, horizon, c)
    except (ValueError, mp.libmp.NoConvergence):
        return mp_reference.integral(alpha, beta, a, b, horizon, c)
    if not 0.0 <= value <= 1.0:
        return mp_reference.integral(alpha, beta, a, b, horizon, c)
    return value


def assert_accurate(got: float, params: tuple[float, ...], c: int) -> None:
    want = reference(*params, c)  # type: ignore[arg-type]
    if not _within(got, want):
        # mpmath's hyp2f1 can itself lose digits for large parameters: the quadrature decides.
        want = mp_reference.integral(*params, c)  # type: ignore[arg-type]
    assert _within(got, want), f"P({c}) at {params}: got {got!r}, mpmath {want!r}"


def _within(got: float, want: float) -> bool:
    if abs(got - want) > 1e-10:
        return False
    return want < 1e-12 or abs(got - want) <= 1e-7 * want


@settings(max_examples=150, deadline=None, suppress_health_check=[HealthCheck.too_slow])
@given(params=box_params(), max_count=st.sampled_from([0, 5, 50, 200]), data=st.data())
def test_pmf_matches_mpmath_over_the_box(
    params: tuple[float, float, float, float, float], max_count: int, data: st.DataObject
) -> None:
    pmf = arrival_pmf(*params, max_count=max_count)
    assert pmf.shape == (max_count + 1,)
    counts = {0, max_count, data.draw(st.integers(0, max_count))}
    # Also the count nearest the mean, where most of the mass is.
    alpha, beta, a, b, horizon = params
    counts.add(min(max_count, int(a / (a + b) * alpha / beta * horizon)))
    for c in sorted(counts):
        assert_accurate(float(pmf[c]), params, c)


@settings(max_examples=200, deadline=None)
@given(params=box_params(), max_count=st.sampled_from([1, 20, 80]))
def test_recurrence_agrees_with_quadrature_where_trusted(
    params: tuple[float, float, float, float, float], max_count: int
) -> None:
    alpha, beta, a, b, horizon = (np.array([v]) for v in params)
    z = horizon / beta
    logp, trusted = _arrivals._recurrence_path(alpha, a, b, z, max_count)
    quad = np.exp(_arrivals._quadrature_logpmf(alpha, a, b, z, max_count)[0])
    if trusted[0]:
        fast = np.exp(logp[0])
        assert np.all(np.abs(fast - quad) <= 1e-10)
        big = quad >= 1e-12
        assert np.all(np.abs(fast - quad)[big] <= 1e-8 * quad[big])


@settings(max_examples=25, deadline=None)
@given(params=box_params())
def test_closed_form_reference_agrees_with_quadrature_reference(
    params: tuple[float, float, float, float, float],
) -> None:
    """The two mpmath references are independent; where hyp2f1 converges they agree."""
    try:
        closed = mp_reference.closed_form(*params, 2)
    except (ValueError, mp.libmp.NoConvergence):
        return
    if 0.0 <= closed <= 1.0:
        assert closed == pytest.approx(mp_reference.integral(*params, 2), rel=1e-9, abs=1e-14)


def test_naive_closed_form_in_double_precision_is_wrong_where_weak_priors_live() -> None:
    """Why the module never evaluates 2F1 at -horizon/beta in double precision."""
    from scipy import special

    alpha, beta, a, b, horizon, c = 0.05, 0.0505, 83.67, 389.68, 27.24, 3
    z = horizon / beta
    log_front = (
        special.gammaln(alpha + c)
        - special.gammaln(c + 1)
        - special.gammaln(alpha)
        + special.gammaln(a + c)
        - special.gammaln(a)
        + special.gammaln(a + b)
        - special.gammaln(a + b + c)
    )
    naive = math.exp(log_front) * z**c * special.hyp2f1(a + c, alpha + c, a + b + c, -z)
    exact = mp_reference.integral(alpha, beta, a, b, horizon, c)
    ours = float(arrival_pmf(alpha, beta, a, b, horizon, max_count=c)[c])
    assert ours == pytest.approx(exact, rel=1e-9)
    assert not math.isclose(naive, exact, rel_tol=1e-3)  # scipy 1.17 returns NaN here


@settings(max_examples=100, deadline=None)
@given(params=box_params(), max_count=st.integers(0, 120))
def test_cdf_is_the_running_sum_and_monotone(
    params: tuple[float, float, float, float, float], max_count: int
) -> None:
    pmf = arrival_pmf(*params, max_count=max_count)
    cdf = arrival_cdf(*params, max_count=max_count)
    assert np.all(pmf >= 0)
    assert np.all(np.diff(cdf) >= 0)
    assert np.all(cdf <= 1.0)
    np.testing.assert_allclose(cdf, np.minimum(np.cumsum(pmf), 1.0), rtol=0, atol=1e-15)


def log_factorial_moment(
    k: int, alpha: float, beta: float, a: float, b: float, horizon: float
) -> float:
    """``log E[c (c-1) ... (c-k+1)]``, exactly: ``t**k E[p**k] E[lam**k]`` for the compound law.

    Given ``p`` and ``lam`` the count is Poisson with factorial moments ``(p lam t)**k``;
    ``E[p**k] = (a)_k / (a+b)_k`` and ``E[lam**k] = (alpha)_k / beta**k``.
    """
    lg = math.lgamma
    return (
        k * math.log(horizon / beta)
        + lg(a + k)
        - lg(a)
        - lg(a + b + k)
        + lg(a + b)
        + lg(alpha + k)
        - lg(alpha)
    )


def truncation_for(
    params: tuple[float, float, float, float, float], mass: float, mean_part: float
) -> int:
    """Smallest ``M`` with ``P(c > M) <= mass`` and ``E[c; c > M] <= mean_part``, provably.

    Markov's inequality on falling factorials: for ``c > M`` and ``1 <= k <= M``,
    ``c^(k) >= (M+1)^(k)`` and ``c^(k+1) >= c M^(k)``, so
    ``P(c > M) <= E[c^(k)] / (M+1)^(k)`` and ``E[c; c > M] <= E[c^(k+1)] / M^(k)``; the
    best ``k <= 64`` is taken.
    """
    log_moment = [log_factorial_moment(k, *params) for k in range(66)]

    def log_falling(m: int, k: int) -> float:
        return math.lgamma(m + 1) - math.lgamma(m - k + 1)

    def enough(m: int) -> bool:
        ks = range(1, min(64, m) + 1)
        tail_mass = min(log_moment[k] - log_falling(m + 1, k) for k in ks)
        tail_mean = min(log_moment[k + 1] - log_falling(m, k) for k in ks)
        return tail_mass <= math.log(mass) and tail_mean <= math.log(mean_part)

    hi = 1
    while not enough(hi):
        hi *= 2
    lo = hi // 2  # not enough (or 0)
    while hi - lo > 1:
        mid = (lo + hi) // 2
        lo, hi = (lo, mid) if enough(mid) else (mid, hi)
    return hi


@settings(max_examples=60, deadline=None)
@given(
    alpha=log_uniform(0.05, 50.0),
    beta=log_uniform(1.0, 500.0),
    a=log_uniform(0.5, 50.0),
    b=log_uniform(0.5, 500.0),
    horizon=log_uniform(0.1, 10.0),
)
def test_mean_is_the_iterated_expectation(
    alpha: float, beta: float, a: float, b: float, horizon: float
) -> None:
    """E[c] = a/(a+b) * alpha/beta * horizon (the paper's iterated expectation).

    The pmf is truncated where the tail provably holds at most 1e-12 of the mass and 1e-10 of
    the mean, so on every example the truncated sums must match the untruncated values.
    """
    mean = a / (a + b) * alpha / beta * horizon
    params = (alpha, beta, a, b, horizon)
    max_count = truncation_for(params, mass=1e-12, mean_part=1e-10 * mean)
    assert max_count <= 2000  # the box keeps the check cheap
    pmf = arrival_pmf(*params, max_count=max_count)
    assert float(pmf.sum()) == pytest.approx(1.0, abs=1e-10)
    assert float(np.arange(max_count + 1) @ pmf) == pytest.approx(mean, rel=1e-8)


def test_truncation_bound_is_sharp_enough_and_sound() -> None:
    """The bound of the mean test on a case with a closed form: alpha = a = b = 1, z = 1.

    There ``P(c) = integral_0^1 p**c / (1 + p)**(c + 1) dp``; the tail beyond the chosen
    truncation must be below the bound, and the truncation not absurdly far out.
    """
    params = (1.0, 1.0, 1.0, 1.0, 1.0)
    m = truncation_for(params, mass=1e-12, mean_part=1e-10 * 0.5)
    with mp.workdps(30):
        tail = float(mp.quad(lambda p: (p / (1 + p)) ** (m + 1), [0, 1]))  # P(c > m)
    assert 0 < tail <= 1e-12
    assert m < 200


def test_broadcasting_matches_elementwise_calls() -> None:
    alpha = np.array([[0.5], [3.0], [40.0]])
    beta = np.array([1.0, 10.0, 200.0, 0.02])
    out = arrival_pmf(alpha, beta, 2.0, 30.0, 5.0, max_count=7)
    assert out.shape == (3, 4, 8)
    for i in range(3):
        for j in range(4):
            single = arrival_pmf(alpha[i, 0], beta[j], 2.0, 30.0, 5.0, max_count=7)
            np.testing.assert_allclose(out[i, j], single, rtol=1e-13, atol=0)
    assert arrival_pmf(1.0, 1.0, 1.0, 1.0, 1.0, max_count=3).shape == (4,)


def test_zero_horizon_means_no_arrivals() -> None:
    out = arrival_pmf([1.0, 2.0], 1.0, 1.0, 1.0, [0.0, 1.0], max_count=3)
    np.testing.assert_array_equal(out[0], [1.0, 0.0, 0.0, 0.0])
    assert out[1, 0] < 1.0


def test_known_value_uniform_fraction_exponential_rate() -> None:
    """alpha=1, beta=1, Beta(1,1), t=1: P(c) = int_0^1 p^c / (1+p)^(c+1) dp."""
    got = arrival_pmf(1.0, 1.0, 1.0, 1.0, 1.0, max_count=4)
    with mp.workdps(30):
        want = [float(mp.quad(lambda p, c=c: p**c / (1 + p) ** (c + 1), [0, 1])) for c in range(5)]
    np.testing.assert_allclose(got, want, rtol=1e-12)
    assert got[0] == pytest.approx(math.log(2), rel=1e-13)


@pytest.mark.parametrize(
    ("kwargs", "name"),
    [
        ({"alpha": float("nan")}, "alpha"),
        ({"alpha": -1.0}, "alpha"),
        ({"beta": 0.0}, "beta"),
        ({"a": float("inf")}, "a"),
        ({"b": -0.5}, "b"),
        ({"horizon": -1.0}, "horizon"),
        ({"horizon": float("nan")}, "horizon"),
        ({"max_count": -1}, "max_count"),
        ({"max_count": 2.5}, "max_count"),
        ({"max_count": True}, "max_count"),
        ({"alpha": [1.0, 2.0], "beta": [1.0, 2.0, 3.0]}, "broadcast"),
    ],
)
def test_invalid_arguments_name_the_argument(kwargs: dict[str, object], name: str) -> None:
    args: dict[str, object] = {
        "alpha": 1.0,
        "beta": 1.0,
        "a": 1.0,
        "b": 1.0,
        "horizon": 1.0,
        "max_count": 3,
    }
    args.update(kwargs)
    with pytest.raises(ValueError, match=name):
        arrival_pmf(**args)  # type: ignore[arg-type]
    with pytest.raises(ValueError, match=name):
        arrival_cdf(**args)  # type: ignore[arg-type]


def test_mass_is_kept_at_counts_in_the_thousands() -> None:
    """A uniform customer fraction spreads ~1000 expected customers over 0..2300.

    The grid points that dominate the large counts start far below the others at count 0;
    both paths must keep them (a regression: the quadrature path once lost half the mass).
    """
    args = (7066.7, 1060.0, 1.0, 1.0, 300.0)
    cdf = arrival_cdf(*args, max_count=2400)
    assert cdf[-1] == pytest.approx(1.0, abs=1e-9)
    z = np.array([args[4] / args[1]])
    one = (np.array([args[0]]), np.array([args[2]]), np.array([args[3]]))
    quad = np.exp(_arrivals._quadrature_logpmf(one[0], one[1], one[2], z, 2400)[0])
    assert float(quad.sum()) == pytest.approx(1.0, abs=1e-9)
    for c in (0, 1000, 2000):
        assert quad[c] == pytest.approx(mp_reference.integral(*args, c), rel=1e-9)
