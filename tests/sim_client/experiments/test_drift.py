"""``hailfleet-sim experiment drift``: paired static/forgetting runs, their summary and outputs."""

from __future__ import annotations

import json
import os
import subprocess
import sys
from pathlib import Path
from typing import Any

import numpy as np
import pytest

from sim_client.experiments._drift import (
    ARMS,
    DriftConfig,
    DriftSpec,
    drift_specs,
    run_drift,
    run_drift_episode,
    write_drift,
)

ROOT = Path(__file__).resolve().parents[3]


def test_both_arms_of_a_run_share_its_seeds() -> None:
    specs = drift_specs(DriftConfig(runs=3, seed=4))
    assert [(s.run, s.arm) for s in specs] == [(r, a) for r in range(3) for a in ARMS]
    for r in range(3):
        static, forgetting = specs[2 * r], specs[2 * r + 1]
        assert [s.generate_state(2).tolist() for s in static.seeds()] == [
            s.generate_state(2).tolist() for s in forgetting.seeds()
        ]
    assert specs[0].seeds()[0].generate_state(1) != specs[2].seeds()[0].generate_state(1)


@pytest.mark.parametrize(
    ("field", "value"),
    [("runs", 1), ("seed", -1), ("half_life_s", 0.0), ("duration_s", -5.0), ("planner", "oracle")],
)
def test_the_config_is_validated(field: str, value: Any) -> None:
    with pytest.raises(ValueError, match=field):
        DriftConfig(**{field: value})


def _fake(spec: DriftSpec) -> dict[str, Any]:
    """Forgetting halves the late error and serves one more customer in 100 per run."""
    late = spec.arm == "forgetting"
    rng = np.random.default_rng(spec.run)
    base = 1.0 + rng.random()
    return {
        "served_fraction": 0.5 + 0.01 * spec.run + (0.01 if late else 0.0),
        "customers": 100,
        "served": 50,
        "mse_times_s": [0.0, 1800.0, 3600.0],
        "mse": [base, base, base * (0.5 if late else 1.0)],
        "served_per_horizon": [1, 2],
        "customers_per_horizon": [3, 4],
    }


def test_the_summary_pairs_runs_and_measures_the_second_half(tmp_path: Path) -> None:
    config = DriftConfig(runs=4, seed=1, duration_s=3600.0)
    results = run_drift(config, episode_fn=_fake)
    d = results["drift"]
    assert d["times_s"] == [0.0, 1800.0, 3600.0]
    # Second half: the samples at and after 1800 s, where forgetting's are (base + base / 2) / 2.
    assert d["comparisons"]["second_half_mse"]["ratio"] == pytest.approx(0.75)
    assert d["comparisons"]["served_fraction"]["diff_mean"] == pytest.approx(0.01)
    assert d["comparisons"]["served_fraction"]["diff_se"] == pytest.approx(0.0, abs=1e-12)
    assert len(d["static"]["served_fraction"]["runs"]) == 4
    assert set(d["forgetting"]) >= {"mse_mean", "served_fraction", "second_half_mse"}
    paths = write_drift(results, tmp_path)
    assert sorted(p.name for p in paths) == [
        "drift_error.png",
        "drift_served.png",
        "report.md",
        "results.json",
    ]
    report = (tmp_path / "report.md").read_text()
    assert "**above 0.7x static's**" in report and "forgetting serves no fewer" in report
    assert json.loads((tmp_path / "results.json").read_text()) == results


def test_one_real_episode_forgets_only_in_its_arm() -> None:
    config = DriftConfig(runs=2, seed=3, duration_s=1800.0, profile="step", half_life_s=300.0)
    static, forgetting = drift_specs(config)[:2]
    a, b = run_drift_episode(static), run_drift_episode(forgetting)
    assert a["customers"] == b["customers"] > 0  # the same pedestrians
    assert a["customers_per_horizon"] == b["customers_per_horizon"]
    assert sum(a["customers_per_horizon"]) == a["customers"]
    assert a["mse_times_s"] == b["mse_times_s"] and a["mse"] != b["mse"]
    assert sum(a["served_per_horizon"]) == a["served"]


def test_the_command_writes_its_outputs(tmp_path: Path) -> None:
    cmd = [
        sys.executable,
        "-m",
        "sim_client.cli",
        "experiment",
        "drift",
        "--runs",
        "2",
        "--duration-h",
        "0.25",
        "--jobs",
        "1",
        "--out",
        str(tmp_path),
    ]
    env = {**os.environ, "PYTHONPATH": str(ROOT)}
    done = subprocess.run(cmd, capture_output=True, text=True, timeout=300, cwd=ROOT, env=env)
    assert done.returncode == 0, done.stderr
    results = json.loads((tmp_path / "results.json").read_text())
    for arm in ARMS:
        assert len(results["drift"][arm]["mse_mean"]) == len(results["drift"]["times_s"])
        assert len(results["drift"][arm]["served_fraction"]["runs"]) == 2
    assert results["config"]["profile"] == "diurnal"
