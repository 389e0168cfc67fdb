"""The moving observer is unbiased: mean link count = mu_l * t_l over many seeded runs."""

from __future__ import annotations

import dataclasses
import math

import numpy as np

from sim_client.world import World, paper_campus_scenario
from sim_client.world._pedestrians import walk_path
from tests.sim_client.world.fakes import ScriptedTransport

RUNS = 100


def test_mean_link_count_matches_mu_times_window() -> None:
    base = paper_campus_scenario(seed=11)
    # Customers that ride never walk, which thins their routes; without them every link's
    # entries are exactly a Poisson process of rate mu_l.
    # Busier routes (6 ped/min) than the paper's give the test power; the sensor is the same.
    routes = tuple(dataclasses.replace(r, gamma=0.1, customer_fraction=0.0) for r in base.routes)
    scenario = dataclasses.replace(base, routes=routes, duration_s=300.0)
    net = scenario.network()
    mu = np.zeros(net.n_links)
    for r in routes:
        for link in walk_path(net, net.node_index(r.origin), net.node_index(r.destination)):
            mu[link] += r.gamma

    # Per run and link: sum over traversals of (count - mu_l t_l).  Runs are independent, so
    # the run-to-run spread gives the standard error even though traversals of one run share
    # pedestrians.
    residual = np.zeros((RUNS, net.n_links))
    expected = np.zeros(net.n_links)
    standardised: list[float] = []
    for run in range(RUNS):
        world = World(scenario, rng=np.random.default_rng([run, 99]))
        transport = ScriptedTransport(world.network)
        world.run(transport)
        for _, batch in transport.batches:
            for lc in batch["link_counts"]:
                link = net.link_index(lc["link"])
                residual[run, link] += lc["pedestrians"] - mu[link] * lc["window_s"]
                expected[link] += mu[link] * lc["window_s"]
                if mu[link] * lc["window_s"] > 0.5:
                    m = mu[link] * lc["window_s"]
                    standardised.append((lc["pedestrians"] - m) / math.sqrt(m))

    total = residual.sum(axis=1)
    z_total = total.mean() / (total.std(ddof=1) / math.sqrt(RUNS))
    assert abs(z_total) < 4.0, z_total
    assert expected.sum() / RUNS > 50  # pedestrians counted per run, on average

    # A single count is Poisson: standardised, its variance is 1.
    assert len(standardised) > 300
    assert 0.8 < float(np.var(standardised)) < 1.25

    busy = np.nonzero(expected > 100)[0]
    assert busy.size >= 10
    z = residual[:, busy].mean(axis=0) / (residual[:, busy].std(axis=0, ddof=1) / math.sqrt(RUNS))
    assert np.all(np.abs(z) < 4.5), dict(zip(busy.tolist(), z.round(2).tolist(), strict=True))

    quiet = mu == 0
    assert np.all(residual[:, quiet] == 0)  # nobody walks a link no route uses
