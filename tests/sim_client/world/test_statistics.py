"""The sensors are unbiased over many seeded runs.

The moving observer's mean link count is ``mu_l * t_l``; the customer fraction a node's pickups
and node observations give is the node's true fraction.
"""

from __future__ import annotations

import dataclasses
import math

import numpy as np
from scipy import stats

from app.engine import Network, Prior
from sim_client.world import PedestrianRoute, Scenario, World, paper_campus_scenario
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


def _ring(k: int, side_m: float) -> dict[str, list[dict[str, object]]]:
    """``k`` nodes on a circle, neighbours joined both ways by streets `side_m` long."""
    radius = side_m / (2 * math.sin(math.pi / k))
    nodes = [
        {
            "id": f"r{i}",
            "x": round(radius * math.cos(2 * math.pi * i / k), 3),
            "y": round(radius * math.sin(2 * math.pi * i / k), 3),
        }
        for i in range(k)
    ]
    links = [
        {"origin": f"r{a}", "destination": f"r{b}", "length": side_m, "kind": "street"}
        for i in range(k)
        for a, b in ((i, (i + 1) % k), ((i + 1) % k, i))
    ]
    return {"nodes": nodes, "links": links}


def _true_fraction(net: Network, routes: tuple[PedestrianRoute, ...], node: int) -> float:
    """Customers over all pedestrians arriving at `node` (starting there or passing through)."""
    customers = pedestrians = 0.0
    for r in routes:
        o = net.node_index(r.origin)
        path = walk_path(net, o, net.node_index(r.destination))
        if node in [int(net.link_origin[link]) for link in path]:
            pedestrians += r.gamma
            if o == node:
                customers += r.customer_fraction * r.gamma
            else:
                # Walked customers of this route would pass `node`: the truth would then
                # depend on the dispatcher.
                assert r.customer_fraction == 0.0
    return customers / pedestrians


def test_posterior_fraction_at_a_node_matches_its_true_fraction() -> None:
    # A six-node ring of 10-s streets.  r0 is the origin of a customer route (f = 0.5) and lies
    # on a non-customer route r1 -> r5, so its true fraction is 0.5 * 1 / (1 + 3) = 0.125;
    # another customer route (r2 -> r4) keeps vehicles busy elsewhere.  Vehicle 0 is sent to
    # wait at r0 every horizon, the other three patrol, passing r0 often: both node sensors
    # contribute (about 90 % and 10 % of the exposure).  The fraction posterior
    # Beta(a0 + pickups, b0 + non-customers observed) at r0, pooled over the runs, must cover
    # the truth.  With the old passing sensor (non-customers counted over the few seconds
    # within the pickup radius, customers over their 30-s wait) its mean was about 0.25.
    routes = (
        PedestrianRoute("r0", "r3", gamma=1 / 60, customer_fraction=0.5),
        PedestrianRoute("r1", "r5", gamma=3 / 60),
        PedestrianRoute("r2", "r4", gamma=1 / 60, customer_fraction=0.5),
    )
    scenario = Scenario(
        network_data=_ring(6, 110.0), routes=routes, n_vehicles=4, route_links=3, name="ring"
    )
    net = scenario.network()
    node = net.node_index("r0")
    truth = _true_fraction(net, routes, node)
    assert truth == 0.125

    customers = non_customers = 0
    passing_s = waiting_s = 0.0
    for run in range(20):
        world = World(scenario, rng=np.random.default_rng([run, 7]))
        transport = ScriptedTransport(world.network, waits={0: "r0"})
        world.run(transport)
        for _, batch in transport.batches:
            customers += sum(p["node"] == "r0" for p in batch["pickups"])
            for ob in batch["node_observations"]:
                if ob["node"] == "r0":
                    non_customers += ob["non_customers"]
                    if batch["link_counts"]:
                        passing_s += ob["window_s"]
                    else:
                        waiting_s += ob["window_s"]
    prior = Prior()
    a, b = prior.fraction_a + customers, prior.fraction_b + non_customers
    low, high = stats.beta.ppf([0.005, 0.995], a, b)
    mean = a / (a + b)
    assert low <= truth <= high, (mean, low, high, truth)
    # The interval is tight enough to tell (about +-0.013), and both sensors took part.
    assert customers > 400 and non_customers > 3000
    exposure = passing_s + waiting_s
    assert passing_s > 0.5 * exposure and waiting_s > 0.05 * exposure
