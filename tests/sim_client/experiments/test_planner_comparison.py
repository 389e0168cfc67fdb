"""Experiment 3: expected value vs chance-constrained on negative-binomial arrivals."""

from __future__ import annotations

import itertools
import math

import numpy as np
import pytest
from scipy import stats

from app.engine import allocation_cost, oracle_cost
from sim_client.experiments._planner_comparison import (
    DEFAULT_STDS,
    nb_cdf,
    planner_comparison,
    sample_arrivals,
)

MEAN = 5.0
GRID = (math.sqrt(MEAN), 3.0, 5.0, 8.0)


def _dist(std: float) -> stats.rv_discrete:
    var = std * std
    if var <= MEAN * (1 + 1e-9):
        return stats.poisson(MEAN)
    return stats.nbinom(MEAN**2 / (var - MEAN), MEAN / var)


def test_same_generator_state_gives_the_same_result() -> None:
    a = planner_comparison(rng=np.random.default_rng(7), stds=GRID, n_samples=200)
    b = planner_comparison(rng=np.random.default_rng(7), stds=GRID, n_samples=200)
    c = planner_comparison(rng=np.random.default_rng(8), stds=GRID, n_samples=200)
    assert a == b
    assert a["chance_constrained"]["max_cost"] != c["chance_constrained"]["max_cost"]


def test_output_shape() -> None:
    out = planner_comparison(rng=np.random.default_rng(0), stds=GRID, n_samples=50)
    assert out["std"] == list(GRID)
    assert (out["mean"], out["eta"], out["n_nodes"], out["n_samples"]) == (MEAN, 0.99, 33, 50)
    for planner in ("expected_value", "chance_constrained"):
        for key in ("mean_cost", "mean_cost_std", "max_cost", "max_cost_std"):
            assert len(out[planner][key]) == len(GRID)
            assert all(isinstance(x, float) and x >= 0.0 for x in out[planner][key])
        assert out[planner]["vehicles"] == [33 * v for v in out[planner]["vehicles_per_node"]]


def test_default_grid_starts_at_poisson_and_grows() -> None:
    assert DEFAULT_STDS[0] == pytest.approx(math.sqrt(MEAN))
    assert all(b > a for a, b in itertools.pairwise(DEFAULT_STDS))


def test_plans_are_the_exact_optima_of_their_criteria() -> None:
    # Exact, sample-free properties.  With no fleet limit each node gets its own optimum:
    # expected value minimises E[(c - v)^2] = var + (mean - v)^2, so v = mean = 5 and its
    # exact expected node cost is never above the chance-constrained plan's; the
    # chance-constrained plan minimises the eta-quantile of (c - v)^2, so that quantile is
    # never above the expected-value plan's.
    out = planner_comparison(rng=np.random.default_rng(0), stds=GRID, n_samples=10)
    ev, cc = out["expected_value"], out["chance_constrained"]
    assert ev["vehicles_per_node"] == [5] * len(GRID)
    for i, std in enumerate(GRID):
        dist = _dist(std)
        k = np.arange(int(dist.ppf(1 - 1e-12)) + 1)
        pmf = dist.pmf(k)

        def quantile(v: int, pmf: np.ndarray = pmf, k: np.ndarray = k) -> float:
            cost = (k - v) ** 2
            order = np.argsort(cost, kind="stable")
            mass = np.cumsum(pmf[order])
            return float(cost[order][np.searchsorted(mass, 0.99 - 1e-12)])

        def expected(v: int, pmf: np.ndarray = pmf, k: np.ndarray = k) -> float:
            return float(np.sum(pmf * (k - v) ** 2))

        v_ev, v_cc = ev["vehicles_per_node"][i], cc["vehicles_per_node"][i]
        assert quantile(v_cc) <= quantile(v_ev)
        assert all(quantile(v_cc) <= quantile(v) for v in range(k.size))
        assert expected(v_ev) <= expected(v_cc) + 1e-9
        assert ev["expected_node_cost"][i] == pytest.approx(expected(v_ev), rel=1e-6)
        assert cc["expected_node_cost"][i] == pytest.approx(expected(v_cc), rel=1e-6)
        # For these right-skewed counts the chance-constrained plan covers the upper tail:
        # never fewer vehicles than the median, nor than the expected-value plan.
        assert v_cc >= dist.median()
        assert v_cc >= v_ev


