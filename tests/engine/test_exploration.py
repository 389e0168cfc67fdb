from __future__ import annotations

import math
from collections import Counter
from typing import Any

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from app.engine.exploration import plan_exploration, route_gains, variance_reduction
from app.engine.network import Network, Speeds, grid_network, random_city_network


def _objective(alpha: Any, beta: Any, time: Any, visits: dict[int, float]) -> dict[int, float]:
    """Per-link objective term alpha/beta^2 - alpha/(beta (beta + t x)), the paper's form."""
    return {
        link: alpha[link] / beta[link] ** 2
        - alpha[link] / (beta[link] * (beta[link] + time[link] * x))
        for link, x in visits.items()
    }


def _brute_gain(net: Network, alpha: Any, beta: Any, visits: Any, route: Any) -> float:
    counts = Counter(int(link) for link in route)
    before = _objective(alpha, beta, net.link_time, {k: float(visits[k]) for k in counts})
    after = _objective(alpha, beta, net.link_time, {k: visits[k] + c for k, c in counts.items()})
    return sum(after[k] - before[k] for k in counts)


def _brute_plan(
    net: Network, alpha: Any, beta: Any, starts: list[int], visits: Any
) -> list[tuple[list[float], int]]:
    """Per vehicle, the brute-force gains of its candidates and its best local route index."""
    x = np.array(visits, dtype=float)
    out = []
    for node in starts:
        lo, hi = int(net.route_offsets[node]), int(net.route_offsets[node + 1])
        gains = [_brute_gain(net, alpha, beta, x, net.routes[r]) for r in range(lo, hi)]
        best = max(gains)
        pick = next(i for i, g in enumerate(gains) if g >= best * (1 - 1e-9))
        out.append((gains, pick))
        for link in net.routes[lo + pick]:
            x[link] += 1
    return out


@st.composite
def problems(draw: st.DrawFn) -> tuple[Network, Any, Any, list[int], Any]:
    seed = draw(st.integers(0, 2**32 - 1))
    n = draw(st.integers(2, 25))
    net = random_city_network(
        n,
        rng=np.random.default_rng(seed),
        route_links=draw(st.integers(1, 5)),
        max_routes_per_node=draw(st.integers(1, 40)),
    )
    positive = st.floats(0.05, 200.0, allow_nan=False)
    size = net.n_links
    alpha = np.array(draw(st.lists(positive, min_size=size, max_size=size)))
    beta = np.array(draw(st.lists(positive, min_size=size, max_size=size)))
    starts = draw(st.lists(st.integers(0, n - 1), max_size=6))
    visits = np.array(draw(st.lists(st.integers(0, 3), min_size=size, max_size=size)))
    return net, alpha, beta, starts, visits


@given(problems())
@settings(max_examples=80, deadline=None)
def test_choice_is_brute_force_best(problem: tuple[Network, Any, Any, list[int], Any]) -> None:
    net, alpha, beta, starts, visits = problem
    chosen = plan_exploration(net, alpha, beta, starts, visits=visits)
    assert len(chosen) == len(starts)
    x = visits.astype(float)
    for node, pick in zip(starts, chosen, strict=True):
        lo, hi = int(net.route_offsets[node]), int(net.route_offsets[node + 1])
        assert lo <= pick < hi
        assert net.link_origin[net.routes[pick][0]] == node
        gains = [_brute_gain(net, alpha, beta, x, net.routes[r]) for r in range(lo, hi)]
        best = max(gains)
        assert gains[pick - lo] >= best * (1 - 1e-9)
        # Every lower-index candidate is clearly worse (else it would win the tie).
        assert all(g < best * (1 - 1e-13) for g in gains[: pick - lo])
        np.testing.assert_allclose(
            route_gains(net, alpha, beta, net.routes[lo:hi], visits=x), gains, rtol=1e-9
        )
        for link in net.routes[pick]:
            x[link] += 1


