"""Simulated-fleet benchmarks: the paper campus in process, the paper's experiments, and HTTP.

Figures, each printed with its target and its ratio to it:

* one simulated hour of paper-campus in process (:class:`InProcessTransport`), per planner
  (every planner of :data:`app.engine.PLANNERS`, chance-constrained at eta 0.9): the best of
  ``--repeats`` episodes, each timed from building the world and the transport to its result
  (target: <= 0.5 s);
* ``hailfleet-sim experiment paper --runs 100`` on ``--jobs`` processes (target: <= 10 min).
  Unless ``--paper-runs 100`` is given, the real command is timed at ``--paper-small-runs``
  and ``--paper-runs`` runs, and the time at 100 runs is extrapolated linearly through those
  two points (a fixed part: start-up, the planner comparison, figures; plus a part per run);
  the naive proportional extrapolation ``100 / paper-runs`` times the larger run's time, an
  upper bound, is printed beside it;
* one simulated hour over HTTP: :class:`HttpTransport` (REST and assignment WebSockets)
  against a live ``hailfleet serve`` process (temporary SQLite, 127.0.0.1, a free port) with
  the scenario's network loaded and its horizon, as fast as the server answers (target: >= 100x
  faster than real time, i.e. <= 36 s of wall time for the hour).

Wall times on a shared machine include other processes' load: the load average is printed
with the figures, and the in-process figure also shows the episode's CPU time.  Run with
``make bench-sim`` or ``.venv/bin/python bench/sim.py``; the exit status is 1 when a target
is missed.
"""

from __future__ import annotations

import argparse
import os
import subprocess
import sys
import tempfile
import time
from pathlib import Path
from typing import Any

import httpx
import numpy as np

ROOT = Path(__file__).resolve().parents[1]
if str(ROOT) not in sys.path:
    sys.path.insert(0, str(ROOT))  # tests.e2e.server: the shared `hailfleet serve` helper

from app.engine import PLANNERS  # noqa: E402
from sim_client.options import DispatchOptions  # noqa: E402
from sim_client.transports.http import HttpTransport  # noqa: E402
from sim_client.transports.inprocess import InProcessTransport  # noqa: E402
from sim_client.world import EpisodeResult, Scenario, World, paper_campus_scenario  # noqa: E402
from tests.e2e.server import Server  # noqa: E402

IN_PROCESS_TARGET_S = 0.5
PAPER_TARGET_S = 600.0
PAPER_FULL_RUNS = 100
HTTP_TARGET_SPEEDUP = 100.0


def line(name: str, value: str, target: str, ratio: float | None, ok: bool | None) -> None:
    """Print one row of the table: figure, value, target, ratio to the target, verdict."""
    r = "" if ratio is None else f"{ratio:7.2f}x"
    verdict = "" if ok is None else ("ok" if ok else "MISSED")
    print(f"{name:<46} {value:>28}  {target:<20} {r:>9}  {verdict}", flush=True)


def in_process_episode(
    scenario: Scenario, planner: str, seed: int
) -> tuple[float, float, EpisodeResult]:
    """One simulated hour in process: (wall s, CPU s, result), from building the world."""
    wall0, cpu0 = time.perf_counter(), time.process_time()
    options = DispatchOptions()  # the service's defaults: eta 0.9, the exploring prior
    net = scenario.network()
    world = World(
        scenario, rng=np.random.default_rng(seed), prior=options.prior(net, scenario.horizon_s)
    )
    transport = InProcessTransport(
        scenario.network_data,
        planner=planner,
        eta=options.eta,
        horizon_s=scenario.horizon_s,
        route_links=scenario.route_links,
        true_counts=world.true_customer_counts if planner == "oracle" else None,
        settings=options.settings(net, scenario.horizon_s),
    )
    try:
        result = world.run(transport)
    finally:
        transport.close()
    return time.perf_counter() - wall0, time.process_time() - cpu0, result


