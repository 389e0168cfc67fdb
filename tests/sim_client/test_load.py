"""The load test against a real ``hailfleet serve`` process on loopback."""

from __future__ import annotations

from collections.abc import Iterator

import numpy as np
import pytest

from app.observations.schemas import BatchCreate
from app.scenarios import paper_campus_network_data
from sim_client import cli
from sim_client.load import _Shuttle, _World, check_loopback, run_load
from tests.conftest import ADMIN
from tests.e2e.server import Server, logged_batches

pytestmark = pytest.mark.timeout(120)


@pytest.fixture(scope="module")
def server(tmp_path_factory: pytest.TempPathFactory) -> Iterator[Server]:
    db = tmp_path_factory.mktemp("load") / "hailfleet.db"
    with Server(f"sqlite:///{db}", admin_token=ADMIN) as srv:
        yield srv


def test_twenty_vehicles_for_three_seconds(server: Server) -> None:
    before = len(logged_batches(server.database_url))
    summary = run_load(
        server.url,
        vehicles=20,
        duration_s=3.0,
        admin_token=ADMIN,
        rng=np.random.default_rng(4),
    )
    assert summary.errors == {}, summary.format()
    assert summary.stopped_by == "duration"
    assert summary.registered == 20
    ops = summary.operations
    assert ops["register"].count == 20
    assert ops["report"].count > 0
    assert ops["assignment"].count > 0
    assert summary.requests == sum(op.count for op in ops.values())
    assert summary.connections == 21
    assert 0 <= summary.in_flight <= 20
    assert summary.requests_per_s > 0
    assert 0 < ops["report"].p50_ms <= ops["report"].p99_ms
    # Every acknowledged report is in the service's event log once; at most one a vehicle was
    # in flight at the stop (committed perhaps, never acknowledged).
    logged = logged_batches(server.database_url)
    assert ops["report"].count <= len(logged) - before <= ops["report"].count + 20
    assert all(rows == 1 for rows, _body in logged.values())


def test_the_request_budget_stops_the_run(server: Server) -> None:
    summary = run_load(
        server.url,
        vehicles=4,
        duration_s=60.0,
        admin_token=ADMIN,
        rng=np.random.default_rng(5),
        rate_hz=20.0,
        fetch_rate_hz=20.0,
        max_requests=40,
        connections=2,
    )
    assert summary.stopped_by == "max_requests"
    assert summary.errors == {}
    assert summary.connections == 2
    # Each shuttle waits for its answer before its next request, so at most one request per
    # shuttle is unanswered at the stop (issued ones may still wait for one of the 2 connections).
    assert summary.in_flight <= 4
    assert summary.requests + summary.in_flight == 40


def test_the_command_prints_the_figures(
    server: Server, capsys: pytest.CaptureFixture[str], monkeypatch: pytest.MonkeyPatch
) -> None:
    monkeypatch.setenv("HAILFLEET_ADMIN_TOKEN", ADMIN)
    argv = ["load", "--url", server.url, "--vehicles", "3", "--duration", "20"]
    assert cli.main([*argv, "--rate", "10", "--max-requests", "25"]) == 0
    out = capsys.readouterr().out
    assert "3/3 vehicles registered" in out
    assert "stopped by max_requests" in out
    for op in ("register", "report", "p50 ms", "p99 ms"):
        assert op in out


def test_errors_are_counted_by_status(server: Server) -> None:
    summary = run_load(
        server.url,
        vehicles=2,
        duration_s=10.0,
        admin_token="not-the-admin-token",
        rng=np.random.default_rng(6),
    )
    assert summary.errors == {"401": 1}  # reading the network, before any registration
    assert summary.registered == 0
    assert summary.stopped_by == "error"


@pytest.mark.parametrize(
    "url",
    ["http://10.0.0.1:8000", "http://example.com", "http://localhost.example.com", "ftp://::1"],
)
def test_non_loopback_urls_are_refused(url: str, capsys: pytest.CaptureFixture[str]) -> None:
    assert cli.main(["load", "--url", url, "--admin-token", "t", "--duration", "1"]) == 2
    assert "url:" in capsys.readouterr().err


@pytest.mark.parametrize(
    "url", ["http://127.0.0.1:8000/", "http://127.3.4.5", "http://localhost:1", "http://[::1]:8080"]
)
def test_loopback_urls_are_accepted(url: str) -> None:
    assert check_loopback(url) == url.rstrip("/")


def test_a_missing_admin_token_is_refused(
    capsys: pytest.CaptureFixture[str], monkeypatch: pytest.MonkeyPatch
) -> None:
    monkeypatch.delenv("HAILFLEET_ADMIN_TOKEN", raising=False)
    assert cli.main(["load", "--url", "http://127.0.0.1:1"]) == 2
    assert "admin-token" in capsys.readouterr().err


@pytest.mark.parametrize(
    ("name", "value"),
    [
        ("vehicles", 0),
        ("duration_s", -1.0),
        ("rate_hz", float("nan")),
        ("max_requests", 1.5),
        ("connections", 0),
    ],
)
def test_arguments_are_validated(name: str, value: object) -> None:
    kwargs: dict[str, object] = {
        "vehicles": 1,
        "duration_s": 1.0,
        "admin_token": "t",
        "rng": np.random.default_rng(0),
        name: value,
    }
    with pytest.raises(ValueError, match=name):
        run_load("http://127.0.0.1:1", **kwargs)  # type: ignore[arg-type]


def test_the_shuttles_drive_the_served_network() -> None:
    """Offline: batches a server accepts, links that continue where the shuttle is."""
    world = _World.from_network(paper_campus_network_data(), np.random.default_rng(1))
    net = world.network
    shuttle = _Shuttle(world, np.random.default_rng(2), node=0, clock=0.0)
    kinds: set[str] = set()
    for seq in range(1, 301):
        before, clock = shuttle.node, shuttle.clock
        body = shuttle.next_batch()
        BatchCreate.model_validate(body)
        assert body["seq"] == seq
        (count,) = body["link_counts"]
        link = net.link_index(count["link"])
        assert int(net.link_origin[link]) == before
        assert count["window_s"] == round(float(net.link_time[link]), 3)
        assert count["time"] == round(clock + float(net.link_time[link]), 3)
        assert body["status"]["node"] == net.node_ids[shuttle.node]
        assert body["event_time"] == body["status"]["time"] == shuttle.clock
        kinds.update(k for k in ("node_observations", "pickups", "dropoffs") if body[k])
    assert kinds == {"node_observations", "pickups", "dropoffs"}
    # An order's route is followed only if it starts where the shuttle is.
    here = net.out_links(shuttle.node)[0]
    elsewhere = next(i for i in range(net.n_links) if net.link_origin[i] != shuttle.node)
    shuttle.follow({"kind": "route", "route": [net.link_ids[elsewhere]]})
    assert shuttle.planned == []
    shuttle.follow({"kind": "route", "route": [net.link_ids[here], "not-a-link"]})
    assert shuttle.planned == [here]
    assert shuttle.next_batch()["link_counts"][0]["link"] == net.link_ids[here]
