"""``hailfleet-sim experiment``: the command line of the experiments.

``experiment paper`` (:mod:`sim_client.experiments.paper`), ``experiment sensitivity``
(:mod:`sim_client.experiments._sensitivity`), ``experiment drift``
(:mod:`sim_client.experiments._drift`) and ``experiment report``, which writes a paper
run's figures and report again from its ``results.json``.

The parsers are built from names spelled out here (tests keep them equal to
:data:`~sim_client.experiments.paper.EXPERIMENTS` and
:data:`~sim_client.experiments.paper.OUR_PLANNERS`); the experiments themselves are imported
when a command runs, and ``drift``'s parser only when ``drift`` is chosen.  Everything a
command can check (its arguments, the ``--notes`` file, the Dask backend) is checked before it
runs an episode or writes a file.
"""

from __future__ import annotations

import argparse
import importlib
import importlib.util
import json
import os
import sys
from pathlib import Path
from typing import Any

from sim_client.experiments._extras import require_figures
from sim_client.options import add_arguments as add_dispatch_arguments
from sim_client.options import add_progress_argument, show_progress

__all__ = ["add_subcommand", "dask_missing", "resolve_notes"]

EXPERIMENTS: tuple[str, ...] = ("estimation", "ride_hailing", "planner_comparison")
""":data:`sim_client.experiments.paper.EXPERIMENTS`."""
OUR_PLANNERS: tuple[str, ...] = ("served", "pooled_expected_value", "pooled_served", "thompson")
""":data:`sim_client.experiments.paper.OUR_PLANNERS`."""
SCENARIOS: tuple[str, ...] = ("paper-campus", "mit-tech-square")
"""The scenarios the experiments play (``paper._SCENARIOS``)."""
PROFILES: tuple[str, ...] = ("constant", "diurnal", "step")
""":data:`sim_client.world.PROFILES`, the demand profiles of ``experiment drift``."""
DRIFT_HALF_LIFE_S = 3600.0
""":data:`sim_client.experiments._drift.DEFAULT_HALF_LIFE_S`."""
_DRIFT_HELP = "static posteriors against forgetting, on demand that changes over the day"
_DASK_HINT = "pip install 'hailfleet[dask]'"
_REPOSITORY = Path(__file__).resolve().parents[2]
"""Where the package lives: the repository root in a source checkout."""


def _csv(text: str) -> tuple[str, ...]:
    return tuple(part.strip() for part in text.split(",") if part.strip())


def dask_missing() -> str | None:
    """Why the Dask backend cannot run here (a one-line hint), or None if it can.

    Returns
    -------
    str or None
        None when ``dask.distributed`` imports; else what to install.
    """
    try:
        importlib.import_module("dask.distributed")
    except ImportError as exc:
        return (
            f"--backend dask needs dask.distributed, which is not installed ({exc}): {_DASK_HINT}"
        )
    return None


def resolve_notes(path: str | None) -> str | None:
    """The text of the ``--notes`` file `path`: relative to the working directory first, then
    to the repository (the package's checkout), so ``--notes docs/...`` works from anywhere.

    Parameters
    ----------
    path : str or None
        As given; None: no notes.

    Returns
    -------
    str or None
        The file's text.

    Raises
    ------
    ValueError
        If no such file exists (the message names every path tried) or it cannot be read.
    """
    if path is None:
        return None
    given = Path(path).expanduser()
    tried = [given.resolve()]
    if not given.is_absolute():
        tried.append(_REPOSITORY / given)
    for candidate in dict.fromkeys(tried):
        if candidate.is_file():
            try:
                return candidate.read_text(encoding="utf-8")
            except (OSError, UnicodeDecodeError) as exc:
                raise ValueError(f"--notes: cannot read {candidate}: {exc}") from None
    where = " or ".join(str(p) for p in dict.fromkeys(tried))
    raise ValueError(f"--notes: no file {path} (tried {where}); give a markdown file's path")


def _check_out(out: str) -> None:
    """That `out` is, or can be made, a writable directory (without making it)."""
    target = Path(out).resolve()
    if target.exists() and not target.is_dir():
        raise ValueError(f"--out: {out} exists and is not a directory; give a directory")
    existing = next(p for p in (target, *target.parents) if p.exists())
    if not existing.is_dir() or not os.access(existing, os.W_OK | os.X_OK):
        raise ValueError(f"--out: cannot write under {existing}; give a directory you can write")