def bench_in_process(scenario: Scenario, args: argparse.Namespace) -> bool:
    """The in-process hour, per planner; True when every planner meets the target."""
    in_process_episode(scenario, "expected_value", args.seed)  # imports and caches, unclocked
    ok_all = True
    for planner in PLANNERS:
        runs = [in_process_episode(scenario, planner, args.seed) for _ in range(args.repeats)]
        wall, cpu, result = min(runs, key=lambda r: r[0])
        ok = wall <= IN_PROCESS_TARGET_S
        ok_all &= ok
        eta = " (eta 0.9)" if planner == "chance_constrained" else ""
        name = f"1 h in process, {planner}{eta}"
        line(
            name,
            f"{wall:.3f} s (CPU {cpu:.3f} s)",
            f"<= {IN_PROCESS_TARGET_S} s",
            wall / IN_PROCESS_TARGET_S,
            ok,
        )
        line(
            f"  {result.reports} reports, {result.customers} customers",
            f"served {result.served_fraction:.2f}",
            "",
            None,
            None,
        )
    return ok_all


def time_paper(runs: int, args: argparse.Namespace, tmp: Path) -> float:
    """Wall seconds of the real ``hailfleet-sim experiment paper --runs runs``."""
    script = Path(sys.executable).with_name("hailfleet-sim")
    base = [str(script)] if script.exists() else [sys.executable, "-m", "sim_client.cli"]
    out = tmp / f"paper-{runs}"
    cmd = [*base, "experiment", "paper", "--runs", str(runs), "--seed", str(args.seed)]
    cmd += ["--jobs", str(args.jobs), "--out", str(out)]
    log = tmp / f"paper-{runs}.log"
    start = time.perf_counter()
    with log.open("wb") as sink:
        done = subprocess.run(
            cmd, stdin=subprocess.DEVNULL, stdout=sink, stderr=subprocess.STDOUT, check=False
        )
    elapsed = time.perf_counter() - start
    if done.returncode != 0 or not (out / "results.json").exists():
        tail = log.read_text(errors="replace")[-3000:]
        raise RuntimeError(f"{' '.join(cmd)} failed ({done.returncode}):\n{tail}")
    return elapsed


def bench_paper(args: argparse.Namespace, tmp: Path) -> bool:
    """``experiment paper`` at 100 runs, measured or extrapolated; True when on target."""
    big = time_paper(args.paper_runs, args, tmp)
    per = f"{args.jobs} jobs"
    line(f"experiment paper --runs {args.paper_runs} ({per})", f"{big:.1f} s", "", None, None)
    if args.paper_runs >= PAPER_FULL_RUNS:
        estimate = big
        how = "measured"
    else:
        small = time_paper(args.paper_small_runs, args, tmp)
        line(
            f"experiment paper --runs {args.paper_small_runs} ({per})",
            f"{small:.1f} s",
            "",
            None,
            None,
        )
        slope = max(big - small, 0.0) / (args.paper_runs - args.paper_small_runs)
        fixed = big - slope * args.paper_runs
        estimate = fixed + slope * PAPER_FULL_RUNS
        how = "extrapolated"
        line(
            "  linear fit: fixed + per run",
            f"{fixed:.1f} s + {slope:.2f} s/run",
            "",
            None,
            None,
        )
        upper = big * PAPER_FULL_RUNS / args.paper_runs
        line(
            f"  proportional: {PAPER_FULL_RUNS / args.paper_runs:g} x --runs {args.paper_runs}",
            f"{upper / 60:.1f} min",
            "(upper bound)",
            upper / PAPER_TARGET_S,
            None,
        )
    ok = estimate <= PAPER_TARGET_S
    line(
        f"experiment paper --runs 100 ({how})",
        f"{estimate / 60:.1f} min",
        "<= 10 min",
        estimate / PAPER_TARGET_S,
        ok,
    )
    return ok


