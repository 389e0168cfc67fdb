"""``hailfleet-sim experiment``: the command line of the experiments.

``experiment paper`` (:mod:`sim_client.experiments.paper`), ``experiment sensitivity``
(:mod:`sim_client.experiments._sensitivity`), ``experiment drift``
(:mod:`sim_client.experiments._drift`) and ``experiment report``, which writes a paper
run's figures and report again from its ``results.json``.
"""

from __future__ import annotations

import argparse
import importlib.util
import json
import os
import sys
from pathlib import Path

from sim_client.experiments._drift import add_subcommand as add_drift_subcommand
from sim_client.experiments._sensitivity import run_sensitivity, write_sensitivity
from sim_client.experiments.paper import (
    _SCENARIOS,
    EXPERIMENTS,
    OUR_PLANNERS,
    PaperConfig,
    _check_jobs,
    episode_specs,
    run_paper,
    write_outputs,
)
from sim_client.options import add_arguments as add_dispatch_arguments

__all__ = ["add_subcommand"]


def _csv(text: str) -> tuple[str, ...]:
    return tuple(part.strip() for part in text.split(",") if part.strip())


def _cli(args: argparse.Namespace) -> int:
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
    if episode_specs(config) and importlib.util.find_spec("sim_client.world") is None:
        raise ValueError(
            "experiments estimation and ride_hailing need sim_client.world, which is not "
            "installed; run --experiments planner_comparison"
        )
    results = run_paper(
        config, n_jobs=jobs, backend=args.backend, scheduler=args.scheduler, progress=True
    )
    notes = Path(args.notes).read_text() if args.notes else None
    for path in write_outputs(results, args.out, notes=notes):
        print(path, file=sys.stderr)
    return 0


def _sensitivity_cli(args: argparse.Namespace) -> int:
    jobs = args.jobs if args.jobs is not None else (os.cpu_count() or 1)
    _check_jobs(jobs, "loky", None)
    base = PaperConfig(runs=args.runs, seed=args.seed, scenario=args.scenario)
    results = run_sensitivity(base, n_jobs=jobs, progress=True)
    for path in write_sensitivity(results, args.out):
        print(path, file=sys.stderr)
    return 0


def _report_cli(args: argparse.Namespace) -> int:
    results = json.loads((Path(args.dir) / "results.json").read_text())
    notes = Path(args.notes).read_text() if args.notes else None
    for path in write_outputs(results, args.dir, notes=notes):
        print(path, file=sys.stderr)
    return 0


def add_subcommand(sub: argparse._SubParsersAction[argparse.ArgumentParser]) -> None:
    """Add ``experiment`` and its subcommands to a ``hailfleet-sim`` subparser set.

    Parameters
    ----------
    sub : argparse subparsers
        The top-level ``add_subparsers()`` result.
    """
    experiment = sub.add_parser("experiment", help="reproduce the paper's experiments")
    exp_sub = experiment.add_subparsers(dest="experiment_command", required=True)
    paper = exp_sub.add_parser(
        "paper",
        help="estimation, ride hailing and planner comparison; results.json, figures, report",
    )
    paper.add_argument("--runs", type=int, default=100, help="runs per planner (default 100)")
    paper.add_argument("--seed", type=int, default=0, help="root seed (default 0)")
    paper.add_argument("--out", required=True, help="output directory")
    paper.add_argument("--jobs", type=int, default=None, help="parallel episodes (default: cores)")
    paper.add_argument("--backend", choices=("loky", "dask"), default="loky")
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
        "--scenario", choices=_SCENARIOS, default="paper-campus", help="network (paper-campus)"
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
    paper.add_argument("--notes", default=None, help="markdown file for the report's Investigation")
    paper.set_defaults(func=_cli)
    sens = exp_sub.add_parser(
        "sensitivity",
        help="the ride-hailing result with other priors, customer fractions and sensors",
    )
    sens.add_argument("--runs", type=int, default=40, help="runs per case (default 40)")
    sens.add_argument("--seed", type=int, default=0, help="root seed (default 0)")
    sens.add_argument("--out", required=True, help="output directory")
    sens.add_argument("--jobs", type=int, default=None, help="parallel episodes (default: cores)")
    sens.add_argument("--scenario", choices=_SCENARIOS, default="paper-campus")
    sens.set_defaults(func=_sensitivity_cli)
    add_drift_subcommand(exp_sub)
    again = exp_sub.add_parser(
        "report", help="write the figures and report.md again from DIR/results.json"
    )
    again.add_argument("dir", help="an experiment paper output directory")
    again.add_argument("--notes", default=None, help="markdown file for the report's Investigation")
    again.set_defaults(func=_report_cli)
