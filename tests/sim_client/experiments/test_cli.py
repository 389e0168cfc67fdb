"""``hailfleet-sim experiment paper`` end to end, in a real process, on a tiny config."""

from __future__ import annotations

import json
import os
import subprocess
import sys
import typing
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


def test_the_parsers_names_are_the_experiments() -> None:
    from sim_client.experiments import _commands, paper

    assert _commands.EXPERIMENTS == paper.EXPERIMENTS
    assert _commands.OUR_PLANNERS == paper.OUR_PLANNERS
    assert _commands.SCENARIOS == paper._SCENARIOS
    from app.engine import PLANNERS
    from app.settings import PlannerName
    from sim_client.experiments import _drift
    from sim_client.world import PROFILES

    assert _commands.PROFILES == PROFILES
    assert _commands.DRIFT_HALF_LIFE_S == _drift.DEFAULT_HALF_LIFE_S
    assert set(typing.get_args(PlannerName)) == set(PLANNERS) - {"oracle"}  # the service's


def test_drift_help_loads_neither_the_engine_nor_the_world() -> None:
    from tests.sim_client.test_cli import _heavy_modules_after

    code = (
        "from sim_client.cli import main\n"
        "try:\n"
        "    main(['experiment', 'drift', '--help'])\n"
        "except SystemExit as exc:\n"
        "    assert exc.code == 0, exc.code\n"
    )
    loaded = _heavy_modules_after(code)
    heavy = ("numpy", "scipy", "ortools", "matplotlib", "app.engine", "sim_client.world")
    assert [m for m in loaded if m.split(".")[0] in heavy or m.startswith(heavy)] == []


def _experiment_help(build_lazily: bool) -> None:
    """Print ``experiment --help`` of a parser whose subcommands are lazy, or not."""
    import argparse

    from sim_client import cli as sim_cli
    from sim_client.experiments._commands import add_subcommand

    parser = sim_cli._Parser(prog="x") if build_lazily else argparse.ArgumentParser(prog="x")
    add_subcommand(parser.add_subparsers(dest="command"))
    with pytest.raises(SystemExit):
        parser.parse_args(["experiment", "--help"])


def test_drift_is_listed_with_its_own_help_before_it_is_built(
    capsys: pytest.CaptureFixture[str],
) -> None:
    _experiment_help(build_lazily=True)
    lazy = capsys.readouterr().out
    _experiment_help(build_lazily=False)
    eager = capsys.readouterr().out
    assert "static posteriors against forgetting" in lazy
    assert lazy == eager


def test_dask_missing_is_one_line_naming_the_extra(
    tmp_path: Path, capsys: pytest.CaptureFixture[str], monkeypatch: pytest.MonkeyPatch
) -> None:
    monkeypatch.setitem(sys.modules, "dask.distributed", None)  # import fails as if missing
    argv = ["experiment", "paper", "--out", str(tmp_path / "out"), "--backend", "dask"]
    argv += ["--scheduler", "tcp://127.0.0.1:8786", "--experiments", "ride_hailing", "--runs", "1"]
    assert main(argv) == 2
    err = capsys.readouterr().err
    assert err.count("\n") == 1 and "pip install 'hailfleet[dask]'" in err
    assert not (tmp_path / "out").exists()
    # The runner says the same when it is called directly.
    from sim_client.experiments import PaperConfig, run_paper
    from tests.sim_client.experiments.fakes import fake_episode

    with pytest.raises(ValueError, match=r"pip install 'hailfleet\[dask\]'"):
        run_paper(
            PaperConfig(runs=1, experiments=("ride_hailing",)),
            episode_fn=fake_episode,
            backend="dask",
            scheduler="tcp://127.0.0.1:8786",
        )


def _planner_comparison_run(out: Path) -> None:
    args = ("--experiments", "planner_comparison", "--samples", "20", "--seed", "2")
    assert main(["experiment", "paper", "--out", str(out), *args]) == 0