def bench_http(scenario: Scenario, args: argparse.Namespace, tmp: Path) -> bool:
    """One simulated hour over HTTP against a live server; True when on target."""
    url = f"sqlite:///{tmp / 'sim.db'}"
    token = "bench-sim-admin"
    env = {
        "HAILFLEET_HORIZON_S": str(scenario.horizon_s),
        "HAILFLEET_ROUTE_LINKS": str(scenario.route_links),
        "HAILFLEET_PLANNER": "chance_constrained",
        "HAILFLEET_ETA": "0.9",
    }
    srv = Server(url, token, env=env, log_dir=tmp)
    with srv:
        body: dict[str, Any] = {"name": "paper-campus", **scenario.network_data}
        r = httpx.put(srv.url + "/v1/network", json=body, headers=srv.admin, timeout=30.0)
        if r.status_code != 200:
            raise RuntimeError(f"PUT /v1/network: {r.status_code} {r.text[:500]}")
        world = World(scenario, rng=np.random.default_rng(args.seed))
        start = time.perf_counter()
        with HttpTransport(srv.url, admin_token=token) as transport:
            result = world.run(transport)
        wall = time.perf_counter() - start
        if args.keep_log:
            print(srv.log_tail(20_000))
    simulated = result.duration_s + scenario.wait_s
    speedup = simulated / wall
    ok = speedup >= HTTP_TARGET_SPEEDUP
    line(
        "1 h over HTTP (chance-constrained, eta 0.9)",
        f"{wall:.1f} s wall, {speedup:.0f}x real time",
        f">= {HTTP_TARGET_SPEEDUP:g}x (<= 36 s)",
        speedup / HTTP_TARGET_SPEEDUP,
        ok,
    )
    # Every REST call of the episode: network, registrations, reports, orders, plans, samples.
    requests = 1 + scenario.n_vehicles + result.reports + result.assignment_requests
    requests += len(result.plans) + len(result.mse_times_s)
    line(
        f"  {result.reports} reports, {requests} requests",
        f"{requests / wall:.0f} req/s",
        "",
        None,
        None,
    )
    return ok


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--repeats", type=int, default=3, help="in-process episodes per planner")
    parser.add_argument("--paper-runs", type=int, default=10, help="runs of the timed experiment")
    parser.add_argument(
        "--paper-small-runs", type=int, default=2, help="runs of the second point of the fit"
    )
    parser.add_argument("--jobs", type=int, default=2, help="experiment processes")
    parser.add_argument("--seed", type=int, default=1, help="world and experiment seed")
    parser.add_argument(
        "--only", default="in_process,paper,http", help="comma-separated subset of the figures"
    )
    parser.add_argument("--keep-log", action="store_true", help="print the server log")
    args = parser.parse_args(argv)
    figures = set(args.only.split(","))
    if not figures <= {"in_process", "paper", "http"} or not figures:
        parser.error("--only: a comma-separated subset of in_process,paper,http")
    if not (
        1 <= args.repeats <= 20
        and 1 <= args.paper_small_runs < args.paper_runs <= PAPER_FULL_RUNS
        and 1 <= args.jobs <= 64
        and args.seed >= 0
    ):
        parser.error(
            "--repeats in [1, 20], 1 <= --paper-small-runs < --paper-runs <= 100, "
            "--jobs in [1, 64], --seed >= 0"
        )
    scenario = paper_campus_scenario()
    load = ", ".join(f"{x:.1f}" for x in os.getloadavg())
    print(
        f"hailfleet simulated-fleet benchmark: paper-campus ({scenario.n_vehicles} vehicles, "
        f"{scenario.duration_s / 3600:g} h), seed {args.seed}, {os.cpu_count()} cores, "
        f"load average {load}"
    )
    print(f"{'figure':<46} {'value':>28}  {'target':<20} {'ratio':>9}")
    ok = True
    with tempfile.TemporaryDirectory(prefix="hailfleet-bench-sim-") as tmp:
        if "in_process" in figures:
            ok &= bench_in_process(scenario, args)
        if "http" in figures:
            ok &= bench_http(scenario, args, Path(tmp))
        if "paper" in figures:
            ok &= bench_paper(args, Path(tmp))
    return 0 if ok else 1


if __name__ == "__main__":
    raise SystemExit(main())
