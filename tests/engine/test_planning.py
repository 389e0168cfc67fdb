"""Tests for app.engine.planning: exact allocation and the planners' cost matrices."""

from __future__ import annotations

import itertools
import math

import numpy as np
import numpy.typing as npt
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from app.engine.planning import (
    _allocate,
    allocate,
    allocation_cost,
    chance_cost_matrix,
    expected_value_cost,
    oracle_cost,
    sensing_plan,
)

FloatArray = npt.NDArray[np.float64]
SETTINGS = settings(max_examples=150, deadline=None)


# ----------------------------------------------------------------------------- references


def knapsack_dp(cost: FloatArray, budget: int) -> tuple[float, int]:
    """Multiple-choice knapsack by dynamic programming over vehicles used.

    Returns the optimal cost and the fewest vehicles of any allocation attaining it (exact
    for integer costs).
    """
    best = [0.0] + [math.inf] * budget  # best[b]: min cost using exactly b vehicles so far
    for row in cost:
        new = [math.inf] * (budget + 1)
        for used, value in enumerate(best):
            if value == math.inf:
                continue
            for v in range(budget + 1 - used):
                new[used + v] = min(new[used + v], value + float(row[v]))
        best = new
    opt = min(best)
    return opt, best.index(opt)


def brute_force(cost: FloatArray, budget: int) -> tuple[float, int]:
    """Optimal cost and fewest vehicles at that cost, by enumerating every allocation."""
    n_nodes = cost.shape[0]
    results = [
        (sum(float(cost[n, v]) for n, v in enumerate(alloc)), sum(alloc))
        for alloc in itertools.product(range(budget + 1), repeat=n_nodes)
        if sum(alloc) <= budget
    ]
    return min(results)


def direct_chance_cost(cdf: FloatArray, eta: float) -> FloatArray:
    """K[n, v] by enumerating n, v and k = 0, 1, ... straight from the definition."""
    n_nodes, width = cdf.shape
    last = width - 1

    def cdf_at(n: int, j: int) -> float:
        return 0.0 if j < 0 else float(cdf[n, min(j, last)])

    out = np.empty((n_nodes, width))
    for n in range(n_nodes):
        for v in range(width):
            k = 0
            while cdf_at(n, v + k) - cdf_at(n, v - k - 1) < eta:
                k += 1
            out[n, v] = k * k
    return out


# ----------------------------------------------------------------------------- strategies


@st.composite
def integer_costs(draw: st.DrawFn) -> tuple[FloatArray, int]:
    n_nodes = draw(st.integers(1, 6))
    budget = draw(st.integers(0, 6))
    top = draw(st.sampled_from([3, 10, 100]))
    flat = draw(
        st.lists(
            st.integers(0, top), min_size=n_nodes * (budget + 1), max_size=n_nodes * (budget + 1)
        )
    )
    return np.array(flat, dtype=np.float64).reshape(n_nodes, budget + 1), budget


@st.composite
def float_costs(draw: st.DrawFn) -> tuple[FloatArray, int]:
    n_nodes = draw(st.integers(1, 6))
    budget = draw(st.integers(0, 6))
    flat = draw(
        st.lists(
            st.floats(-1e3, 1e3, allow_nan=False),
            min_size=n_nodes * (budget + 1),
            max_size=n_nodes * (budget + 1),
        )
    )
    return np.array(flat).reshape(n_nodes, budget + 1), budget


@st.composite
def expected_costs(draw: st.DrawFn) -> tuple[FloatArray, int]:
    budget = draw(st.integers(0, 8))
    means = draw(st.lists(st.floats(0.0, 6.0), min_size=1, max_size=7))
    return expected_value_cost(means, budget), budget


@st.composite
def pmf_cdfs(draw: st.DrawFn) -> tuple[FloatArray, float]:
    """CDFs of random PMFs over 0..K, possibly truncated (mass beyond K), with a valid eta."""
    n_nodes = draw(st.integers(1, 4))
    width = draw(st.integers(1, 9))
    weights = np.array(
        draw(
            st.lists(
                st.floats(0.0, 1.0),
                min_size=n_nodes * (width + 1),
                max_size=n_nodes * (width + 1),
            )
        )
    ).reshape(n_nodes, width + 1)
    weights[:, 0] += 1e-3
    pmf = weights / weights.sum(axis=1, keepdims=True)
    cdf = np.minimum(np.cumsum(pmf[:, :width], axis=1), 1.0)  # last column is the tail mass
    eta = draw(st.floats(1e-3, 0.999))
    eta = min(eta, float(cdf[:, -1].min()))
    if not 0.0 < eta < 1.0:
        eta = 0.5 * float(cdf[:, -1].min())
    return cdf, eta


