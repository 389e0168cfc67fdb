"""The ``hailfleet`` command line."""

from __future__ import annotations

import argparse
import json
import sys
from collections.abc import Sequence
from pathlib import Path

import numpy as np

from app.engine import (
    PLANNERS,
    Beliefs,
    Network,
    arrival_cdf,
    arrival_pmf,
    plan_step,
    random_city_network,
)

__all__ = ["main"]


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
    net = Network.from_dict(json.loads(Path(args.file).read_text()))
    print(
        f"{args.file}: {net.n_nodes} nodes, {net.n_links} links "
        f"({int(net.link_is_street.sum())} street), {net.routes.shape[0]} candidate routes "
        f"of {net.route_links} links; strongly connected"
    )
    return 0


def _demo(args: argparse.Namespace) -> int:
    """One planning step on a synthetic network after a stretch of synthetic observations."""
    rng = np.random.default_rng(args.seed)
    net = random_city_network(args.nodes, rng=rng)
    # A hidden truth: a few busy links, and customer fractions high at a few nodes.
    true_rate = rng.gamma(0.5, 1.0 / 60.0, net.n_links)  # pedestrians per second
    true_fraction = np.where(rng.random(net.n_nodes) < 0.15, 0.3, 0.01)
    beliefs = Beliefs.initial(net.n_links, net.n_nodes)
    # Twenty minutes of link counts from vehicles driving random links, and node observations.
    driven = rng.integers(0, net.n_links, 400)
    window = net.link_time[driven]
    beliefs = beliefs.observe_links(driven, rng.poisson(true_rate[driven] * window), window)
    watched = rng.integers(0, net.n_nodes, 60)
    seen = rng.poisson(60.0 * true_rate[watched])
    customers = rng.binomial(seen, true_fraction[watched])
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


def _parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(prog="hailfleet", description=__doc__)
    sub = parser.add_subparsers(dest="command", required=True)

    demo = sub.add_parser("demo", help="plan one horizon on a synthetic network")
    demo.add_argument("--seed", type=int, default=7)
    demo.add_argument("--nodes", type=int, default=33)
    demo.add_argument("--vehicles", type=int, default=5)
    demo.add_argument("--planner", choices=PLANNERS[:3], default="chance_constrained")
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
    return parser


def main(argv: Sequence[str] | None = None) -> int:
    """Run the ``hailfleet`` command line; returns the exit status."""
    parser = _parser()
    args = parser.parse_args(argv)
    try:
        status: int = args.func(args)
    except (ValueError, OSError) as exc:
        print(f"hailfleet: error: {exc}", file=sys.stderr)
        return 2
    return status


if __name__ == "__main__":
    raise SystemExit(main())