def _cli(args: argparse.Namespace) -> int:
    require_figures("experiment paper")
    from sim_client.experiments.paper import PaperConfig, _check_jobs, episode_specs

    experiments = _csv(args.experiments)
    config = PaperConfig(
        runs=args.runs,
        seed=args.seed,
        experiments=experiments,
        scenario=args.scenario,
        scenario_seed=args.scenario_seed,
        samples=args.samples,
        waiting_link_counts=args.waiting_link_counts,
        prior_link_alpha=args.prior_link_alpha,
        prior_link_beta=args.prior_link_beta,
        prior_fraction_a=args.prior_fraction_a,
        prior_fraction_b=args.prior_fraction_b,
        customer_fraction=args.customer_fraction,
        planners=OUR_PLANNERS if args.planners is None else _csv(args.planners),
    )
    jobs = args.jobs if args.jobs is not None else (os.cpu_count() or 1)
    _check_jobs(jobs, args.backend, args.scheduler)
    if args.backend == "dask" and (missing := dask_missing()) is not None:
        raise ValueError(missing)
    if episode_specs(config) and importlib.util.find_spec("sim_client.world") is None:
        raise ValueError(
            "experiments estimation and ride_hailing need sim_client.world, which is not "
            "installed; run --experiments planner_comparison"
        )
    notes = resolve_notes(args.notes)
    _check_out(args.out)
    from sim_client.experiments.paper import run_paper, write_outputs

    results = run_paper(
        config,
        n_jobs=jobs,
        backend=args.backend,
        scheduler=args.scheduler,
        progress=show_progress(args.quiet),
    )
    for path in write_outputs(results, args.out, notes=notes):
        print(path, file=sys.stderr)
    return 0


def _sensitivity_cli(args: argparse.Namespace) -> int:
    require_figures("experiment sensitivity")
    from sim_client.experiments._sensitivity import run_sensitivity, write_sensitivity
    from sim_client.experiments.paper import PaperConfig, _check_jobs

    jobs = args.jobs if args.jobs is not None else (os.cpu_count() or 1)
    _check_jobs(jobs, "loky", None)
    base = PaperConfig(runs=args.runs, seed=args.seed, scenario=args.scenario)
    _check_out(args.out)
    results = run_sensitivity(base, n_jobs=jobs, progress=show_progress(args.quiet))
    for path in write_sensitivity(results, args.out):
        print(path, file=sys.stderr)
    return 0


def _read_results(directory: str) -> dict[str, Any]:
    path = Path(directory) / "results.json"
    try:
        text = path.read_text(encoding="utf-8")
    except FileNotFoundError:
        raise ValueError(
            f"experiment report: no {path}; give the --out directory of an experiment paper run"
        ) from None
    except (OSError, UnicodeDecodeError) as exc:
        raise ValueError(f"experiment report: cannot read {path}: {exc}") from None
    try:
        results = json.loads(text)
    except json.JSONDecodeError as exc:
        raise ValueError(f"experiment report: {path} is not JSON ({exc})") from None
    if not isinstance(results, dict) or "config" not in results:
        raise ValueError(
            f"experiment report: {path} is not an experiment paper results.json (no config)"
        )
    return results


def _report_cli(args: argparse.Namespace) -> int:
    require_figures("experiment report")
    results = _read_results(args.dir)
    notes = resolve_notes(args.notes)
    from sim_client.experiments.paper import write_outputs

    for path in write_outputs(results, args.dir, notes=notes):
        print(path, file=sys.stderr)
    return 0


def _add_run_arguments(parser: argparse.ArgumentParser, *, runs: int, runs_help: str) -> None:
    """The arguments every experiment takes: ``--runs``, ``--seed``, ``--out``, ``--jobs``."""
    parser.add_argument("--runs", type=int, default=runs, help=runs_help)
    parser.add_argument("--seed", type=int, default=0, help="root seed (default 0)")
    parser.add_argument("--out", required=True, help="output directory")
    parser.add_argument("--jobs", type=int, default=None, help="parallel episodes (default: cores)")


def _drift_cli(args: argparse.Namespace) -> int:
    from sim_client.experiments._drift import _cli as drift_cli

    return drift_cli(args)


