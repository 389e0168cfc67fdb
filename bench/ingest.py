"""Ingest benchmark: a real ``hailfleet serve`` process on loopback, measured over HTTP.

Figures, each printed with its target and its ratio:

* ``/healthz`` requests per second: the ceiling of the whole stack (client, HTTP, ASGI, one
  service process), measured by the same clients in the same run;
* single-observation POSTs per second and their p50 / p99 latency (target: >= 0.5x healthz);
* batches of 100 observations, in observations per second (target: >= 50,000 /s);
* for each load, the CPU time per request of the server process (all its threads, from
  ``/proc``) and of this client process: what the throughputs cost, less sensitive to the
  machine's background load than the throughputs themselves;
* plan computation at paper scale (33-node campus, 5 vehicles), read as ``compute_ms`` from
  ``GET /v1/plan`` after forcing new horizons by advancing event time (target: <= 20 ms).

Clients are asyncio tasks, one vehicle each, over keep-alive connections (httpx).  The three
load figures run in interleaved rounds (healthz, single, batch, healthz, ...) so that they share
the machine's background load; each throughput is the best round, latencies are pooled.
Everything is bounded by counts and time, on loopback, against a temporary SQLite database
unless ``--database-url`` is given.  ``--py-spy PATH`` samples the server during the first
single and batch rounds (collapsed stacks of the threads holding the GIL).  Run with
``.venv/bin/python bench/ingest.py``; the exit status is 1 when a target is missed.
"""

from __future__ import annotations

import argparse
import asyncio
import os
import re
import secrets
import signal
import socket
import statistics
import subprocess
import sys
import tempfile
import time
from collections.abc import Awaitable, Callable
from pathlib import Path
from typing import Any

import httpx

HOST = "127.0.0.1"
TIMEOUT = httpx.Timeout(10.0, connect=2.0)
PAPER_VEHICLES = 5
HORIZON_S = 300.0


# -- the server process ----------------------------------------------------------------------


def _free_port() -> int:
    with socket.socket() as s:
        s.bind((HOST, 0))
        return int(s.getsockname()[1])


def start_server(url: str, token: str, log: Path) -> tuple[subprocess.Popen[bytes], str]:
    """``hailfleet serve`` on a free loopback port, once /healthz answers (30 s at most)."""
    script = Path(sys.executable).with_name("hailfleet")
    base = [str(script)] if script.exists() else [sys.executable, "-m", "app.cli"]
    port = _free_port()
    env = {
        **os.environ,
        "HAILFLEET_DATABASE_URL": url,
        "HAILFLEET_ADMIN_TOKEN": token,
        "HAILFLEET_LOG_LEVEL": "WARNING",
    }
    with log.open("wb") as out:
        proc = subprocess.Popen(
            [*base, "serve", "--host", HOST, "--port", str(port)],
            env=env,
            stdin=subprocess.DEVNULL,
            stdout=out,
            stderr=subprocess.STDOUT,
        )
    base_url = f"http://{HOST}:{port}"
    deadline = time.monotonic() + 30.0
    while time.monotonic() < deadline:
        if proc.poll() is not None:
            raise RuntimeError(f"the server exited:\n{log.read_text()[-3000:]}")
        try:
            if httpx.get(base_url + "/healthz", timeout=1.0).status_code == 200:
                return proc, base_url
        except httpx.TransportError:
            pass
        time.sleep(0.05)
    proc.kill()
    raise RuntimeError(f"the server did not answer in 30 s:\n{log.read_text()[-3000:]}")


def stop_server(proc: subprocess.Popen[bytes]) -> None:
    if proc.poll() is None:
        proc.send_signal(signal.SIGTERM)
        try:
            proc.wait(10.0)
        except subprocess.TimeoutExpired:
            proc.kill()
            proc.wait(10.0)


# -- load ------------------------------------------------------------------------------------


class Vehicle:
    def __init__(self, vid: str, token: str) -> None:
        self.id = vid
        self.auth = {"Authorization": f"Bearer {token}"}
        self.seq = 0

    def next_seq(self) -> int:
        self.seq += 1
        return self.seq


