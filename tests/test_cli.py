"""The ``hailfleet`` and ``hailfleet-sim`` command lines."""

from __future__ import annotations

import json
import socket
import sys
from pathlib import Path

import numpy as np
import pytest

from app import cli
from app.engine import arrival_pmf
from sim_client import cli as sim_cli


def test_forecast_prints_pmf_and_cdf(capsys: pytest.CaptureFixture[str]) -> None:
    argv = ["forecast", "--alpha", "2", "--beta", "600", "--a", "3", "--b", "40"]
    assert cli.main([*argv, "--horizon", "300", "--max-count", "4"]) == 0
    out = json.loads(capsys.readouterr().out)
    np.testing.assert_allclose(out["pmf"], arrival_pmf(2.0, 600.0, 3.0, 40.0, 300.0, 4))
    np.testing.assert_allclose(out["cdf"], np.cumsum(out["pmf"]))


def test_forecast_rejects_bad_input(capsys: pytest.CaptureFixture[str]) -> None:
    argv = ["forecast", "--alpha", "-2", "--beta", "600", "--a", "3", "--b", "40"]
    assert cli.main([*argv, "--horizon", "300"]) == 2
    assert "alpha" in capsys.readouterr().err


def test_demo_orders_every_vehicle(capsys: pytest.CaptureFixture[str]) -> None:
    assert cli.main(["plan-once", "--vehicles", "4"]) == 0
    out = capsys.readouterr().out
    assert out.count("vehicle ") == 4
    assert "planner: chance_constrained" in out


