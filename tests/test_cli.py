"""The ``hailfleet`` and ``hailfleet-sim`` command lines."""

from __future__ import annotations

import json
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
    assert cli.main(["demo", "--vehicles", "4"]) == 0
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