def _square() -> tuple[Network, np.ndarray, np.ndarray]:
    # 2x2 grid, 2-link routes.  From r0c0 the candidates are [0, 6] (via r0c1) and [4, 2]
    # (via r1c0); links 0 and 6 are the most uncertain, 4 and 2 a little less.
    net = grid_network(2, 2, route_links=2)
    alpha = np.ones(net.n_links)
    beta = np.array([1.0, 5.0, 1.5, 5.0, 1.5, 5.0, 1.0, 5.0])
    return net, alpha, beta


def test_second_vehicle_avoids_covered_links() -> None:
    net, alpha, beta = _square()
    lo = int(net.route_offsets[0])
    assert net.routes[lo : lo + 2].tolist() == [[0, 6], [4, 2]]
    first, second = plan_exploration(net, alpha, beta, [0, 0])
    assert first == lo
    assert second == lo + 1
    # On its own, the second vehicle would have taken the first vehicle's route.
    assert plan_exploration(net, alpha, beta, [0]) == [lo]
    gains = route_gains(net, alpha, beta, net.routes[lo : lo + 2])
    assert gains[0] > gains[1]
    after = route_gains(net, alpha, beta, net.routes[lo : lo + 2], visits=[1, 0, 0, 0, 0, 0, 1, 0])
    assert after[1] > after[0]


def test_committed_visits_steer_the_choice() -> None:
    net, alpha, beta = _square()
    lo = int(net.route_offsets[0])
    busy = np.zeros(net.n_links)
    busy[[0, 6]] = 1
    assert plan_exploration(net, alpha, beta, [0], visits=busy) == [lo + 1]
    # The caller's array is not modified.
    assert busy.tolist() == [1, 0, 0, 0, 0, 0, 1, 0]


def test_a_repeated_link_counts_twice() -> None:
    net = grid_network(1, 2, route_links=3, speeds=Speeds(street=10.0))
    # Links take 10 s; the only route from r0c0 is [0, 1, 0].
    assert net.routes.tolist() == [[0, 1, 0], [1, 0, 1]]
    alpha, beta = np.array([2.0, 3.0]), np.array([4.0, 5.0])
    gain = route_gains(net, alpha, beta, net.routes[:1])[0]
    expected = 2 / 16 - 2 / (4 * (4 + 20)) + 3 / 25 - 3 / (5 * (5 + 10))
    assert math.isclose(gain, expected, rel_tol=1e-12)


def test_ties_go_to_the_lowest_route_index() -> None:
    net = grid_network(3, 3, route_links=2)
    ones = np.ones(net.n_links)
    center = net.node_index("r1c1")
    lo, hi = int(net.route_offsets[center]), int(net.route_offsets[center + 1])
    assert hi - lo == 8
    first, second = plan_exploration(net, ones, ones, [center, center])
    assert first == lo
    used = set(net.routes[first].tolist())
    disjoint = [r for r in range(lo, hi) if not used & set(net.routes[r].tolist())]
    assert second == disjoint[0]
    assert plan_exploration(net, ones, ones, [center, center]) == [first, second]


def test_ties_survive_rounding_in_summation_order() -> None:
    # A two-way triangle: from 'a' the 3-link candidates are [ab, bc, ca] = [0, 2, 4] and
    # [ac, cb, ba] = [5, 3, 1].
    data = {
        "nodes": [{"id": k, "x": 0.0, "y": 0.0} for k in "abc"],
        "links": [
            {"origin": o, "destination": d, "length": 100.0, "kind": "street"}
            for o, d in [("a", "b"), ("b", "a"), ("b", "c"), ("c", "b"), ("c", "a"), ("a", "c")]
        ],
    }
    net = Network.from_dict(data, route_links=3)
    lo, hi = int(net.route_offsets[0]), int(net.route_offsets[1])
    assert net.routes[lo:hi].tolist() == [[0, 2, 4], [5, 3, 1]]
    # Both routes see the posteriors {0.81, 2.18, 2.12}, so they are equally good, but summed
    # in link order the second comes out one rounding step larger.
    beta = np.empty(net.n_links)
    beta[[0, 2, 4]] = [0.81, 2.18, 2.12]
    beta[[1, 3, 5]] = [2.18, 2.12, 0.81]
    alpha = np.ones(net.n_links)
    gains = route_gains(net, alpha, beta, net.routes[lo:hi])
    assert gains[1] > gains[0]
    assert math.isclose(gains[0], gains[1], rel_tol=1e-15)
    assert plan_exploration(net, alpha, beta, [0]) == [lo]


