"""The ``hailfleet-sim`` command line: the simulated side of the fleet.

Loading this module imports only the standard library, so that ``hailfleet-sim --help`` (and
``run --help``, ``demo --help``...) answers at once: each command imports the engine, the world
or the experiments when it runs, and the ``experiment`` subcommands are built only when
``experiment`` is given (:class:`LazySubcommands`).  The planner and scenario names the
parsers offer are spelled out here; tests/sim_client/test_cli.py checks them against
:data:`app.engine.PLANNERS`, :data:`app.settings.DEFAULT_PLANNER` and
:data:`sim_client.scenarios.SCENARIOS`.

Every error is one line on stderr, ``hailfleet-sim: error: ...``, saying what went wrong and
what to do: exit status 2 for bad input (checked before anything is changed), 1 when a
service fails during a command, 130 on Ctrl-C.
"""

from __future__ import annotations

import argparse
import json
import math
import os
import sys
from collections.abc import Sequence
from pathlib import Path
from typing import TYPE_CHECKING, Any, NoReturn

from sim_client._subcommands import LazySubcommands, add_lazy_subcommand

if TYPE_CHECKING:
    Subcommands = argparse._SubParsersAction[argparse.ArgumentParser]

__all__ = ["main"]

PLANNERS: tuple[str, ...] = (
    "chance_constrained",
    "expected_value",
    "sensing",
    "oracle",
    "served",
    "pooled_expected_value",
    "pooled_served",
    "thompson",
)
""":data:`app.engine.PLANNERS`, in its order (a test keeps them equal)."""
PLANNER_ALIASES: tuple[str, ...] = ("cc", "ev")
"""The short names :data:`sim_client.run.PLANNER_ALIASES` adds."""
DEFAULT_PLANNER = "pooled_served"
""":data:`app.settings.DEFAULT_PLANNER` (a test keeps them equal)."""
SCENARIOS: tuple[str, ...] = ("paper-campus", "mit-tech-square")
"""The names of :data:`sim_client.scenarios.SCENARIOS` (a test keeps them equal)."""


class _Parser(argparse.ArgumentParser):
    """An argument parser whose errors are one line, and whose subcommands can be lazy."""

    def __init__(self, *args: Any, **kwargs: Any) -> None:
        super().__init__(*args, **kwargs)
        self.register("action", "parsers", LazySubcommands)

    def error(self, message: str) -> NoReturn:
        self.exit(2, f"{self.prog}: error: {message} (see {self.prog} --help)\n")


def _token(args: argparse.Namespace) -> str | None:
    token: str | None = args.admin_token or os.environ.get("HAILFLEET_ADMIN_TOKEN")
    return token


def _generate(args: argparse.Namespace) -> int:
    if args.output != "-":
        folder = Path(args.output).resolve().parent
        if not folder.is_dir():
            raise ValueError(f"-o: no directory {folder} to write {args.output} in")
    import numpy as np

    from app.engine import random_city_network

    net = random_city_network(args.nodes, rng=np.random.default_rng(args.seed))
    text = json.dumps(net.to_dict(), indent=1)
    if args.output == "-":
        sys.stdout.write(text + "\n")
    else:
        Path(args.output).write_text(text + "\n")
        print(f"{args.output}: {net.n_nodes} nodes, {net.n_links} links", file=sys.stderr)
    return 0


