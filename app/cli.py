"""The ``hailfleet`` command line."""

from __future__ import annotations

import argparse
import json
import sys
from collections.abc import Callable, Iterator, Sequence
from contextlib import contextmanager
from pathlib import Path

import numpy as np

from app.engine import (
    PLANNERS,
    Beliefs,
    Network,
    Prior,
    arrival_cdf,
    arrival_pmf,
    plan_step,
    planning_prior,
    random_city_network,
)

__all__ = ["main", "run"]


def _forecast(args: argparse.Namespace) -> int:
    kwargs = {
        "alpha": args.alpha,
        "beta": args.beta,
        "a": args.a,
        "b": args.b,
        "horizon": args.horizon,
        "max_count": args.max_count,
    }
    pmf = arrival_pmf(**kwargs)
    cdf = arrival_cdf(**kwargs)
    json.dump({"pmf": pmf.tolist(), "cdf": cdf.tolist()}, sys.stdout)
    sys.stdout.write("\n")
    return 0


def _network_check(args: argparse.Namespace) -> int:
    try:
        data = json.loads(Path(args.file).read_text())
    except json.JSONDecodeError as exc:
        raise ValueError(f"{args.file}: not JSON: {exc}") from None
    net = Network.from_dict(data)
    print(
        f"{args.file}: {net.n_nodes} nodes, {net.n_links} links "
        f"({int(net.link_is_street.sum())} street), {net.routes.shape[0]} candidate routes "
        f"of {net.route_links} links; strongly connected"
    )
    return 0


def _network_import_osm(args: argparse.Namespace) -> int:
    from app.osm import OSM_ATTRIBUTION, BBox, osm_network_data, read_osm

    bbox = BBox(*args.bbox) if args.bbox is not None else None
    data = osm_network_data(read_osm(args.file), bbox=bbox)
    net = Network.from_dict(data)
    name = args.name if args.name is not None else Path(args.file).stem
    text = json.dumps({"name": f"{name} ({OSM_ATTRIBUTION})", **data}, indent=1)
    if args.output == "-":
        sys.stdout.write(text + "\n")
    else:
        Path(args.output).write_text(text + "\n", encoding="utf-8")
    streets = int(net.link_is_street.sum())
    print(
        f"{args.output}: {net.n_nodes} nodes, {net.n_links} links ({streets} street, "
        f"{net.n_links - streets} path); strongly connected",
        file=sys.stderr,
    )
    return 0


def _demo(args: argparse.Namespace) -> int:
    """One planning step on a synthetic network after a stretch of synthetic observations."""
    rng = np.random.default_rng(args.seed)
    net = random_city_network(args.nodes, rng=rng)
    # A hidden truth: a few busy links, and customer fractions high at a few nodes.
    true_rate = rng.gamma(0.5, 1.0 / 60.0, net.n_links)  # pedestrians per second
    true_fraction = np.where(rng.random(net.n_nodes) < 0.15, 0.3, 0.01)
    # Twenty minutes of link counts from vehicles driving random links, and node observations.
    driven = rng.integers(0, net.n_links, 400)
    window = net.link_time[driven]
    counts = rng.poisson(true_rate[driven] * window)
    watched = rng.integers(0, net.n_nodes, 60)
    seen = rng.poisson(60.0 * true_rate[watched])
    customers = rng.binomial(seen, true_fraction[watched])
    prior = planning_prior(
        args.planner,
        Prior(),
        pedestrians=np.bincount(driven, counts, net.n_links),
        window_s=np.bincount(driven, window, net.n_links),
        customers=np.bincount(watched, customers, net.n_nodes),
        non_customers=np.bincount(watched, seen - customers, net.n_nodes),
    )
    beliefs = Beliefs.initial(net.n_links, net.n_nodes, prior)
    beliefs = beliefs.observe_links(driven, counts, window)
    beliefs = beliefs.observe_nodes(watched, customers, seen - customers)
    vehicle_node = rng.integers(0, net.n_nodes, args.vehicles)
    free = np.ones(args.vehicles, dtype=bool)
    step = plan_step(
        net,
        beliefs,
        vehicle_node,
        free,
        np.full(args.vehicles, -1),
        planner=args.planner,
        eta=args.eta,
        horizon=args.horizon,
        rng=rng,
    )
    print(
        f"network: {net.n_nodes} nodes, {net.n_links} links; fleet: {args.vehicles} vehicles; "
        f"planner: {step.plan.planner} (eta {args.eta}); horizon {args.horizon:.0f} s"
    )
    top = np.argsort(-step.forecast.mean)[:8]
    print("busiest nodes (expected customers this horizon, vehicles planned):")
    for n in top:
        print(f"  {net.node_ids[n]:>6}  {step.forecast.mean[n]:6.3f}  {step.plan.vehicles[n]}")
    print("orders:")
    for v, kind in enumerate(step.assignment.kind):
        where = net.node_ids[vehicle_node[v]]
        if kind == "wait":
            detail = f"wait at {net.node_ids[step.assignment.slot[v]]}"
        elif kind == "explore":
            links = net.routes[step.assignment.route[v]]
            detail = "explore " + " ".join(net.link_ids[int(i)] for i in links)
        else:
            detail = "serve"
        print(f"  vehicle {v} at {where}: {detail}")
    return 0