async def run_load(
    base_url: str,
    clients: int,
    duration: float,
    max_requests: int,
    make: Callable[[int, httpx.AsyncClient], Awaitable[httpx.Response]],
) -> tuple[int, float, list[float]]:
    """`clients` tasks issue requests from `make` for `duration` s (or `max_requests` in all);
    returns (requests, elapsed s, latencies s).  Any non-2xx answer aborts the run."""
    latencies: list[float] = []
    stop_at = time.perf_counter() + duration
    budget = [max_requests]

    async def worker(i: int) -> None:
        async with httpx.AsyncClient(base_url=base_url, timeout=TIMEOUT, trust_env=False) as c:
            await c.get("/healthz")  # open the keep-alive connection outside the clock
            await ready.wait()
            while time.perf_counter() < stop_at and budget[0] > 0:
                budget[0] -= 1
                t0 = time.perf_counter()
                r = await make(i, c)
                latencies.append(time.perf_counter() - t0)
                if r.status_code >= 300:
                    raise RuntimeError(f"{r.request.url}: {r.status_code} {r.text[:300]}")

    ready = asyncio.Event()
    tasks = [asyncio.create_task(worker(i)) for i in range(clients)]
    await asyncio.sleep(0.2)
    start = time.perf_counter()
    stop_at = start + duration
    ready.set()
    await asyncio.gather(*tasks)
    return len(latencies), time.perf_counter() - start, latencies


def server_cpu_s(pid: int) -> float:
    """User + system CPU seconds the server process (all its threads) has used so far."""
    fields = Path(f"/proc/{pid}/stat").read_text().rsplit(")", 1)[1].split()
    return (int(fields[11]) + int(fields[12])) / os.sysconf("SC_CLK_TCK")


def pct(values: list[float], q: float) -> float:
    ordered = sorted(values)
    return ordered[min(len(ordered) - 1, int(q * len(ordered)))]


def line(name: str, value: str, target: str, ratio: float | None, ok: bool | None) -> None:
    r = "" if ratio is None else f"{ratio:7.2f}x"
    verdict = "" if ok is None else ("ok" if ok else "MISSED")
    print(f"{name:<44} {value:>26}  {target:<22} {r:>9}  {verdict}")


def _profile(args: argparse.Namespace, name: str) -> subprocess.Popen[bytes] | None:
    """With ``--py-spy``, sample the server during one figure (collapsed stacks, GIL held)."""
    if not args.py_spy:
        return None
    out = Path(args.profile_dir) / f"ingest-{name}.folded"
    cmd = [args.py_spy, "record", "-p", str(args.server_pid), "-d", str(int(args.duration))]
    return subprocess.Popen(
        [*cmd, "-o", str(out), "-f", "raw", "-r", "200", "--gil", "--nonblocking"]
    )


def _wait(spy: subprocess.Popen[bytes] | None) -> None:
    if spy is not None:
        try:
            spy.wait(30.0)
        except subprocess.TimeoutExpired:
            spy.kill()
            spy.wait(10.0)


