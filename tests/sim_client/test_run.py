"""``hailfleet-sim run`` and ``demo``: an episode in process, and the demo against a server."""

from __future__ import annotations

import socket
from pathlib import Path

import pytest

from sim_client import cli
from sim_client.demo import demo
from sim_client.run import run_episode
from sim_client.scenarios import SCENARIOS, scenario


@pytest.mark.parametrize("planner", ["cc", "ev", "sensing", "oracle"])
def test_an_episode_in_process_closes_its_books(planner: str) -> None:
    result = run_episode(planner=planner, until=900.0, seed=3)
    assert result.customers == result.served + result.walked
    assert result.customers > 0
    assert len(result.horizon_costs) == 3
    assert result.reports > 0


@pytest.mark.parametrize("planner", ["cc", "sensing"])
def test_the_same_seed_gives_the_same_episode(planner: str) -> None:
    # Vehicle ids decide the order of assignment: they must not be random in process.
    a = run_episode(planner=planner, until=1800.0, seed=5).to_dict()
    b = run_episode(planner=planner, until=1800.0, seed=5).to_dict()
    c = run_episode(planner=planner, until=1800.0, seed=6).to_dict()
    assert a == b
    assert a != c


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