def test_poisson_plans_coincide() -> None:
    out = planner_comparison(rng=np.random.default_rng(0), stds=[math.sqrt(MEAN)], n_samples=100)
    ev, cc = out["expected_value"], out["chance_constrained"]
    assert ev["vehicles_per_node"] == cc["vehicles_per_node"] == [5]
    assert ev["max_cost"] == cc["max_cost"]


def test_paper_ranking_holds_on_a_large_sample() -> None:
    # At std 6 (variance 7.2x the mean) the plans are v = 5 (EV) and v = 13 (CC).  Over 1000
    # samples the per-sample max cost has std ~400 (EV) and ~240 (CC), so the standard error
    # of each mean is below 13 while the gap between them is ~170: the ranking CC < EV on max
    # cost fails with negligible probability.  Mean cost: EV ~36 vs CC ~100 with standard
    # errors below 1.
    out = planner_comparison(rng=np.random.default_rng(1), stds=[6.0], n_samples=1000)
    ev, cc = out["expected_value"], out["chance_constrained"]
    assert cc["max_cost"][0] < ev["max_cost"][0]
    assert ev["mean_cost"][0] < cc["mean_cost"][0]
    # The sampled mean cost estimates the exact E[C_n] (5 standard errors).
    for p in (ev, cc):
        se = p["mean_cost_std"][0] / math.sqrt(1000)
        assert abs(p["mean_cost"][0] - p["expected_node_cost"][0]) < 5 * se


def test_scores_match_the_engine_cost_of_the_sampled_counts() -> None:
    out = planner_comparison(rng=np.random.default_rng(3), stds=[4.0], n_samples=20)
    counts = sample_arrivals(MEAN, 4.0, n_nodes=33, n_samples=20, rng=np.random.default_rng(3))
    for planner in ("expected_value", "chance_constrained"):
        v = np.full(33, out[planner]["vehicles_per_node"][0])
        means = [allocation_cost(oracle_cost(c, 60), v) / 33 for c in counts]
        maxima = [float(np.max((c - v) ** 2)) for c in counts]
        assert out[planner]["mean_cost"][0] == pytest.approx(np.mean(means))
        assert out[planner]["max_cost"][0] == pytest.approx(np.mean(maxima))
        assert out[planner]["max_cost_std"][0] == pytest.approx(np.std(maxima))


def test_samples_have_the_requested_moments() -> None:
    c = sample_arrivals(MEAN, 5.0, n_nodes=33, n_samples=3000, rng=np.random.default_rng(0))
    assert c.shape == (3000, 33)
    # 99000 draws: standard error of the mean 5/sqrt(99000) ~ 0.016.
    assert abs(c.mean() - MEAN) < 0.1
    assert abs(c.std() - 5.0) < 0.2


def test_cdf_reaches_full_mass() -> None:
    F = nb_cdf(MEAN, 8.0, n_nodes=3)
    assert F.shape[0] == 3
    assert F[0, -1] >= 1 - 1e-12
    assert np.all(np.diff(F, axis=1) >= 0)
    assert F[0, 4] == pytest.approx(_dist(8.0).cdf(4))


@pytest.mark.parametrize(
    ("kwargs", "name"),
    [
        ({"stds": [2.0]}, "stds"),
        ({"stds": []}, "stds"),
        ({"eta": 1.0}, "eta"),
        ({"rate_per_min": 0.0}, "rate_per_min"),
        ({"n_samples": 0}, "n_samples"),
        ({"n_nodes": 0}, "n_nodes"),
    ],
)
def test_bad_arguments_are_named(kwargs: dict[str, object], name: str) -> None:
    with pytest.raises(ValueError, match=name):
        planner_comparison(rng=np.random.default_rng(0), **kwargs)  # type: ignore[arg-type]


def test_rng_must_be_a_generator() -> None:
    with pytest.raises(ValueError, match="rng"):
        planner_comparison(rng=0)  # type: ignore[arg-type]