def _check_integer_optimum(cost: FloatArray, budget: int, v: npt.NDArray[np.int64]) -> None:
    opt, fewest = knapsack_dp(cost, budget)
    assert v.dtype == np.int64 and v.shape == (cost.shape[0],)
    assert np.all(v >= 0) and int(v.sum()) <= budget
    assert allocation_cost(cost, v) == opt
    assert int(v.sum()) == fewest


# ----------------------------------------------------------------------------- allocate


@given(integer_costs())
@SETTINGS
def test_allocate_matches_dp_on_integer_costs(case: tuple[FloatArray, int]) -> None:
    cost, budget = case
    for reduce in (True, False):
        v, _ = _allocate(cost, budget, reduce=reduce)
        _check_integer_optimum(cost, budget, v)
    np.testing.assert_array_equal(allocate(cost, budget), _allocate(cost, budget)[0])


@given(float_costs())
@SETTINGS
def test_allocate_matches_dp_on_float_costs(case: tuple[FloatArray, int]) -> None:
    cost, budget = case
    opt, _ = knapsack_dp(cost, budget)
    for reduce in (True, False):
        v, _ = _allocate(cost, budget, reduce=reduce)
        assert np.all(v >= 0) and int(v.sum()) <= budget
        assert allocation_cost(cost, v) == pytest.approx(opt, abs=1e-9)


@given(expected_costs())
@SETTINGS
def test_allocate_matches_dp_on_expected_value_costs(case: tuple[FloatArray, int]) -> None:
    cost, budget = case
    opt, _ = knapsack_dp(cost, budget)
    v = allocate(cost, budget)
    assert int(v.sum()) <= budget
    assert allocation_cost(cost, v) == pytest.approx(opt, abs=1e-9)


@given(
    st.integers(1, 4).flatmap(
        lambda n: st.tuples(
            st.just(n),
            st.integers(0, 4),
            st.lists(st.integers(0, 9), min_size=n * 5, max_size=n * 5),
        )
    )
)
@SETTINGS
def test_allocate_matches_brute_force(case: tuple[int, int, list[int]]) -> None:
    n_nodes, budget, flat = case
    cost = np.array(flat, dtype=np.float64).reshape(n_nodes, 5)[:, : budget + 1]
    opt, fewest = brute_force(cost, budget)
    assert knapsack_dp(cost, budget) == (opt, fewest)  # the two references agree
    v = allocate(cost, budget)
    assert allocation_cost(cost, v) == opt
    assert int(v.sum()) == fewest


def test_allocate_every_step_is_exercised() -> None:
    rng = np.random.default_rng(7)
    seen: set[str] = set()
    for _ in range(200):
        n_nodes, budget = int(rng.integers(1, 8)), int(rng.integers(0, 8))
        cost = rng.integers(0, 30, size=(n_nodes, budget + 1)).astype(np.float64)
        v, step = _allocate(cost, budget)
        seen.add(step)
        _check_integer_optimum(cost, budget, v)
    assert seen == {"unconstrained", "bound", "cp-sat"}


def test_allocate_unconstrained_shortcut() -> None:
    cost = np.array([[1.0, 0.0, 1.0, 4.0], [0.0, 1.0, 4.0, 9.0], [3.0, 2.0, 2.0, 2.0]])
    v, step = _allocate(cost, 3)
    assert step == "unconstrained"
    assert v.tolist() == [1, 0, 1]  # row 2 ties at v = 1..3: the fewest vehicles win


def test_allocate_non_convex_row_beats_greedy() -> None:
    # Node 0 only pays off with two vehicles; a marginal-gain greedy would pick node 1.
    cost = np.array([[10.0, 10.0, 0.0], [5.0, 0.0, 0.0]])
    assert allocate(cost, 2).tolist() == [2, 0]
    assert allocate(cost[:, :2], 1).tolist() == [0, 1]


