"""``hailfleet-sim experiment paper`` end to end, in a real process, on a tiny config."""

from __future__ import annotations

import json
import os
import subprocess
import sys
from pathlib import Path

import pytest

from sim_client.cli import main

ROOT = Path(__file__).resolve().parents[3]


def _experiment(out: Path, *extra: str) -> subprocess.CompletedProcess[str]:
    cmd = [sys.executable, "-m", "sim_client.cli", "experiment", "paper", "--out", str(out)]
    env = {**os.environ, "PYTHONPATH": str(ROOT)}
    return subprocess.run(
        [*cmd, *extra], capture_output=True, text=True, timeout=120, cwd=ROOT, env=env
    )


def test_planner_comparison_end_to_end(tmp_path: Path) -> None:
    args = ("--experiments", "planner_comparison", "--samples", "20", "--seed", "5")
    first = _experiment(tmp_path / "a", *args)
    assert first.returncode == 0, first.stderr
    second = _experiment(tmp_path / "b", *args)
    assert second.returncode == 0, second.stderr
    assert sorted(p.name for p in (tmp_path / "a").iterdir()) == [
        "cc_vs_ev.png",
        "report.md",
        "results.json",
    ]
    a = (tmp_path / "a" / "results.json").read_text()
    assert a == (tmp_path / "b" / "results.json").read_text()
    results = json.loads(a)
    assert results["config"]["seed"] == 5 and results["config"]["samples"] == 20
    pc = results["planner_comparison"]
    assert pc["n_samples"] == 20 and pc["eta"] == 0.99 and pc["n_nodes"] == 33
    assert len(pc["expected_value"]["mean_cost"]) == len(pc["std"])
    assert "## Planner comparison" in (tmp_path / "a" / "report.md").read_text()
    assert str(tmp_path / "a" / "results.json") in first.stderr


@pytest.mark.parametrize(
    ("extra", "message"),
    [
        (["--experiments", "bogus"], "experiments"),
        (["--runs", "0"], "runs"),
        (["--jobs", "0"], "n_jobs"),
        (["--backend", "dask", "--experiments", "planner_comparison"], "scheduler"),
    ],
)
def test_bad_arguments_exit_2(
    tmp_path: Path, capsys: pytest.CaptureFixture[str], extra: list[str], message: str
) -> None:
    status = main(["experiment", "paper", "--out", str(tmp_path), *extra])
    assert status == 2
    assert message in capsys.readouterr().err
    assert not (tmp_path / "results.json").exists()


def test_report_is_written_again_with_notes(tmp_path: Path) -> None:
    out = tmp_path / "pc"
    args = ("--experiments", "planner_comparison", "--samples", "20", "--seed", "2")
    assert main(["experiment", "paper", "--out", str(out), *args]) == 0
    before = (out / "report.md").read_text()
    assert "## Investigation" not in before
    notes = tmp_path / "notes.md"
    notes.write_text("The planners were *looked at*.\n")
    assert main(["experiment", "report", str(out), "--notes", str(notes)]) == 0
    after = (out / "report.md").read_text()
    assert after.startswith(before.rstrip("\n"))
    assert after.rstrip().endswith("## Investigation\n\nThe planners were *looked at*.")