def test_notes_are_found_from_anywhere_and_the_working_directory_comes_first(
    tmp_path: Path, monkeypatch: pytest.MonkeyPatch
) -> None:
    out = tmp_path / "pc"
    _planner_comparison_run(out)
    notes = "docs/experiments/investigation.md"
    committed = (ROOT / notes).read_text()
    elsewhere = tmp_path / "elsewhere"
    elsewhere.mkdir()
    monkeypatch.chdir(elsewhere)
    assert main(["experiment", "report", str(out), "--notes", notes]) == 0
    assert committed.strip() in (out / "report.md").read_text()
    # A file of that name under the working directory is the one meant.
    (elsewhere / "docs" / "experiments").mkdir(parents=True)
    (elsewhere / notes).write_text("Local notes.\n")
    assert main(["experiment", "report", str(out), "--notes", notes]) == 0
    report = (out / "report.md").read_text()
    assert report.rstrip().endswith("## Investigation\n\nLocal notes.")


def test_missing_notes_are_one_line_naming_the_paths_tried_before_anything_runs(
    tmp_path: Path, capsys: pytest.CaptureFixture[str], monkeypatch: pytest.MonkeyPatch
) -> None:
    monkeypatch.chdir(tmp_path)
    out = tmp_path / "out"
    argv = ["experiment", "paper", "--out", str(out), "--experiments", "planner_comparison"]
    assert main([*argv, "--samples", "20", "--notes", "docs/nope.md"]) == 2
    err = capsys.readouterr().err
    assert err.count("\n") == 1
    assert f"tried {tmp_path / 'docs' / 'nope.md'} or {ROOT / 'docs' / 'nope.md'}" in err
    assert not out.exists()  # checked before the experiment ran


@pytest.mark.parametrize(
    ("content", "message"),
    [
        (None, "no {dir}/results.json; give the --out directory"),
        ("{", "is not JSON"),
        ("[]", "not an experiment paper results.json"),
    ],
)
def test_report_of_a_bad_directory_is_one_line(
    tmp_path: Path, capsys: pytest.CaptureFixture[str], content: str | None, message: str
) -> None:
    if content is not None:
        (tmp_path / "results.json").write_text(content)
    assert main(["experiment", "report", str(tmp_path)]) == 2
    err = capsys.readouterr().err
    assert err.count("\n") == 1 and message.format(dir=tmp_path) in err
    assert not (tmp_path / "report.md").exists()


@pytest.mark.parametrize(
    ("quiet", "tty", "shown"), [(False, False, False), (False, True, True), (True, True, False)]
)
def test_the_progress_bar_needs_a_terminal_and_no_quiet(
    tmp_path: Path, monkeypatch: pytest.MonkeyPatch, quiet: bool, tty: bool, shown: bool
) -> None:
    from sim_client.experiments import paper

    seen: dict[str, object] = {}

    def fake_run(config: object, **kwargs: object) -> dict[str, object]:
        seen.update(kwargs)
        return {"config": {}}

    monkeypatch.setattr(paper, "run_paper", fake_run)
    monkeypatch.setattr(paper, "write_outputs", lambda *_a, **_k: [])
    monkeypatch.setattr(sys.stderr, "isatty", lambda: tty, raising=False)
    argv = ["experiment", "paper", "--out", str(tmp_path), "--experiments", "planner_comparison"]
    assert main([*argv, *(["--quiet"] if quiet else [])]) == 0
    assert seen["progress"] is shown


def test_an_output_directory_that_cannot_be_made_is_refused_before_the_run(
    tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    blocker = tmp_path / "a-file"
    blocker.write_text("")
    for out, message in (
        (blocker, "exists and is not a directory"),
        (blocker / "sub", "cannot write under"),
    ):
        argv = ["experiment", "paper", "--out", str(out), "--experiments", "planner_comparison"]
        assert main([*argv, "--samples", "20"]) == 2
        err = capsys.readouterr().err
        assert err.count("\n") == 1 and message in err
