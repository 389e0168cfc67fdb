"""Engine benchmarks: each figure is printed with the reference it is measured against.

Timings on shared machines are noisy, so every figure is a ratio to a reference measured in the
same run (best of several repeats for both).  Run with ``make bench`` or
``.venv/bin/python bench/engine.py``.
"""

from __future__ import annotations

import time
from collections.abc import Callable
from functools import partial

import numpy as np
from scipy import stats

from app.engine import (
    Beliefs,
    Prior,
    allocate,
    arrival_pmf,
    chance_cost_matrix,
    hail_model,
    plan_step,
    planning_prior,
    random_city_network,
)


def best_of(fn: Callable[[], object], repeats: int = 5) -> float:
    """Best wall time of `repeats` calls, in seconds."""
    times = []
    for _ in range(repeats):
        start = time.perf_counter()
        fn()
        times.append(time.perf_counter() - start)
    return min(times)


def sort_reference(rng: np.random.Generator) -> float:
    data = rng.random(1_000_000)
    return best_of(lambda: np.sort(data))


def bench_pmf(rng: np.random.Generator) -> None:
    n = 10_000
    counts = np.arange(51)
    # Mid-run posteriors (minutes): rates 0.005..50 ped/min observed for 1..100 min, customer
    # fractions from a handful of pickups among up to 200 pedestrians, a 5-minute horizon.
    alpha = rng.uniform(0.5, 50, n)
    beta = rng.uniform(1, 100, n)
    a = rng.uniform(1, 20, n)
    b = rng.uniform(1, 200, n)
    p = beta / (beta + 5.0)
    ref = best_of(lambda: stats.nbinom.pmf(counts[None, :], alpha[:, None], p[:, None]))
    ours = best_of(lambda: arrival_pmf(alpha, beta, a, b, 5.0, 50))
    print(
        f"arrival_pmf, 10,000 nodes x counts 0..50 (mid-run posteriors): {ours * 1e3:7.1f} ms; "
        f"scipy.stats.nbinom.pmf on the same grid {ref * 1e3:6.1f} ms; ratio {ours / ref:5.2f} "
        "(target <= 3)"
    )
    # Start-up posteriors: weak priors, horizon/beta up to 6000: the quadrature path.
    beta_w = 10 ** rng.uniform(-2, 0, n)
    alpha_w = np.maximum(beta_w * 10 ** rng.uniform(-1, 1, n), 0.05)
    a_w = rng.uniform(0.5, 2, n)
    b_w = rng.uniform(0.5, 2, n)
    p_w = beta_w / (beta_w + 5.0)
    ref_w = best_of(lambda: stats.nbinom.pmf(counts[None, :], alpha_w[:, None], p_w[:, None]), 3)
    ours_w = best_of(lambda: arrival_pmf(alpha_w, beta_w, a_w, b_w, 5.0, 50), 3)
    print(
        f"arrival_pmf, 10,000 nodes x counts 0..50 (weak priors): {ours_w * 1e3:7.1f} ms;"
        f" nbinom {ref_w * 1e3:6.1f} ms; ratio {ours_w / ref_w:5.2f} (no target; quadrature)"
    )


def realistic_costs(
    rng: np.random.Generator, n_nodes: int, n_vehicles: int, hot: int
) -> tuple[np.ndarray, np.ndarray]:
    """Chance-constrained costs of a network where `hot` nodes carry most of the demand."""
    mean = rng.gamma(0.3, 0.05, n_nodes)
    mean[rng.choice(n_nodes, hot, replace=False)] = rng.uniform(0.5, 3.0, hot)
    alpha = np.full(n_nodes, 20.0)
    beta = 20.0 / np.maximum(mean, 1e-6)
    k = max(n_vehicles, 40)
    pmf = arrival_pmf(alpha, beta, 5.0, 5.0, 2.0, k)
    cdf = np.minimum(np.cumsum(pmf, axis=1), 1.0)
    cdf[:, -1] = 1.0
    cc = np.asarray(chance_cost_matrix(cdf, 0.9), dtype=float)[:, : n_vehicles + 1]
    ev = (mean[:, None] - np.arange(n_vehicles + 1)[None, :]) ** 2
    return cc, ev


def bench_allocate(rng: np.random.Generator, ref: float) -> None:
    for n_nodes, n_vehicles, hot, target in ((33, 5, 3, 3), (2000, 200, 300, 60)):
        cc, ev = realistic_costs(rng, n_nodes, n_vehicles, hot)
        for name, cost in (("chance-constrained", cc), ("expected value", ev)):
            t = best_of(lambda cost=cost, nv=n_vehicles: allocate(cost, nv))
            print(
                f"allocate, {n_nodes} nodes x {n_vehicles} vehicles ({name}): {t * 1e3:8.2f} ms;"
                f" ratio to np.sort(1e6) {t / ref:6.2f} (target <= {target})"
            )


def bench_step(rng: np.random.Generator, ref: float) -> None:
    planners = ("chance_constrained", "expected_value", "served", "pooled_served", "thompson")
    for n_nodes, n_vehicles in ((33, 5), (2000, 200)):
        net = random_city_network(n_nodes, rng=rng)
        true_rate = rng.gamma(0.5, 1 / 60, net.n_links)
        driven = rng.integers(0, net.n_links, 20 * net.n_links)
        window = net.link_time[driven]
        counts = rng.poisson(true_rate[driven] * window)
        watched = rng.integers(0, net.n_nodes, 4 * net.n_nodes)
        seen = rng.poisson(60 * true_rate[watched])
        picked = rng.binomial(seen, 0.05)
        stats = {
            "pedestrians": np.bincount(driven, counts, net.n_links),
            "window_s": np.bincount(driven, window, net.n_links),
            "customers": np.bincount(watched, picked, net.n_nodes),
            "non_customers": np.bincount(watched, seen - picked, net.n_nodes),
        }
        nodes = rng.integers(0, net.n_nodes, n_vehicles)
        free = np.ones(n_vehicles, dtype=bool)
        slots = np.full(n_vehicles, -1)
        hail = hail_model(net)
        times = {}
        for planner in planners:
            prior = planning_prior(planner, Prior(), **stats)
            beliefs = Beliefs.initial(net.n_links, net.n_nodes, prior)
            beliefs = beliefs.observe_links(driven, counts, window)
            beliefs = beliefs.observe_nodes(watched, picked, seen - picked)
            step = partial(
                plan_step,
                net,
                beliefs,
                nodes,
                free,
                slots,
                planner=planner,
                eta=0.9,
                hail=hail,
            )
            times[planner] = best_of(lambda step=step: step(rng=np.random.default_rng(0)), 3)
        cc = times["chance_constrained"]
        print(
            f"planning step, {n_nodes} nodes / {net.n_links} links / {n_vehicles} vehicles "
            f"(posteriors -> forecast -> allocation -> assignment -> exploration):"
        )
        for planner, t in times.items():
            target = " (target <= 3)" if planner != "chance_constrained" and n_nodes > 100 else ""
            print(
                f"  {planner:20s} {t * 1e3:8.1f} ms; ratio to np.sort(1e6) {t / ref:6.1f}; "
                f"to the chance-constrained step {t / cc:5.2f}{target}"
            )


def main() -> None:
    rng = np.random.default_rng(20261214)
    ref = sort_reference(rng)
    print(f"reference: np.sort of 1e6 random floats {ref * 1e3:.2f} ms")
    bench_pmf(rng)
    bench_allocate(rng, ref)
    bench_step(rng, ref)


if __name__ == "__main__":
    main()