async def bench(base_url: str, admin: str, args: argparse.Namespace) -> dict[str, float]:
    async with httpx.AsyncClient(base_url=base_url, timeout=TIMEOUT, trust_env=False) as http:
        net = (await http.get("/v1/network")).json()
        links = [x["id"] for x in net["links"]]
        nodes = [x["id"] for x in net["nodes"]]
        fleet = []
        for i in range(max(args.clients, PAPER_VEHICLES)):
            r = await http.post(
                "/v1/vehicles", json={"name": f"bench{i}"}, headers={"Authorization": admin}
            )
            r.raise_for_status()
            fleet.append(Vehicle(r.json()["id"], r.json()["token"]))
    clock = [10.0]

    async def healthz(_i: int, c: httpx.AsyncClient) -> httpx.Response:
        return await c.get("/healthz")

    def single_body(v: Vehicle) -> dict[str, Any]:
        seq = v.next_seq()
        t = clock[0] + seq * 1e-3
        link = links[seq % len(links)]
        return {
            "seq": seq,
            "event_time": t,
            "link_counts": [{"link": link, "pedestrians": seq % 4, "window_s": 5.0, "time": t}],
        }

    def batch_body(v: Vehicle) -> dict[str, Any]:
        seq = v.next_seq()
        t = clock[0] + seq * 1e-3
        items = [
            {
                "link": links[(seq + k) % len(links)],
                "pedestrians": (seq + k) % 5,
                "window_s": 4.0,
                "time": t,
            }
            for k in range(70)
        ] + [
            {
                "node": nodes[(seq + k) % len(nodes)],
                "non_customers": k % 3,
                "window_s": 30.0,
                "time": t,
            }
            for k in range(30)
        ]
        return {
            "seq": seq,
            "event_time": t,
            "link_counts": items[:70],
            "node_observations": items[70:],
        }

    async def post_single(i: int, c: httpx.AsyncClient) -> httpx.Response:
        v = fleet[i]
        return await c.post(
            f"/v1/vehicles/{v.id}/observations", json=single_body(v), headers=v.auth
        )

    async def post_batch(i: int, c: httpx.AsyncClient) -> httpx.Response:
        v = fleet[i]
        return await c.post(f"/v1/vehicles/{v.id}/observations", json=batch_body(v), headers=v.auth)

    # Warm-up (connection pools, caches, the first plan).
    await run_load(base_url, args.clients, 1.0, 200, healthz)
    await run_load(base_url, args.clients, 1.0, 200, post_single)

    # The three load figures are measured in interleaved rounds (healthz, single, batch,
    # healthz, ...) so that they see the same background load; each throughput is the best
    # round (as in bench/engine.py), latencies are pooled over all rounds.
    res: dict[str, float] = {}
    loads = {"healthz": healthz, "single": post_single, "batch": post_batch}
    best = dict.fromkeys(loads, 0.0)
    pooled: dict[str, list[float]] = {name: [] for name in loads}
    cpu = {name: [0.0, 0.0, 0] for name in loads}  # server s, client s, requests
    for round_ in range(args.rounds):
        for name, make in loads.items():
            spy = _profile(args, name) if round_ == 0 and name != "healthz" else None
            s0, c0 = server_cpu_s(args.server_pid), time.process_time()
            n, el, lat = await run_load(base_url, args.clients, args.duration, 100_000, make)
            cpu[name][0] += server_cpu_s(args.server_pid) - s0
            cpu[name][1] += time.process_time() - c0
            cpu[name][2] += n
            _wait(spy)
            best[name] = max(best[name], n / el)
            pooled[name] += lat
    for name in loads:
        res[f"{name}_server_cpu_ms"] = 1e3 * cpu[name][0] / max(1, cpu[name][2])
        res[f"{name}_client_cpu_ms"] = 1e3 * cpu[name][1] / max(1, cpu[name][2])
        res[f"{name}_rps"] = best[name]
        res[f"{name}_p50"] = pct(pooled[name], 0.5)
        res[f"{name}_p99"] = pct(pooled[name], 0.99)
    res["batch_obs"] = 100 * res["batch_rps"]

    # Plans at paper scale: the paper's 5 vehicles placed on the campus, then new horizons.
    compute: list[float] = []
    async with httpx.AsyncClient(base_url=base_url, timeout=TIMEOUT, trust_env=False) as http:
        start_h = int(max(v.seq for v in fleet) * 1e-3 + clock[0]) // int(HORIZON_S) + 1
        for h in range(start_h, start_h + args.horizons):
            t = h * HORIZON_S + 1.0
            for k, v in enumerate(fleet[:PAPER_VEHICLES]):
                body = {
                    "seq": v.next_seq(),
                    "event_time": t,
                    "status": {"node": nodes[(7 * k + h) % len(nodes)], "state": "free", "time": t},
                }
                r = await http.post(f"/v1/vehicles/{v.id}/observations", json=body, headers=v.auth)
                r.raise_for_status()
            plan = (await http.get("/v1/plan")).json()
            assert plan["horizon"] == h, plan
            compute.append(plan["compute_ms"])
        metrics = (await http.get("/metrics")).text
    res["plan_p50_ms"] = statistics.median(compute)
    res["plan_max_ms"] = max(compute)
    total = re.search(r"^hailfleet_planning_seconds_sum (\S+)$", metrics, re.M)
    count = re.search(r"^hailfleet_planning_seconds_count (\S+)$", metrics, re.M)
    if total and count and float(count.group(1)):
        res["plan_metric_mean_ms"] = 1e3 * float(total.group(1)) / float(count.group(1))
    return res


def _cpu_line(res: dict[str, float], name: str) -> None:
    line(
        "  CPU per request: server / client",
        f"{res[f'{name}_server_cpu_ms']:.3f} / {res[f'{name}_client_cpu_ms']:.3f} ms",
        "",
        None,
        None,
    )


