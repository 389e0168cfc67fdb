"""Load benchmark: ``hailfleet-sim load`` against real ``hailfleet serve`` processes on loopback.

Two configurations (``--config``, default both):

* ``sqlite``: one ``hailfleet serve`` on a temporary SQLite file, default settings;
* ``postgres``: two ``hailfleet serve`` replicas on one fresh PostgreSQL database, created for
  the run from ``--postgres-url`` (its server and credentials) and dropped afterwards; the
  second replica starts once the first answers ``/healthz`` (it has migrated the database and
  loaded the default network).  Shuttle ``i`` talks to replica ``i mod 2``.

Each runs ``--vehicles`` shuttles (200) for ``--duration`` s (60) at the tool's pace (1 batch
and 0.5 assignment reads a second each): every shuttle registers (all at once, at the start),
then reports and reads its assignment in a closed loop (:mod:`sim_client.load`).  Printed for
each: the tool's table (per operation count, errors, retries, p50 / p99 / max latency,
achieved and offered rate; errors by kind; the servers' CPU time from ``/proc`` and the tool's
own), then one line per configuration side by side.

The issue's targets are p99 < 100 ms on SQLite and < 200 ms on two PostgreSQL replicas, judged
here on the steady operations (reports and assignment reads; the registrations are a burst of
`vehicles` at once and are shown, not judged).  Each is printed as met or missed, and so are
errors, but the exit status is 0 whatever the figures: this is a measurement on whatever
machine runs it (the load average is printed with it), not a gate.  Run with ``make
bench-load`` or ``.venv/bin/python bench/load.py [--duration 20]``.
"""

from __future__ import annotations

import argparse
import json
import os
import secrets
import sys
import tempfile
import time
from contextlib import ExitStack, contextmanager
from pathlib import Path

import numpy as np
from sqlalchemy.exc import OperationalError

ROOT = Path(__file__).resolve().parents[1]
if str(ROOT) not in sys.path:
    sys.path.insert(0, str(ROOT))  # tests.e2e.server: the shared `hailfleet serve` helper

from sim_client.load import LoadSummary, run_load  # noqa: E402
from tests.e2e.server import Server, scratch_postgres  # noqa: E402

DEFAULT_POSTGRES_URL = "postgresql+psycopg://postgres@127.0.0.1:5432/test"
P99_TARGET_MS = {"sqlite": 100.0, "postgres": 200.0}
JUDGED = ("report", "assignment")
LABELS = {"sqlite": "SQLite, 1 server", "postgres": "PostgreSQL, 2 replicas"}


def measure(config: str, args: argparse.Namespace, tmp: Path) -> LoadSummary:
    """Start the servers of `config`, run the load against them, stop them."""
    token = secrets.token_urlsafe(16)
    with ExitStack() as stack:
        if config == "sqlite":
            urls = [f"sqlite:///{tmp / 'load.db'}"]
        else:
            db = stack.enter_context(
                contextmanager(scratch_postgres)(args.postgres_url, "hailfleet_load")
            )
            urls = [db, db]
        servers = []
        for i, url in enumerate(urls):  # one after the other: each waits for /healthz
            log_dir = tmp / f"{config}-{i}"
            log_dir.mkdir()
            servers.append(stack.enter_context(Server(url, admin_token=token, log_dir=log_dir)))
        pids = [srv.process.pid for srv in servers if srv.process is not None]
        summary = run_load(
            [srv.url for srv in servers],
            vehicles=args.vehicles,
            duration_s=args.duration,
            admin_token=token,
            rng=np.random.default_rng(args.seed),
            rate_hz=args.rate,
            fetch_rate_hz=args.fetch_rate,
            server_pids=pids,
        )
        if args.keep_log:
            for srv in servers:
                print(srv.log_tail(20_000))
        return summary


def verdict(config: str, summary: LoadSummary) -> tuple[bool, str]:
    """Whether the p99 target of `config` is met, and the line that says so."""
    target = P99_TARGET_MS[config]
    p99 = {op: summary.operations[op].p99_ms for op in JUDGED}
    ok = all(value < target for value in p99.values())  # NaN (no request): missed
    detail = ", ".join(f"{op} {value:.1f} ms" for op, value in p99.items())
    return ok, f"p99 < {target:.0f} ms ({detail}): {'met' if ok else 'MISSED'}"


def _ms(summary: LoadSummary, op: str) -> str:
    s = summary.operations[op]
    return f"{s.p50_ms:.1f} / {s.p99_ms:.1f} / {s.max_ms:.0f}"