def _serve(args: argparse.Namespace) -> int:
    import uvicorn

    from app.main import create_app
    from app.observability import configure_logging
    from app.settings import Settings

    settings = Settings()
    if args.workers > 1:
        if settings.database_url.startswith("sqlite"):
            raise ValueError(
                "--workers: SQLite has one writer, so several workers only queue behind it; "
                "serve one worker, or set HAILFLEET_DATABASE_URL to PostgreSQL"
            )
        if "admin_token" not in settings.model_fields_set:
            raise ValueError(
                "--workers: each worker would make up an admin token of its own; "
                "set HAILFLEET_ADMIN_TOKEN, shared by all of them"
            )
    _check_port_free(args.host, args.port)
    configure_logging(settings.log_level)
    if args.workers > 1:
        uvicorn.run(
            "app.main:create_app",
            factory=True,
            host=args.host,
            port=args.port,
            workers=args.workers,
            log_config=None,
            access_log=False,
        )
    else:
        uvicorn.run(
            create_app(settings),
            host=args.host,
            port=args.port,
            log_config=None,
            access_log=False,
        )
    return 0


def _check_port_free(host: str, port: int) -> None:
    """Refuse a port another process listens on, before anything (the database) is touched."""
    import socket

    try:
        infos = socket.getaddrinfo(host, port, type=socket.SOCK_STREAM)
    except socket.gaierror as exc:
        raise ValueError(f"--host: cannot resolve {host!r}: {exc.strerror}") from None
    family, kind, proto, _name, address = infos[0]
    with socket.socket(family, kind, proto) as probe:
        probe.setsockopt(socket.SOL_SOCKET, socket.SO_REUSEADDR, 1)
        try:
            probe.bind(address)
        except OSError as exc:
            raise ValueError(
                f"--port: {host}:{port} is taken ({exc.strerror}; another hailfleet serve?): "
                "stop it, or choose another --port"
            ) from None


def _db(args: argparse.Namespace) -> int:
    from app import migrate
    from app.settings import Settings

    settings = Settings()
    if args.db_command == "upgrade":
        migrate.upgrade(settings.database_url, args.revision)
        print(f"database upgraded to {args.revision}")
        return 0
    if args.db_command == "downgrade":
        migrate.downgrade(settings.database_url, args.revision)
        print(f"database downgraded to {args.revision}")
        return 0
    from app.db import create_db_engine, create_session_factory
    from app.observations.rebuild import rebuild
    from app.store.log import LogStore

    # The log and the statistics must be read in one snapshot, or batches committed by a
    # running service between the reads show up as differences (and a repair would overwrite
    # their updates).  SQLite: a check reads in one WAL snapshot without blocking writers, a
    # repair holds the write lock.  PostgreSQL: REPEATABLE READ; a repair also locks the log
    # against new batches (before its snapshot), so that concurrent ingests wait, not fail.
    engine = create_db_engine(settings.database_url, writer=not args.check)
    factory = create_session_factory(engine)
    with factory.begin() as session:
        if engine.dialect.name == "postgresql":
            conn = session.connection(execution_options={"isolation_level": "REPEATABLE READ"})
            if not args.check:
                conn.exec_driver_sql("LOCK TABLE batches IN SHARE MODE")
        log = LogStore(session, settings.route_links)
        with _replay_progress(log.batch_count(), quiet=args.quiet) as advance:
            result = rebuild(
                log,
                settings.horizon_s,
                fix=not args.check,
                half_life_s=settings.half_life_s,
                progress=advance,
            )
    engine.dispose()
    for line in result.differences:
        print(line)
    verb = "differ from" if args.check else "were rewritten from"
    print(f"replayed {result.batches} batches; {len(result.differences)} statistics {verb} the log")
    return 1 if (args.check and result.differences) else 0


@contextmanager
def _replay_progress(total: int, *, quiet: bool) -> Iterator[Callable[[], None] | None]:
    """A progress bar on stderr for replaying `total` batches; none when quiet, when stderr is
    not a terminal, or for a small log."""
    if quiet or total < 10_000 or not sys.stderr.isatty():
        yield None
        return
    from rich.console import Console
    from rich.progress import BarColumn, MofNCompleteColumn, Progress, TimeRemainingColumn

    columns = ("{task.description}", BarColumn(), MofNCompleteColumn(), TimeRemainingColumn())
    with Progress(*columns, console=Console(stderr=True), transient=True) as bar:
        task = bar.add_task("replaying the log", total=total)
        done = 0

        def advance() -> None:
            nonlocal done
            done += 1
            if done % 1000 == 0 or done == total:
                bar.update(task, completed=done)

        yield advance


