"""``hailfleet-sim run`` and ``demo``: an episode in process, and the demo against a server."""

from __future__ import annotations

import re
import socket
from collections.abc import Iterator
from pathlib import Path
from typing import Any

import httpx
import numpy as np
import pytest

from app.engine import PLANNERS
from sim_client import cli
from sim_client.demo import demo
from sim_client.run import run_episode
from sim_client.scenarios import SCENARIOS, scenario
from sim_client.transports.inprocess import InProcessTransport
from sim_client.world import World
from tests.conftest import ADMIN, VIEWER
from tests.e2e.server import Server


@pytest.mark.parametrize("planner", ["cc", "ev", *PLANNERS])
def test_an_episode_in_process_closes_its_books(planner: str) -> None:
    result = run_episode(planner=planner, until=900.0, seed=3)
    assert result.customers == result.served + result.walked
    assert result.customers > 0
    assert len(result.horizon_costs) == 3
    assert result.reports > 0


@pytest.mark.parametrize("planner", ["cc", "sensing", "pooled_served", "thompson"])
def test_the_same_seed_gives_the_same_episode(planner: str) -> None:
    # Vehicle ids decide the order of assignment: they must not be random in process.
    a = run_episode(planner=planner, until=1800.0, seed=5).to_dict()
    b = run_episode(planner=planner, until=1800.0, seed=5).to_dict()
    c = run_episode(planner=planner, until=1800.0, seed=6).to_dict()
    assert a == b
    assert a != c


def test_thompson_draws_come_from_the_planner_seed_alone() -> None:
    sc = scenario("paper-campus")

    def trace(planner_seed: int) -> list[object]:
        world = World(sc, rng=np.random.default_rng(4))
        transport = InProcessTransport(
            sc.network_data,
            planner="thompson",
            settings={"planner_seed": planner_seed, "prior_link_alpha": 0.02},
        )
        world.run(transport, until=1200.0)
        return world.trace

    first = trace(1)
    assert trace(1) == first
    assert trace(2) != first


def test_bad_arguments_are_named() -> None:
    with pytest.raises(ValueError, match="planner"):
        run_episode(planner="greedy")
    with pytest.raises(ValueError, match="scenario"):
        scenario("atlantis")
    with pytest.raises(ValueError, match="admin_token"):
        run_episode(url="http://127.0.0.1:9")


def test_every_scenario_plays() -> None:
    for name in SCENARIOS:
        result = run_episode(scenario=name, planner="ev", until=300.0)
        assert result.customers == result.served + result.walked


def test_cli_run_prints_the_summary(capsys: pytest.CaptureFixture[str]) -> None:
    assert cli.main(["run", "--planner", "sensing", "--until", "300"]) == 0
    out = capsys.readouterr().out
    assert '"customers"' in out and '"served_fraction"' in out


def _free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return int(s.getsockname()[1])