def _load(args: argparse.Namespace) -> int:
    token = _token(args)
    if not token:
        raise ValueError("--admin-token (or HAILFLEET_ADMIN_TOKEN) is required to register")
    import numpy as np

    from sim_client.load import check_loopback, run_load
    from sim_client.run import check_service

    urls = args.url or ["http://127.0.0.1:8000"]
    for url in urls:
        check_loopback(url)  # before anything is sent anywhere
    for option, value in (("--vehicles", args.vehicles), ("--max-requests", args.max_requests)):
        if value < 1:
            raise ValueError(f"{option} must be 1 or more, got {value}")
    if args.connections is not None and args.connections < 1:
        raise ValueError(f"--connections must be 1 or more, got {args.connections}")
    for option, number in (
        ("--duration", args.duration),
        ("--rate", args.rate),
        ("--fetch-rate", args.fetch_rate),
        ("--timeout", args.timeout),
    ):
        if not (math.isfinite(number) and number > 0):
            raise ValueError(f"{option} must be a positive number, got {number:g}")
    for url in urls:
        check_service(url, token, plan=False)  # answers and takes the token; writes nothing
    summary = run_load(
        urls,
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


def _check_run_arguments(args: argparse.Namespace) -> None:
    """What ``run`` can tell from its arguments alone, before it imports anything heavy."""
    if args.network is not None and args.scenario is not None:
        raise ValueError("--network and --scenario: give one (a file, or a named scenario)")
    if args.network is not None and not Path(args.network).is_file():
        raise ValueError(
            f"--network: no such file: {args.network} (a network JSON file, e.g. from "
            "hailfleet network import-osm or hailfleet-sim network generate)"
        )
    if args.vehicles is not None and args.vehicles < 1:
        raise ValueError(f"--vehicles must be 1 or more, got {args.vehicles}")
    if args.duration is not None and not (math.isfinite(args.duration) and args.duration > 0):
        raise ValueError(
            f"--duration must be a positive number of simulated seconds, got {args.duration:g}"
        )
    duration = 3600.0 if args.duration is None else args.duration
    if args.until is not None and not (math.isfinite(args.until) and 0 < args.until <= duration):
        raise ValueError(
            f"--until must be a simulated time in (0, {duration:g}] (the episode's "
            f"--duration), got {args.until:g}"
        )
    if args.speed is not None and not (math.isfinite(args.speed) and args.speed > 0):
        raise ValueError(f"--speed must be a positive factor of real time, got {args.speed:g}")
    if args.url is not None and not _token(args):
        raise ValueError(
            "--admin-token (or HAILFLEET_ADMIN_TOKEN) is required with --url: the service's "
            "HAILFLEET_ADMIN_TOKEN"
        )
    if args.keep_network and args.url is None:
        raise ValueError("--keep-network: only with --url (in process there is no service)")


def _run(args: argparse.Namespace) -> int:
    _check_run_arguments(args)
    from sim_client.options import DispatchOptions, show_progress
    from sim_client.run import run_episode

    result = run_episode(
        scenario=args.scenario,
        network=args.network,
        vehicles=args.vehicles,
        duration_s=args.duration,
        planner=args.planner,
        options=DispatchOptions.from_args(args),
        seed=args.seed,
        scenario_seed=args.scenario_seed,
        url=args.url,
        admin_token=_token(args),
        load=not args.keep_network,
        speed=args.speed,
        until=args.until,
        customer_fraction=args.customer_fraction,
        progress=show_progress(args.quiet),
    )
    summary = result.to_dict()
    keys = ("customers", "served", "walked", "served_fraction", "max_cost", "reports")
    print(json.dumps({k: summary[k] for k in keys if k in summary}, indent=1))
    return 0


def _demo(args: argparse.Namespace) -> int:
    if not 0 < args.port < 65536:
        raise ValueError(f"--port must be in 1..65535, got {args.port}")
    if not (math.isfinite(args.speed) and args.speed > 0):
        raise ValueError(f"--speed must be a positive factor of real time, got {args.speed:g}")
    from sim_client.demo import demo
    from sim_client.options import DispatchOptions, show_progress

    return demo(
        port=args.port,
        speed=args.speed,
        scenario=args.scenario,
        planner=args.planner,
        seed=args.seed,
        stay=not args.once,
        options=DispatchOptions.from_args(args),
        progress=show_progress(args.quiet),
    )


def _build_experiment(sub: Subcommands) -> None:
    from sim_client.experiments._commands import add_subcommand

    add_subcommand(sub)


def _parser() -> argparse.ArgumentParser:
    from sim_client.options import add_arguments, add_progress_argument

    parser: argparse.ArgumentParser = _Parser(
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

    run_ = sub.add_parser(
        "run",
        help="one simulated episode, in process or against --url",
        description="One simulated episode, in process or against a running hailfleet serve "
        "(--url). Prints the episode's summary as JSON on stdout; a bar of simulated time "
        "goes to stderr when it is a terminal.",
    )
    run_.add_argument("--url", default=None, help="a running hailfleet serve (default: in process)")
    what = run_.add_argument_group("what is played")
    what.add_argument(
        "--scenario",
        choices=sorted(SCENARIOS),
        default=None,
        help="a named scenario (default: paper-campus)",
    )
    what.add_argument(
        "--network",
        default=None,
        metavar="FILE",
        help="play this network instead of a scenario: a JSON file as PUT /v1/network and "
        "hailfleet network check take it (e.g. from hailfleet network import-osm), at least "
        "10 nodes; its demand is the scenarios' rule: ten routes with distinct origins drawn "
        "from --scenario-seed, 1 pedestrian/min each, three of them carrying the customers "
        "at --customer-fraction",
    )
    what.add_argument(
        "--vehicles",
        type=int,
        default=None,
        metavar="N",
        help="fleet size, at most the network's nodes (default 5)",
    )
    what.add_argument(
        "--duration",
        type=float,
        default=None,
        metavar="S",
        help="episode length in simulated seconds (default 3600)",
    )
    what.add_argument(
        "--until",
        type=float,
        default=None,
        metavar="T",
        help="play only the first T simulated seconds of the --duration episode (the same "
        "pedestrians): customers arrive until T, the episode ends 30 s later (default: "
        "--duration)",
    )
    what.add_argument("--seed", type=int, default=0, help="seeds the world")
    what.add_argument("--scenario-seed", type=int, default=2017, help="seeds the routes")
    what.add_argument(
        "--customer-fraction",
        type=float,
        default=0.5,
        help="customer fraction of the three customer routes (0.5)",
    )
    run_.add_argument(
        "--planner",
        choices=sorted((*PLANNER_ALIASES, *PLANNERS)),
        default=DEFAULT_PLANNER,
        help=f"in process; over --url it must be the service's ({DEFAULT_PLANNER})",
    )
    run_.add_argument("--speed", type=float, default=None, help="x real time (default: max)")
    run_.add_argument("--admin-token", default=None, help="default: $HAILFLEET_ADMIN_TOKEN")
    run_.add_argument(
        "--keep-network",
        action="store_true",
        help="with --url: do not load the network first (the service's must hold it)",
    )
    add_progress_argument(run_)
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
    add_progress_argument(demo)
    add_arguments(demo)
    demo.set_defaults(func=_demo)

    add_lazy_subcommand(
        sub, "experiment", help="reproduce the paper's experiments", build=_build_experiment
    )
    return parser


def _service_failure(exc: BaseException) -> bool:
    """A service that failed or could not be reached mid-command (only loaded modules'
    exception types can be raised, so none is imported here)."""
    httpx = sys.modules.get("httpx")
    http = sys.modules.get("sim_client.transports.http")
    kinds: list[type[BaseException]] = []
    if httpx is not None:
        kinds.append(httpx.HTTPError)
    if http is not None:
        kinds.append(http.ServiceError)
    return bool(kinds) and isinstance(exc, tuple(kinds))


def _one_line(exc: BaseException) -> str:
    return " ".join(str(exc).split()) or type(exc).__name__


def run(parser: argparse.ArgumentParser, argv: Sequence[str] | None) -> int:
    """Parse `argv` and run the chosen command; returns the exit status.

    Bad input is status 2, a service failing during the command 1, Ctrl-C 130, each with one
    line on stderr.
    """
    args = parser.parse_args(argv)
    try:
        status: int = args.func(args)
    except (ValueError, OSError) as exc:
        print(f"{parser.prog}: error: {_one_line(exc)}", file=sys.stderr)
        return 2
    except KeyboardInterrupt:
        print(f"{parser.prog}: interrupted", file=sys.stderr)
        return 130
    except Exception as exc:
        if not _service_failure(exc):
            raise
        print(f"{parser.prog}: error: {_one_line(exc)}", file=sys.stderr)
        return 1
    return status


def main(argv: Sequence[str] | None = None) -> int:
    """Run the ``hailfleet-sim`` command line; returns the exit status."""
    return run(_parser(), argv)


if __name__ == "__main__":
    raise SystemExit(main())
