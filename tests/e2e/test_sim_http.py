"""The simulated fleet against a real ``hailfleet serve`` process: 10 simulated minutes over HTTP.

The server runs on a fresh SQLite database with the paper-campus scenario's network loaded
(``PUT /v1/network``), its horizon and planner matching the scenario (chance-constrained,
eta 0.9).  Five shuttles play 600 simulated seconds through
:class:`~sim_client.transports.http.HttpTransport` (REST and assignment WebSockets), as fast as
the server answers.  Afterwards the books close, the server knows the five placed vehicles and
the observations they reported, two horizons were planned, and replaying the event log
(``hailfleet db rebuild --check``) reproduces the stored statistics exactly.
"""

from __future__ import annotations

import os
import re
import subprocess
import sys
from pathlib import Path

import httpx
import numpy as np
import pytest

from sim_client.transports.http import HttpTransport
from sim_client.world import World, paper_campus_scenario
from tests.conftest import ADMIN
from tests.e2e.server import Server

SIMULATED_S = 600.0
SEED = 20170529
TIMEOUT = httpx.Timeout(10.0, connect=2.0)


def _metric(text: str, name: str) -> float:
    match = re.search(rf"^{name} (\S+)$", text, re.M)
    assert match is not None, f"/metrics has no {name}"
    return float(match.group(1))


def _rebuild_check(database_url: str, horizon_s: float) -> subprocess.CompletedProcess[str]:
    script = Path(sys.executable).with_name("hailfleet")
    base = [str(script)] if script.exists() else [sys.executable, "-m", "app.cli"]
    env = {
        **os.environ,
        "HAILFLEET_DATABASE_URL": database_url,
        "HAILFLEET_ADMIN_TOKEN": ADMIN,
        "HAILFLEET_HORIZON_S": str(horizon_s),
    }
    return subprocess.run(
        [*base, "db", "rebuild", "--check"],
        env=env,
        capture_output=True,
        text=True,
        timeout=60,
        check=False,
    )


@pytest.mark.timeout(120)
def test_ten_simulated_minutes_over_http(sqlite_url: str, tmp_path: Path) -> None:
    scenario = paper_campus_scenario()
    assert scenario.n_vehicles == 5
    env = {
        "HAILFLEET_HORIZON_S": str(scenario.horizon_s),
        "HAILFLEET_ROUTE_LINKS": str(scenario.route_links),
        "HAILFLEET_PLANNER": "chance_constrained",
        "HAILFLEET_ETA": "0.9",
    }
    with (
        Server(sqlite_url, ADMIN, env=env, log_dir=tmp_path) as srv,
        httpx.Client(base_url=srv.url, timeout=TIMEOUT, trust_env=False) as http,
    ):
        body = {"name": "paper-campus", **scenario.network_data}
        r = http.put("/v1/network", json=body, headers=srv.admin)
        assert r.status_code == 200, r.text
        assert r.json()["n_nodes"] == 33 and r.json()["n_links"] == 106

        world = World(scenario, rng=np.random.default_rng(SEED))
        with HttpTransport(srv.url, admin_token=ADMIN) as transport:
            result = world.run(transport, until=SIMULATED_S)

        print(
            f"{result.customers} customers: {result.served} served, {result.walked} walked;"
            f" {result.reports} reports, {result.link_traversals} links driven,"
            f" {result.assignments_applied} orders applied; plans {list(result.plans)}"
        )
        # The books close: every customer of the ten minutes was served or walked.
        assert result.duration_s == SIMULATED_S
        assert result.customers > 0
        assert result.customers == result.served + result.walked
        assert 0.0 <= result.served_fraction <= 1.0

        # Two horizons (0 and 1) were planned, each placing vehicles on known nodes.
        plans = [entry for entry in world.trace if entry[1] == "plan"]
        assert [entry[3] for entry in plans] == [0, 1]
        assert len(result.plans) == 2 and len(result.horizon_costs) == 2
        node_ids = {str(node["id"]) for node in scenario.network_data["nodes"]}
        for plan in result.plans:
            assert set(plan) <= node_ids
            assert sum(plan.values()) <= scenario.n_vehicles

        # The server knows the five vehicles, each placed on a node of the network.
        fleet = http.get("/v1/vehicles", headers=srv.admin).json()
        assert len(fleet) == scenario.n_vehicles
        assert all(v["node"] in node_ids for v in fleet), fleet

        # It accepted the world's reports: observations counted, links observed.
        metrics = http.get("/metrics").text
        assert _metric(metrics, "hailfleet_observations_ingested_total") > 0
        assert _metric(metrics, "hailfleet_planning_seconds_count") >= 2
        links = http.get("/v1/posteriors/links", headers=srv.admin).json()
        observed = sum(link["observed_s"] for link in links)
        assert observed > 0
        assert result.link_traversals > 0 and result.reports > result.link_traversals

    # Replaying the event log reproduces every stored statistic.
    done = _rebuild_check(sqlite_url, scenario.horizon_s)
    assert done.returncode == 0, done.stdout + done.stderr
    match = re.search(r"replayed (\d+) batches; 0 statistics differ", done.stdout)
    assert match is not None, done.stdout
    assert int(match.group(1)) == result.reports