def report(res: dict[str, float], args: argparse.Namespace) -> bool:
    ceiling = res["healthz_rps"]
    print(
        f"\nhailfleet ingest benchmark: 1 server process, {args.clients} concurrent keep-alive "
        f"clients, best of {args.rounds} interleaved rounds of {args.duration:g} s, loopback, "
        f"{args.backend}"
    )
    print(f"{'figure':<44} {'value':>26}  {'target':<22} {'ratio':>9}")
    line(
        "GET /healthz (stack ceiling)",
        f"{ceiling:,.0f} req/s",
        "reference",
        None,
        None,
    )
    line(
        "  latency p50 / p99",
        f"{1e3 * res['healthz_p50']:.2f} / {1e3 * res['healthz_p99']:.2f} ms",
        "",
        None,
        None,
    )
    _cpu_line(res, "healthz")
    ratio = res["single_rps"] / ceiling
    ok_single = ratio >= 0.5
    line(
        "POST 1 observation", f"{res['single_rps']:,.0f} req/s", ">= 0.5x healthz", ratio, ok_single
    )
    line(
        "  latency p50 / p99",
        f"{1e3 * res['single_p50']:.2f} / {1e3 * res['single_p99']:.2f} ms",
        "",
        None,
        None,
    )
    _cpu_line(res, "single")
    ratio = res["batch_obs"] / 50_000
    ok_batch = ratio >= 1.0
    line(
        "POST batches of 100 observations",
        f"{res['batch_obs']:,.0f} obs/s",
        ">= 50,000 obs/s",
        ratio,
        ok_batch,
    )
    line(
        "  batches/s, latency p50 / p99",
        f"{res['batch_rps']:,.0f}/s, "
        f"{1e3 * res['batch_p50']:.1f} / {1e3 * res['batch_p99']:.1f} ms",
        "",
        res["batch_rps"] / ceiling,
        None,
    )
    _cpu_line(res, "batch")
    ratio = res["plan_p50_ms"] / 20.0
    ok_plan = res["plan_p50_ms"] <= 20.0  # the median: single plans catch scheduler noise
    line(
        f"plan compute, paper scale ({args.horizons} horizons)",
        f"p50 {res['plan_p50_ms']:.1f}, max {res['plan_max_ms']:.1f} ms",
        "<= 20 ms",
        ratio,
        ok_plan,
    )
    if "plan_metric_mean_ms" in res:
        line(
            "  hailfleet_planning_seconds (mean)",
            f"{res['plan_metric_mean_ms']:.1f} ms",
            "<= 20 ms",
            res["plan_metric_mean_ms"] / 20.0,
            None,
        )
    return ok_single and ok_batch and ok_plan


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--clients", type=int, default=4, help="concurrent clients")
    parser.add_argument("--duration", type=float, default=2.0, help="seconds per round")
    parser.add_argument("--rounds", type=int, default=3, help="interleaved rounds per figure")
    parser.add_argument("--horizons", type=int, default=10, help="plans to force")
    parser.add_argument("--database-url", default=None, help="default: a temporary SQLite file")
    parser.add_argument("--keep-log", action="store_true", help="print the server log")
    parser.add_argument("--py-spy", default=None, help="path of py-spy: profile the server")
    parser.add_argument("--profile-dir", default=".", help="where --py-spy writes flame graphs")
    args = parser.parse_args(argv)
    if not (
        1 <= args.clients <= 64
        and 0.5 <= args.duration <= 60
        and 1 <= args.rounds <= 20
        and 1 <= args.horizons <= 100
    ):
        parser.error("--clients in [1, 64], --duration in [0.5, 60], --rounds in [1, 20], ...")
    with tempfile.TemporaryDirectory(prefix="hailfleet-bench-") as tmp:
        url = args.database_url or f"sqlite:///{Path(tmp) / 'bench.db'}"
        args.backend = url.split(":", 1)[0]
        token = secrets.token_urlsafe(16)
        log = Path(tmp) / "server.log"
        proc, base_url = start_server(url, token, log)
        args.server_pid = proc.pid
        try:
            res = asyncio.run(asyncio.wait_for(bench(base_url, f"Bearer {token}", args), 300))
        finally:
            stop_server(proc)
            if args.keep_log:
                print(log.read_text())
    return 0 if report(res, args) else 1


if __name__ == "__main__":
    raise SystemExit(main())