def test_allocate_solver_example_and_determinism() -> None:
    cost = np.array([[6.0, 9.0, 5.0, 6.0], [9.0, 7.0, 6.0, 5.0]])
    v, step = _allocate(cost, 3)
    assert step == "cp-sat"
    assert v.tolist() == [0, 3]
    # Cost 3 is reached by [2, 0] and by [0, 3]: the fewest vehicles win.
    cost = np.array([[5.0, 7.0, 1.0, 1.0], [2.0, 9.0, 4.0, 0.0]])
    v, step = _allocate(cost, 3)
    assert step == "cp-sat"
    assert v.tolist() == [2, 0]
    tied = np.array([[3.0, 0.0], [3.0, 0.0], [3.0, 0.0]])
    first = allocate(tied, 1)
    assert int(first.sum()) == 1
    for _ in range(5):
        np.testing.assert_array_equal(allocate(tied, 1), first)


def test_allocate_edge_cases() -> None:
    assert allocate(np.zeros((0, 4)), 3).shape == (0,)
    assert allocate(np.array([[5.0], [1.0]]), 0).tolist() == [0, 0]
    assert allocate([[9.0]], 0).tolist() == [0]
    assert allocate([[9, 4, 1], [4, 1, 0]], 2).tolist() in ([1, 1], [2, 0])
    assert allocate(np.zeros((3, 3)), 2).tolist() == [0, 0, 0]


def test_allocate_large_and_tiny_magnitudes() -> None:
    rng = np.random.default_rng(3)
    for scale in (1e-6, 1e6, 1e15):
        cost = np.round(rng.uniform(0.0, 1.0, size=(6, 5)) * scale, 3)
        opt, _ = knapsack_dp(cost, 4)
        got = allocation_cost(cost, allocate(cost, 4))
        assert got == pytest.approx(opt, rel=1e-12, abs=1e-15)


def test_allocate_scales_to_many_nodes() -> None:
    rng = np.random.default_rng(11)
    means = np.where(rng.random(400) < 0.9, rng.gamma(1.0, 0.3, 400), rng.gamma(2.0, 3.0, 400))
    cost = expected_value_cost(means, 40)
    v = allocate(cost, 40)
    assert int(v.sum()) == 40
    # Convex rows: the optimum equalises marginal gains, which a greedy on gains attains.
    greedy = np.zeros(400, dtype=np.int64)
    for _ in range(40):
        gains = cost[np.arange(400), greedy] - cost[np.arange(400), greedy + 1]
        greedy[int(np.argmax(gains))] += 1
    assert allocation_cost(cost, v) == pytest.approx(allocation_cost(cost, greedy), abs=1e-9)


@pytest.mark.parametrize(
    ("cost", "n_vehicles", "name"),
    [
        (np.zeros((2, 3)), 3, "cost"),
        (np.zeros(3), 2, "cost"),
        (np.array([[0.0, np.nan]]), 1, "cost"),
        (np.array([[0.0, np.inf]]), 1, "cost"),
        (np.array([[True, False]]), 1, "cost"),
        (np.zeros((2, 3)), -1, "n_vehicles"),
        (np.zeros((2, 3)), 2.0, "n_vehicles"),
        (np.zeros((2, 2)), True, "n_vehicles"),
        (np.array([[1e308, -1e308], [1e308, -1e308]]), 1, "cost"),
    ],
)
def test_allocate_validates(cost: FloatArray, n_vehicles: int, name: str) -> None:
    with pytest.raises(ValueError, match=name):
        allocate(cost, n_vehicles)


def test_allocation_cost() -> None:
    cost = np.array([[4.0, 1.0, 0.0], [9.0, 4.0, 1.0]])
    assert allocation_cost(cost, [1, 2]) == 2.0
    for bad in ([1], [0, 3], [0, -1], [0.5, 1], [[0, 1]]):
        with pytest.raises(ValueError, match="allocation"):
            allocation_cost(cost, bad)


# ----------------------------------------------------------------------------- cost matrices


def test_expected_value_cost_values() -> None:
    cost = expected_value_cost([0.0, 1.5, 4.0], 2)
    np.testing.assert_array_equal(cost, [[0.0, 1.0, 4.0], [2.25, 0.25, 0.25], [16.0, 9.0, 4.0]])
    assert expected_value_cost(np.zeros(0), 3).shape == (0, 4)


@pytest.mark.parametrize(
    ("mean", "n_vehicles", "name"),
    [
        ([-0.1], 2, "mean"),
        ([np.nan], 2, "mean"),
        ([[1.0]], 2, "mean"),
        ([1.0], -2, "n_vehicles"),
        ([1.0], 1.5, "n_vehicles"),
    ],
)
def test_expected_value_cost_validates(mean: object, n_vehicles: int, name: str) -> None:
    with pytest.raises(ValueError, match=name):
        expected_value_cost(mean, n_vehicles)  # type: ignore[arg-type]