def _add_drift(exp_sub: argparse._SubParsersAction[argparse.ArgumentParser]) -> None:
    """``experiment drift``'s parser, from names spelled out here (light: its ``--help`` loads
    neither the engine nor the world)."""
    from typing import get_args

    from app.settings import DEFAULT_PLANNER, PlannerName

    drift = exp_sub.add_parser("drift", help=_DRIFT_HELP)
    _add_run_arguments(drift, runs=20, runs_help="paired runs (default 20)")
    drift.add_argument("--scenario", choices=SCENARIOS, default="paper-campus")
    drift.add_argument("--profile", choices=PROFILES, default="diurnal", help="(diurnal)")
    drift.add_argument(
        "--duration-h", type=float, default=16.0, help="episode length, hours (16: 07:00-23:00)"
    )
    drift.add_argument(
        "--half-life",
        type=float,
        default=DRIFT_HALF_LIFE_S,
        help=f"the forgetting arm's half-life, seconds ({DRIFT_HALF_LIFE_S:g})",
    )
    drift.add_argument(
        "--planner",
        choices=[p for p in get_args(PlannerName) if p != "oracle"],
        default=DEFAULT_PLANNER,
        help=f"both arms' planner ({DEFAULT_PLANNER})",
    )
    drift.set_defaults(func=_drift_cli)


def add_subcommand(sub: argparse._SubParsersAction[argparse.ArgumentParser]) -> None:
    """Add ``experiment`` and its subcommands to a ``hailfleet-sim`` subparser set.

    Parameters
    ----------
    sub : argparse subparsers
        The top-level ``add_subparsers()`` result.
    """
    from sim_client._subcommands import add_lazy_subcommand

    experiment = sub.add_parser("experiment", help="reproduce the paper's experiments")
    exp_sub = experiment.add_subparsers(dest="experiment_command", required=True)
    paper = exp_sub.add_parser(
        "paper",
        help="estimation, ride hailing and planner comparison; results.json, figures, report",
    )
    _add_run_arguments(paper, runs=100, runs_help="runs per planner (default 100)")
    paper.add_argument(
        "--backend",
        choices=("loky", "dask"),
        default="loky",
        help=f"local processes, or a Dask cluster at --scheduler (needs {_DASK_HINT})",
    )
    paper.add_argument("--scheduler", default=None, help="Dask scheduler address (dask backend)")
    paper.add_argument(
        "--experiments",
        default=",".join(EXPERIMENTS),
        help=f"comma-separated subset of {','.join(EXPERIMENTS)} (default all)",
    )
    paper.add_argument(
        "--samples", type=int, default=1000, help="planner-comparison samples (default 1000)"
    )
    paper.add_argument(
        "--scenario-seed",
        type=int,
        default=None,
        help="fix every run's routes to this seed (default: each run draws its own routes)",
    )
    paper.add_argument(
        "--scenario", choices=SCENARIOS, default="paper-campus", help="network (paper-campus)"
    )
    paper.add_argument(
        "--customer-fraction",
        type=float,
        default=0.5,
        help="customer fraction of the three customer routes (0.5)",
    )
    paper.add_argument(
        "--planners",
        default=None,
        help=f"comma-separated planners beyond the paper's (default all: {','.join(OUR_PLANNERS)};"
        " empty: none)",
    )
    add_dispatch_arguments(paper, eta=False)
    paper.add_argument(
        "--notes",
        default=None,
        help="markdown file for the report's Investigation (relative to the working directory, "
        "else to the repository)",
    )
    add_progress_argument(paper)
    paper.set_defaults(func=_cli)
    sens = exp_sub.add_parser(
        "sensitivity",
        help="the ride-hailing result with other priors, customer fractions and sensors",
    )
    _add_run_arguments(sens, runs=40, runs_help="runs per case (default 40)")
    sens.add_argument("--scenario", choices=SCENARIOS, default="paper-campus")
    add_progress_argument(sens)
    sens.set_defaults(func=_sensitivity_cli)
    add_lazy_subcommand(exp_sub, "drift", help=_DRIFT_HELP, build=_add_drift)
    again = exp_sub.add_parser(
        "report", help="write the figures and report.md again from DIR/results.json"
    )
    again.add_argument("dir", help="an experiment paper output directory")
    again.add_argument(
        "--notes",
        default=None,
        help="markdown file for the report's Investigation (relative to the working directory, "
        "else to the repository)",
    )
    again.set_defaults(func=_report_cli)
