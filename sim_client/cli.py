"""The ``hailfleet-sim`` command line: the simulated side of the fleet."""

from __future__ import annotations

import argparse
import json
import os
import sys
from collections.abc import Sequence
from pathlib import Path

import numpy as np

from app.cli import run
from app.engine import PLANNERS, random_city_network
from app.settings import DEFAULT_PLANNER
from sim_client.experiments._commands import add_subcommand as add_experiment_subcommand
from sim_client.options import DispatchOptions, add_arguments

__all__ = ["main"]


def _generate(args: argparse.Namespace) -> int:
    net = random_city_network(args.nodes, rng=np.random.default_rng(args.seed))
    text = json.dumps(net.to_dict(), indent=1)
    if args.output == "-":
        sys.stdout.write(text + "\n")
    else:
        Path(args.output).write_text(text + "\n")
        print(f"{args.output}: {net.n_nodes} nodes, {net.n_links} links", file=sys.stderr)
    return 0


def _load(args: argparse.Namespace) -> int:
    from sim_client.load import run_load

    token = args.admin_token or os.environ.get("HAILFLEET_ADMIN_TOKEN")
    if not token:
        raise ValueError("--admin-token (or HAILFLEET_ADMIN_TOKEN) is required to register")
    summary = run_load(
        args.url or ["http://127.0.0.1:8000"],
        vehicles=args.vehicles,
        duration_s=args.duration,
        admin_token=token,
        rng=np.random.default_rng(args.seed),
        rate_hz=args.rate,
        fetch_rate_hz=args.fetch_rate,
        max_requests=args.max_requests,
        timeout=args.timeout,
        connections=args.connections,
        server_pids=args.server_pid or (),
    )
    print(summary.format())
    if args.json:
        summary.write_json(args.json)
    return 1 if summary.error_count else 0


def _run(args: argparse.Namespace) -> int:
    from sim_client.run import run_episode

    token = args.admin_token or os.environ.get("HAILFLEET_ADMIN_TOKEN")
    result = run_episode(
        scenario=args.scenario,
        planner=args.planner,
        options=DispatchOptions.from_args(args),
        seed=args.seed,
        scenario_seed=args.scenario_seed,
        url=args.url,
        admin_token=token,
        load=not args.keep_network,
        speed=args.speed,
        until=args.until,
        customer_fraction=args.customer_fraction,
    )
    summary = result.to_dict()
    keys = ("customers", "served", "walked", "served_fraction", "max_cost", "reports")
    print(json.dumps({k: summary[k] for k in keys if k in summary}, indent=1))
    return 0


def _demo(args: argparse.Namespace) -> int:
    from sim_client.demo import demo

    return demo(
        port=args.port,
        speed=args.speed,
        scenario=args.scenario,
        planner=args.planner,
        seed=args.seed,
        stay=not args.once,
        options=DispatchOptions.from_args(args),
    )


def _parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(
        prog="hailfleet-sim",
        description="The simulated side of the fleet: shuttles, sensors, experiments, load.",
    )
    sub = parser.add_subparsers(dest="command", required=True)
    network = sub.add_parser("network", help="synthetic networks for tests and load")
    net_sub = network.add_subparsers(dest="network_command", required=True)
    gen = net_sub.add_parser("generate", help="a random strongly connected city network")
    gen.add_argument("--nodes", type=int, default=2000)
    gen.add_argument("--seed", type=int, default=0)
    gen.add_argument("-o", "--output", default="-", help="file, or - for stdout")
    gen.set_defaults(func=_generate)

    load = sub.add_parser(
        "load",
        help="many shuttles at once against a loopback service (exit 1 if any request failed)",
    )
    load.add_argument(
        "--url",
        action="append",
        default=None,
        help="loopback hosts only; repeat for replicas, shuttle i uses the (i mod n)th "
        "(default: http://127.0.0.1:8000)",
    )
    load.add_argument("--vehicles", type=int, default=200)
    load.add_argument("--duration", type=float, default=120.0, help="seconds of wall time")
    load.add_argument("--admin-token", default=None, help="default: $HAILFLEET_ADMIN_TOKEN")
    load.add_argument("--rate", type=float, default=1.0, help="batches/s per vehicle")
    load.add_argument(
        "--fetch-rate", type=float, default=0.5, help="assignment reads/s per vehicle"
    )
    load.add_argument("--max-requests", type=int, default=1_000_000)
    load.add_argument("--timeout", type=float, default=30.0, help="seconds per request")
    load.add_argument(
        "--connections", type=int, default=None, help="cap on connections (default: one a vehicle)"
    )
    load.add_argument(
        "--server-pid",
        type=int,
        action="append",
        default=None,
        help="a server process on this machine (repeatable): its CPU time and its children's",
    )
    load.add_argument("--json", default=None, metavar="PATH", help="also write the figures")
    load.add_argument("--seed", type=int, default=0)
    load.set_defaults(func=_load)

    from sim_client.run import PLANNER_ALIASES
    from sim_client.scenarios import SCENARIOS

    run_ = sub.add_parser("run", help="one simulated episode, in process or against --url")
    run_.add_argument("--url", default=None, help="a running hailfleet serve (default: in process)")
    run_.add_argument("--scenario", choices=sorted(SCENARIOS), default="paper-campus")
    run_.add_argument("--planner", choices=sorted(PLANNER_ALIASES), default=DEFAULT_PLANNER)
    run_.add_argument("--seed", type=int, default=0, help="seeds the world")
    run_.add_argument("--scenario-seed", type=int, default=2017, help="seeds the routes")
    run_.add_argument("--speed", type=float, default=None, help="x real time (default: max)")
    run_.add_argument("--until", type=float, default=None, help="stop at this simulated time")
    run_.add_argument("--admin-token", default=None, help="default: $HAILFLEET_ADMIN_TOKEN")
    run_.add_argument(
        "--keep-network", action="store_true", help="do not load the scenario's network first"
    )
    run_.add_argument(
        "--customer-fraction",
        type=float,
        default=0.5,
        help="customer fraction of the three customer routes (0.5)",
    )
    add_arguments(run_)
    run_.set_defaults(func=_run)

    demo = sub.add_parser("demo", help="the service, a simulated fleet at 10x and the dashboard")
    demo.add_argument("--port", type=int, default=8000)
    demo.add_argument("--speed", type=float, default=10.0)
    demo.add_argument("--scenario", choices=sorted(SCENARIOS), default="paper-campus")
    demo.add_argument(
        "--planner",
        choices=[p for p in PLANNERS if p != "oracle"],
        default=DEFAULT_PLANNER,
    )
    demo.add_argument("--seed", type=int, default=0)
    demo.add_argument("--once", action="store_true", help="stop after the episode")
    add_arguments(demo)
    demo.set_defaults(func=_demo)

    add_experiment_subcommand(sub)
    return parser


def main(argv: Sequence[str] | None = None) -> int:
    """Run the ``hailfleet-sim`` command line; returns the exit status."""
    return run(_parser(), argv)


if __name__ == "__main__":
    raise SystemExit(main())