def test_no_vehicles_no_routes() -> None:
    net, alpha, beta = _square()
    assert plan_exploration(net, alpha, beta, []) == []


def test_variance_reduction_values() -> None:
    alpha, beta, t = 3.0, 2.0, 5.0
    x = np.array([0.0, 1.0, 2.0, 10.0])
    expected = alpha / beta**2 - alpha / (beta * (beta + t * x))
    np.testing.assert_allclose(variance_reduction(alpha, beta, t, x), expected, rtol=1e-14)
    out = variance_reduction([1.0, 2.0], [1.0, 1.0], [1.0, 1.0], [[1.0], [3.0]])
    assert out.shape == (2, 2)
    assert out.tolist() == [[0.5, 1.0], [0.75, 1.5]]


@pytest.mark.parametrize(
    ("args", "name"),
    [
        ((0.0, 1.0, 1.0, 1.0), "alpha"),
        ((1.0, -1.0, 1.0, 1.0), "beta"),
        ((1.0, 1.0, math.nan, 1.0), "link_time"),
        ((1.0, 1.0, 1.0, -1.0), "visits"),
        (([1.0, 1.0], [1.0, 1.0, 1.0], 1.0, 1.0), "broadcast"),
    ],
)
def test_variance_reduction_validation(args: tuple[Any, ...], name: str) -> None:
    with pytest.raises(ValueError, match=name):
        variance_reduction(*args)


def _bad(n: int, index: int, value: float) -> np.ndarray:
    arr = np.ones(n)
    arr[index] = value
    return arr


@pytest.mark.parametrize(
    ("change", "name"),
    [
        ({"alpha": np.ones(7)}, "alpha"),
        ({"alpha": _bad(8, 3, math.nan)}, "alpha"),
        ({"alpha": _bad(8, 3, 0.0)}, r"alpha\[3\]"),
        ({"beta": _bad(8, 2, -1.0)}, r"beta\[2\]"),
        ({"beta": _bad(8, 2, math.inf)}, "beta"),
        ({"beta": np.ones((8, 1))}, "beta"),
        ({"start_nodes": [0, 4]}, r"start_nodes\[1\]"),
        ({"start_nodes": [-1]}, r"start_nodes\[0\]"),
        ({"start_nodes": [0.0]}, "start_nodes"),
        ({"start_nodes": [[0]]}, "start_nodes"),
        ({"visits": _bad(8, 5, -1.0)}, r"visits\[5\]"),
        ({"visits": _bad(8, 5, math.nan)}, "visits"),
        ({"visits": np.ones(9)}, "visits"),
    ],
)
def test_plan_exploration_validation(change: dict[str, Any], name: str) -> None:
    net = grid_network(2, 2, route_links=2)
    args: dict[str, Any] = {
        "alpha": np.ones(8),
        "beta": np.ones(8),
        "start_nodes": [0],
        "visits": None,
    } | change
    with pytest.raises(ValueError, match=name):
        plan_exploration(
            net, args["alpha"], args["beta"], args["start_nodes"], visits=args["visits"]
        )


def test_route_gains_validation() -> None:
    net = grid_network(2, 2, route_links=2)
    ones = np.ones(8)
    with pytest.raises(ValueError, match="routes"):
        route_gains(net, ones, ones, [[0, 8]])
    with pytest.raises(ValueError, match="routes"):
        route_gains(net, ones, ones, [0, 1])