def test_oracle_cost() -> None:
    np.testing.assert_array_equal(oracle_cost([2, 0], 3), expected_value_cost([2.0, 0.0], 3))
    np.testing.assert_array_equal(oracle_cost([2], 3), [[4.0, 1.0, 0.0, 1.0]])
    for bad in ([1.5], [-1], [np.nan]):
        with pytest.raises(ValueError, match="true_counts"):
            oracle_cost(bad, 2)
    with pytest.raises(ValueError, match="n_vehicles"):
        oracle_cost([1], -1)


def test_chance_cost_matrix_hand_worked() -> None:
    # PMF 0.5, 0.3, 0.2 on counts 0..2; eta = 0.75.
    # v=0: P(c=0)=0.5, P(c<=1)=0.8 -> k=1.  v=1: P(c=1)=0.3, P(0<=c<=2)=1 -> k=1.
    # v=2: P(c=2)=0.2, P(1<=c<=2)=0.5, P(0<=c<=2)=1 -> k=2.
    cdf = np.array([[0.5, 0.8, 1.0]])
    np.testing.assert_array_equal(chance_cost_matrix(cdf, 0.75), [[1.0, 1.0, 4.0]])
    np.testing.assert_array_equal(chance_cost_matrix(cdf, 0.5), [[0.0, 1.0, 1.0]])


@given(pmf_cdfs())
@SETTINGS
def test_chance_cost_matrix_matches_enumeration(case: tuple[FloatArray, float]) -> None:
    cdf, eta = case
    got = chance_cost_matrix(cdf, eta)
    np.testing.assert_array_equal(got, direct_chance_cost(cdf, eta))
    roots = np.sqrt(got)
    np.testing.assert_array_equal(roots, np.round(roots))  # perfect squares


@given(pmf_cdfs())
@settings(max_examples=40, deadline=None)
def test_chance_cost_matrix_per_node_eta(case: tuple[FloatArray, float]) -> None:
    cdf, eta = case
    etas = np.linspace(0.5, 1.0, cdf.shape[0]) * eta
    got = chance_cost_matrix(cdf, etas)
    for n in range(cdf.shape[0]):
        np.testing.assert_array_equal(got[n], chance_cost_matrix(cdf[n : n + 1], etas[n])[0])


@pytest.mark.parametrize("eta", [0.0, 1.0, -0.5, 1.5, float("nan"), True, [0.5, 0.5, 0.5]])
def test_chance_cost_matrix_validates_eta(eta: object) -> None:
    with pytest.raises(ValueError, match="eta"):
        chance_cost_matrix(np.array([[0.5, 1.0], [0.2, 1.0]]), eta)  # type: ignore[arg-type]


@pytest.mark.parametrize(
    "cdf",
    [
        np.array([0.5, 1.0]),
        np.zeros((2, 0)),
        np.array([[0.6, 0.5]]),
        np.array([[0.5, 1.1]]),
        np.array([[-0.1, 0.5]]),
        np.array([[0.5, np.nan]]),
    ],
)
def test_chance_cost_matrix_validates_cdf(cdf: FloatArray) -> None:
    with pytest.raises(ValueError, match="cdf"):
        chance_cost_matrix(cdf, 0.4)


def test_chance_cost_matrix_cdf_too_short() -> None:
    cdf = np.array([[0.5, 0.9, 0.95], [0.2, 0.5, 0.7]])
    assert chance_cost_matrix(cdf, 0.7).shape == (2, 3)
    with pytest.raises(ValueError, match="cdf must reach eta by its last count"):
        chance_cost_matrix(cdf, 0.9)


def test_chance_costs_feed_allocate() -> None:
    rng = np.random.default_rng(5)
    pmf = rng.dirichlet(np.ones(12), size=8)
    cdf = np.minimum(np.cumsum(pmf, axis=1), 1.0)
    cost = chance_cost_matrix(cdf, 0.9)[:, :6]
    _check_integer_optimum(cost, 5, allocate(cost, 5))


def test_sensing_plan() -> None:
    plan = sensing_plan(4)
    assert plan.dtype == np.int64 and plan.tolist() == [0, 0, 0, 0]
    assert sensing_plan(0).shape == (0,)
    for bad in (-1, 2.0, True):
        with pytest.raises(ValueError, match="n_nodes"):
            sensing_plan(bad)  # type: ignore[arg-type]