def report(results: dict[str, LoadSummary], args: argparse.Namespace) -> None:
    """The side-by-side table of every configuration that ran."""
    offered = args.vehicles * (args.rate + args.fetch_rate)
    print(
        f"\nhailfleet load benchmark, {time.strftime('%Y-%m-%d %H:%M')}: {args.vehicles} "
        f"shuttles x ({args.rate:g} + {args.fetch_rate:g})/s (batches + assignment reads) = "
        f"{offered:g}/s offered, {args.duration:g} s; {os.cpu_count()} cores, load average "
        + " / ".join(f"{x:.2f}" for x in os.getloadavg())
    )
    rows = [
        [
            "configuration",
            "report p50/p99/max ms",
            "assignment p50/p99/max ms",
            "register p99 ms",
            "errors",
            "retries",
            "achieved/offered",
            "server CPU",
            "tool CPU",
        ]
    ]
    for config, s in results.items():
        server = (
            f"{s.server_cores:.2f} cores, {s.server_cpu_ms_per_request:.2f} ms/req"
            if s.server_cores is not None and s.server_cpu_ms_per_request is not None
            else "-"
        )
        rows.append(
            [
                LABELS[config],
                _ms(s, "report"),
                _ms(s, "assignment"),
                f"{s.operations['register'].p99_ms:.0f}",
                str(s.error_count),
                str(s.retries),
                f"{s.achieved_per_s:.0f}/{s.offered_per_s:.0f} per s",
                server,
                f"{s.client_cores:.2f} cores, {s.client_cpu_ms_per_request:.2f} ms/req",
            ]
        )
    widths = [max(len(row[i]) for row in rows) for i in range(len(rows[0]))]
    for row in rows:
        cells = [row[0].ljust(widths[0])] + [
            c.rjust(w) for c, w in zip(row[1:], widths[1:], strict=True)
        ]
        print("  ".join(cells))
    for config, s in results.items():
        _ok, line = verdict(config, s)
        errors = (
            f"{s.error_count} errors ("
            + ", ".join(f"{k}: {v}" for k, v in sorted(s.errors.items()))
            + ")"
            if s.errors
            else "no errors"
        )
        print(f"{LABELS[config]}: target {line}; {errors}")
    print("(timings on a shared machine vary from run to run; the exit status ignores them)")


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--vehicles", type=int, default=200)
    parser.add_argument("--duration", type=float, default=60.0, help="seconds per configuration")
    parser.add_argument("--rate", type=float, default=1.0, help="batches/s per vehicle")
    parser.add_argument("--fetch-rate", type=float, default=0.5, help="assignment reads/s")
    parser.add_argument("--config", choices=("sqlite", "postgres", "both"), default="both")
    parser.add_argument(
        "--postgres-url",
        default=os.environ.get("HAILFLEET_TEST_POSTGRES_URL") or DEFAULT_POSTGRES_URL,
        help="a database on the server to create the run's database on "
        f"(default: $HAILFLEET_TEST_POSTGRES_URL or {DEFAULT_POSTGRES_URL})",
    )
    parser.add_argument("--seed", type=int, default=0)
    parser.add_argument("--json", default=None, metavar="PATH", help="also write the figures")
    parser.add_argument("--keep-log", action="store_true", help="print the servers' logs")
    args = parser.parse_args(argv)
    if not (1 <= args.vehicles <= 5000 and 1 <= args.duration <= 3600):
        parser.error("--vehicles in [1, 5000], --duration in [1, 3600]")
    configs = ("sqlite", "postgres") if args.config == "both" else (args.config,)
    results: dict[str, LoadSummary] = {}
    with tempfile.TemporaryDirectory(prefix="hailfleet-load-") as tmp:
        for config in configs:
            print(f"\n== {LABELS[config]}", flush=True)
            try:
                summary = measure(config, args, Path(tmp))
            except OperationalError as exc:
                print(f"skipped: PostgreSQL at {args.postgres_url} is unreachable ({exc.orig})")
                continue
            print(summary.format(), flush=True)
            results[config] = summary
    if results:
        report(results, args)
    if args.json:
        data = {config: s.to_dict() for config, s in results.items()}
        for config, d in data.items():
            d["p99_target_ms"] = P99_TARGET_MS[config]
            d["p99_target_met"] = verdict(config, results[config])[0]
        Path(args.json).write_text(json.dumps(data, indent=1) + "\n")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