@pytest.mark.timeout(120)
def test_demo_runs_the_service_and_the_fleet(
    tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    port = _free_port()
    assert demo(port=port, speed=2000.0, directory=tmp_path / "demo", stay=False) == 0
    out = capsys.readouterr().out
    assert f"http://127.0.0.1:{port}/dashboard" in out
    assert "customers served" in out
    assert (tmp_path / "demo" / "demo.db").exists()


def test_options_reach_the_dispatcher_and_the_stationary_counter() -> None:
    from sim_client.options import DispatchOptions

    explore = run_episode(planner="ev", until=600.0, seed=2)
    flat = run_episode(
        planner="ev", until=600.0, seed=2, options=DispatchOptions(prior_link_alpha=1.0)
    )
    # The dispatcher: under the exploring rule nobody waits in horizon 0, under the flat
    # prior the whole fleet does.
    assert sum(explore.plans[0].values()) == 0
    assert sum(flat.plans[0].values()) == 5
    # The stationary counter starts from the same prior: its first sample differs.
    assert explore.stationary_mse[0] != flat.stationary_mse[0]


def test_the_cli_reads_the_shared_options(monkeypatch: pytest.MonkeyPatch) -> None:
    from sim_client import run as run_module
    from sim_client.options import DispatchOptions

    seen: dict[str, object] = {}

    def fake(**kwargs: object) -> object:
        seen.update(kwargs)
        return run_episode(planner="sensing", until=60.0)

    monkeypatch.setattr(run_module, "run_episode", fake)
    argv = ["run", "--planner", "cc", "--eta", "0.7", "--prior-link-alpha", "0.5"]
    argv += ["--prior-link-beta", "30", "--waiting-link-counts", "--customer-fraction", "1.0"]
    assert cli.main(argv) == 0
    assert seen["options"] == DispatchOptions(
        eta=0.7, prior_link_alpha=0.5, prior_link_beta=30.0, waiting_link_counts=True
    )
    assert seen["customer_fraction"] == 1.0


@pytest.mark.parametrize(
    ("kwargs", "name"),
    [
        ({"eta": 1.0}, "eta"),
        ({"prior_link_alpha": 0.0}, "prior_link_alpha"),
        ({"prior_fraction_b": float("nan")}, "prior_fraction_b"),
        ({"waiting_link_counts": 1}, "waiting_link_counts"),
    ],
)
def test_bad_options_are_named(kwargs: dict[str, object], name: str) -> None:
    from sim_client.options import DispatchOptions

    with pytest.raises(ValueError, match=name):
        DispatchOptions(**kwargs)  # type: ignore[arg-type]


def test_the_environment_of_a_service_child_carries_the_options() -> None:
    from sim_client.options import DispatchOptions

    env = DispatchOptions(eta=0.8).environment()
    assert env["HAILFLEET_ETA"] == "0.8" and "HAILFLEET_PRIOR_LINK_ALPHA" not in env
    given = DispatchOptions(prior_link_alpha=2.0).environment()
    assert given["HAILFLEET_PRIOR_LINK_ALPHA"] == "2.0"


# -- against a real service: everything is checked before the first write ----------------------


def _state(srv: Server) -> tuple[object, ...]:
    """What a refused run must leave as it was: the network (id and body) and the fleet."""
    with httpx.Client(base_url=srv.url, headers=srv.admin, timeout=10.0, trust_env=False) as c:
        c.get("/v1/plan").raise_for_status()  # any catching up a read does, done first
        network = c.get("/v1/network").json()
        vehicles = c.get("/v1/vehicles").json()
    return network["id"], network, vehicles


def _advance_clock(srv: Server, event_time: float) -> None:
    """Two vehicles that report at `event_time`: the service's clock is then there."""
    with httpx.Client(base_url=srv.url, timeout=10.0, trust_env=False) as c:
        nodes = c.get("/v1/network", headers=srv.admin).json()["nodes"]
        for i in range(2):
            r = c.post("/v1/vehicles", json={"name": f"earlier-{i}"}, headers=srv.admin)
            r.raise_for_status()
            vid, token = r.json()["id"], r.json()["token"]
            status = {"node": nodes[i]["id"], "state": "free", "time": event_time}
            r = c.post(
                f"/v1/vehicles/{vid}/observations",
                json={"seq": 1, "event_time": event_time, "status": status},
                headers={"Authorization": f"Bearer {token}"},
            )
            r.raise_for_status()
        assert c.get("/v1/plan", headers=srv.admin).json()["horizon_start"] == 300.0


@pytest.fixture
def busy_server(tmp_path: Path) -> Iterator[Server]:
    """A service (with a viewer token) whose clock is already past the first horizon."""
    env = {"HAILFLEET_VIEWER_TOKEN": VIEWER}
    with Server(f"sqlite:///{tmp_path / 'busy.db'}", ADMIN, env=env, log_dir=tmp_path) as srv:
        _advance_clock(srv, 400.0)
        yield srv


@pytest.mark.timeout(120)
def test_a_refused_run_changes_nothing_on_the_service(busy_server: Server, tmp_path: Path) -> None:
    before = _state(busy_server)
    assert before[0] == 1 and len(before[2]) == 2  # type: ignore[arg-type]
    city = tmp_path / "city.json"
    assert cli.main(["network", "generate", "--nodes", "30", "-o", str(city)]) == 0
    refusals = [
        ({}, "already in horizon 1 (event time 300 s or later)"),
        ({"network": city}, "already in horizon 1 (event time 300 s or later)"),
        ({"vehicles": 3, "duration_s": 900.0}, "already in horizon 1 (event time 300 s or later)"),
        ({"load": False}, "already in horizon 1 (event time 300 s or later)"),
        ({"planner": "ev"}, "plans with 'pooled_served', not 'expected_value'"),
        ({"admin_token": "wrong"}, "refused the token (HTTP 401"),
    ]
    for kwargs, message in refusals:
        args: dict[str, Any] = {"url": busy_server.url, "admin_token": ADMIN, **kwargs}
        with pytest.raises(ValueError, match=re.escape(message)):
            run_episode(**args)
        assert _state(busy_server) == before, kwargs


@pytest.mark.timeout(120)
def test_the_cli_refuses_a_busy_service_in_one_line_before_writing(
    busy_server: Server, capsys: pytest.CaptureFixture[str]
) -> None:
    before = _state(busy_server)
    argv = ["run", "--url", busy_server.url, "--admin-token", ADMIN]
    assert cli.main(argv) == 2
    err = capsys.readouterr().err
    assert err.count("\n") == 1 and "give it a fresh database" in err
    assert _state(busy_server) == before


@pytest.mark.timeout(120)
def test_a_token_that_is_not_the_admins_is_refused_before_anything_changes(
    tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    env = {"HAILFLEET_VIEWER_TOKEN": VIEWER}
    with Server(f"sqlite:///{tmp_path / 'fresh.db'}", ADMIN, env=env, log_dir=tmp_path) as srv:
        before = _state(srv)
        for extra in ([], ["--keep-network"]):
            argv = ["run", "--url", srv.url, "--admin-token", VIEWER, "--until", "60", *extra]
            assert cli.main(argv) == 2
            err = capsys.readouterr().err
            assert err.count("\n") == 1 and "admin-token:" in err and "HTTP 403" in err
            assert _state(srv) == before
        # The admin's token plays, on a network file, with its fleet size.
        city = tmp_path / "city.json"
        assert cli.main(["network", "generate", "--nodes", "30", "-o", str(city)]) == 0
        result = run_episode(url=srv.url, admin_token=ADMIN, network=city, vehicles=3, until=60.0)
        assert result.customers == result.served + result.walked
        after = _state(srv)
        assert after[0] == 2 and after[1]["name"] == "city"  # type: ignore[index]
        assert len(after[2]) == 3  # type: ignore[arg-type]
