"""``hailfleet-sim run`` and ``demo``: an episode in process, and the demo against a server."""

from __future__ import annotations

import socket
from pathlib import Path

import numpy as np
import pytest

from app.engine import PLANNERS
from sim_client import cli
from sim_client.demo import demo
from sim_client.run import run_episode
from sim_client.scenarios import SCENARIOS, scenario
from sim_client.transports.inprocess import InProcessTransport
from sim_client.world import World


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