def _openapi(args: argparse.Namespace) -> int:
    from app.openapi_spec import openapi_text

    text = openapi_text()
    if args.output != "-" and not Path(args.output).parent.is_dir():
        raise ValueError(
            f"-o: {Path(args.output).parent}/ does not exist (run from the repository root to "
            "update the committed document, or give -o FILE, - for standard output)"
        )
    if args.output == "-":
        sys.stdout.write(text)
    else:
        Path(args.output).write_text(text)
    return 0


def _parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(
        prog="hailfleet",
        description="The Hailfleet dispatcher: the service, its database, networks and forecasts.",
    )
    parser.add_argument("--version", action="version", version=f"%(prog)s {_version()}")
    sub = parser.add_subparsers(dest="command", required=True)

    serve = sub.add_parser("serve", help="run the dispatcher service")
    serve.add_argument("--host", default="127.0.0.1")
    serve.add_argument("--port", type=int, default=8000)
    serve.add_argument("--workers", type=int, default=1)
    serve.set_defaults(func=_serve)

    db = sub.add_parser("db", help="database migrations and the event log")
    db_sub = db.add_subparsers(dest="db_command", required=True)
    up = db_sub.add_parser("upgrade", help="apply migrations")
    up.add_argument("revision", nargs="?", default="head")
    up.set_defaults(func=_db)
    down = db_sub.add_parser("downgrade", help="revert migrations")
    down.add_argument("revision", nargs="?", default="base")
    down.set_defaults(func=_db)
    rb = db_sub.add_parser("rebuild", help="recompute the posteriors from the event log")
    rb.add_argument("--check", action="store_true", help="only report differences (exit 1)")
    rb.add_argument("--quiet", action="store_true", help="no progress bar")
    rb.set_defaults(func=_db)

    spec = sub.add_parser("openapi", help="write the OpenAPI document")
    spec.add_argument("-o", "--output", default="openapi/openapi.json")
    spec.set_defaults(func=_openapi)

    # Not "demo": that is `hailfleet-sim demo` (`make demo`), the service with a fleet.
    demo = sub.add_parser("plan-once", help="plan one horizon on a synthetic network")
    demo.add_argument("--seed", type=int, default=7)
    demo.add_argument("--nodes", type=int, default=33)
    demo.add_argument("--vehicles", type=int, default=5)
    demo.add_argument(
        "--planner", choices=[p for p in PLANNERS if p != "oracle"], default="chance_constrained"
    )
    demo.add_argument("--eta", type=float, default=0.9)
    demo.add_argument("--horizon", type=float, default=300.0, help="seconds")
    demo.set_defaults(func=_demo)

    fc = sub.add_parser("forecast", help="predictive distribution of customer arrivals")
    for name in ("alpha", "beta", "a", "b", "horizon"):
        fc.add_argument(f"--{name}", type=float, required=True)
    fc.add_argument("--max-count", type=int, default=10)
    fc.set_defaults(func=_forecast)

    network = sub.add_parser("network", help="network files")
    net_sub = network.add_subparsers(dest="network_command", required=True)
    check = net_sub.add_parser("check", help="validate a network JSON file")
    check.add_argument("file")
    check.set_defaults(func=_network_check)
    osm = net_sub.add_parser(
        "import-osm", help="import a network from an OpenStreetMap XML extract"
    )
    osm.add_argument("file", help="an .osm XML file")
    osm.add_argument(
        "--bbox",
        nargs=4,
        type=float,
        metavar=("WEST", "SOUTH", "EAST", "NORTH"),
        help="clip to this box, in degrees (default: the file's <bounds>, if any)",
    )
    osm.add_argument("--name", help="network name (default: the file's stem)")
    osm.add_argument("-o", "--output", default="-", help="file, or - for stdout")
    osm.set_defaults(func=_network_import_osm)
    return parser


def _version() -> str:
    from importlib.metadata import PackageNotFoundError, version

    try:
        return version("hailfleet")
    except PackageNotFoundError:  # run from a source tree that was never installed
        return "unknown"


def run(parser: argparse.ArgumentParser, argv: Sequence[str] | None) -> int:
    """Parse `argv` and run the chosen command; bad input is exit status 2 with a message."""
    from pydantic import ValidationError

    args = parser.parse_args(argv)
    try:
        status: int = args.func(args)
    except ValidationError as exc:
        if exc.title != "Settings":
            print(f"{parser.prog}: error: {exc}", file=sys.stderr)
            return 2
        for error in exc.errors(include_url=False):
            field = ".".join(str(part) for part in error["loc"])
            where = f"HAILFLEET_{field.upper()}: " if field else ""
            message = str(error["msg"]).removeprefix("Value error, ")
            print(f"{parser.prog}: error: {where}{message}", file=sys.stderr)
        return 2
    except (ValueError, OSError) as exc:
        print(f"{parser.prog}: error: {exc}", file=sys.stderr)
        return 2
    return status


def main(argv: Sequence[str] | None = None) -> int:
    """Run the ``hailfleet`` command line; returns the exit status."""
    return run(_parser(), argv)


if __name__ == "__main__":
    raise SystemExit(main())
