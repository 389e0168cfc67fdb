"""The ``hailfleet-sim`` command line: the simulated side of the fleet."""

from __future__ import annotations

import argparse
import json
import sys
from collections.abc import Sequence
from pathlib import Path

import numpy as np

from app.cli import run
from app.engine import random_city_network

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


def _parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(prog="hailfleet-sim", description=__doc__)
    sub = parser.add_subparsers(dest="command", required=True)
    network = sub.add_parser("network", help="synthetic networks for tests and load")
    net_sub = network.add_subparsers(dest="network_command", required=True)
    gen = net_sub.add_parser("generate", help="a random strongly connected city network")
    gen.add_argument("--nodes", type=int, default=2000)
    gen.add_argument("--seed", type=int, default=0)
    gen.add_argument("-o", "--output", default="-", help="file, or - for stdout")
    gen.set_defaults(func=_generate)
    return parser


def main(argv: Sequence[str] | None = None) -> int:
    """Run the ``hailfleet-sim`` command line; returns the exit status."""
    return run(_parser(), argv)


if __name__ == "__main__":
    raise SystemExit(main())