def test_generated_network_passes_the_check(
    tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    path = tmp_path / "net.json"
    assert sim_cli.main(["network", "generate", "--nodes", "40", "-o", str(path)]) == 0
    assert len(json.loads(path.read_text())["nodes"]) == 40
    assert cli.main(["network", "check", str(path)]) == 0
    assert "40 nodes" in capsys.readouterr().out


def test_network_check_names_the_bad_item(
    tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    path = tmp_path / "bad.json"
    nodes = [{"id": "a", "x": 0, "y": 0}, {"id": "b", "x": 1, "y": 0}]
    links = [{"origin": "a", "destination": "zz", "length": 5, "kind": "street"}]
    path.write_text(json.dumps({"nodes": nodes, "links": links}))
    assert cli.main(["network", "check", str(path)]) == 2
    assert "zz" in capsys.readouterr().err


# -- serve: refused before anything is touched ------------------------------------------------


def _serve_env(monkeypatch: pytest.MonkeyPatch, url: str, admin: str | None) -> None:
    monkeypatch.setenv("HAILFLEET_DATABASE_URL", url)
    if admin is None:
        monkeypatch.delenv("HAILFLEET_ADMIN_TOKEN", raising=False)
    else:
        monkeypatch.setenv("HAILFLEET_ADMIN_TOKEN", admin)


def test_several_workers_on_sqlite_are_refused(
    tmp_path: Path, monkeypatch: pytest.MonkeyPatch, capsys: pytest.CaptureFixture[str]
) -> None:
    db = tmp_path / "hailfleet.db"
    _serve_env(monkeypatch, f"sqlite:///{db}", "shared")
    assert cli.main(["serve", "--workers", "2", "--port", "1"]) == 2
    err = capsys.readouterr().err
    assert err.count("\n") == 1 and "SQLite has one writer" in err
    assert not db.exists()


def test_several_workers_need_a_shared_admin_token(
    monkeypatch: pytest.MonkeyPatch, capsys: pytest.CaptureFixture[str]
) -> None:
    _serve_env(monkeypatch, "postgresql+psycopg://nobody@127.0.0.1:1/none", None)
    assert cli.main(["serve", "--workers", "2", "--port", "1"]) == 2
    err = capsys.readouterr().err
    assert err.count("\n") == 1 and "HAILFLEET_ADMIN_TOKEN" in err


@pytest.mark.parametrize("workers", ["1", "2"])
@pytest.mark.parametrize("token", ["", "  "])
def test_an_empty_admin_token_is_refused_in_one_line(
    workers: str,
    token: str,
    tmp_path: Path,
    monkeypatch: pytest.MonkeyPatch,
    capsys: pytest.CaptureFixture[str],
) -> None:
    db = tmp_path / "hailfleet.db"
    _serve_env(monkeypatch, f"sqlite:///{db}", token)
    assert cli.main(["serve", "--workers", workers, "--port", "1"]) == 2
    err = capsys.readouterr().err
    assert err.count("\n") == 1 and "admin_token is empty" in err and "HAILFLEET_ADMIN_TOKEN" in err
    assert not db.exists()


def test_each_bad_setting_is_one_line_naming_its_variable(
    tmp_path: Path, monkeypatch: pytest.MonkeyPatch, capsys: pytest.CaptureFixture[str]
) -> None:
    _serve_env(monkeypatch, f"sqlite:///{tmp_path / 'hailfleet.db'}", "shared")
    monkeypatch.setenv("HAILFLEET_HORIZON_S", "-3")
    monkeypatch.setenv("HAILFLEET_PLANNER", "best")
    assert cli.main(["db", "rebuild", "--check"]) == 2
    lines = capsys.readouterr().err.splitlines()
    assert len(lines) == 2
    assert any(line.startswith("hailfleet: error: HAILFLEET_PLANNER: ") for line in lines)
    assert any("HAILFLEET_HORIZON_S: Input should be greater than 0" in line for line in lines)


def test_a_taken_port_is_refused_before_the_database_is_made(
    tmp_path: Path, monkeypatch: pytest.MonkeyPatch, capsys: pytest.CaptureFixture[str]
) -> None:
    db = tmp_path / "hailfleet.db"
    _serve_env(monkeypatch, f"sqlite:///{db}", None)
    with socket.socket() as taken:
        taken.bind(("127.0.0.1", 0))
        taken.listen()
        port = taken.getsockname()[1]
        assert cli.main(["serve", "--port", str(port)]) == 2
    err = capsys.readouterr().err
    assert err.count("\n") == 1 and f"127.0.0.1:{port} is taken" in err
    assert not db.exists()


def test_a_malformed_network_file_is_named(
    tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    bad = tmp_path / "net.json"
    bad.write_text("{nodes: [")
    assert cli.main(["network", "check", str(bad)]) == 2
    err = capsys.readouterr().err
    assert err.count("\n") == 1 and f"{bad}: not JSON" in err


def test_the_version_is_printed(capsys: pytest.CaptureFixture[str]) -> None:
    with pytest.raises(SystemExit) as done:
        cli.main(["--version"])
    assert done.value.code == 0
    assert capsys.readouterr().out.startswith("hailfleet 0.")


def test_openapi_outside_the_repository_says_what_to_do(
    tmp_path: Path, monkeypatch: pytest.MonkeyPatch, capsys: pytest.CaptureFixture[str]
) -> None:
    monkeypatch.chdir(tmp_path)
    assert cli.main(["openapi"]) == 2
    err = capsys.readouterr().err
    assert err.count("\n") == 1 and "-o FILE" in err


def test_the_demo_refuses_a_taken_port_before_it_starts_anything(
    tmp_path: Path, monkeypatch: pytest.MonkeyPatch, capsys: pytest.CaptureFixture[str]
) -> None:
    monkeypatch.chdir(tmp_path)
    with socket.socket() as taken:
        taken.bind(("127.0.0.1", 0))
        taken.listen()
        port = taken.getsockname()[1]
        assert sim_cli.main(["demo", "--port", str(port), "--once"]) == 2
    err = capsys.readouterr().err
    assert err.count("\n") == 1 and f"127.0.0.1:{port} is taken" in err
    assert not (tmp_path / ".demo").exists()


def test_a_long_replay_shows_progress_on_a_terminal_only(monkeypatch: pytest.MonkeyPatch) -> None:
    with cli._replay_progress(50_000, quiet=False) as advance:
        assert advance is None  # stderr is captured: not a terminal
    monkeypatch.setattr(sys.stderr, "isatty", lambda: True)
    with cli._replay_progress(50_000, quiet=True) as advance:
        assert advance is None
    with cli._replay_progress(100, quiet=False) as advance:
        assert advance is None  # too small a log to bother
    with cli._replay_progress(50_000, quiet=False) as advance:
        assert advance is not None
        for _ in range(50_000):
            advance()
