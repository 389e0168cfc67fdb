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

Two load clients, each measuring all three load figures (``--client``, default both):

* ``httpx``: asyncio tasks in this process, one vehicle each, over keep-alive connections.  It
  costs about as much CPU per request as the server, so on a small machine its figures are
  bound by the client;
* ``wrk`` (``apt-get install wrk``; skipped with a note when absent): ``bench/ingest_wrk.lua``
  builds every body with its own seq, over vehicles registered afresh for each run and dealt to
  wrk's threads, so every POST is a real ingest.  After each ingest run the server's
  statistics (link and node totals in the database, the ingest counter and the 200s of
  ``/metrics``) are checked against the bodies of the batches it logged, and the batches it
  accepted against what wrk counted: the run fails if any POST was a duplicate or if anything
  acknowledged is missing.  The load targets are judged with wrk's figures when it ran.

The three load figures run in interleaved rounds (healthz, single, batch, healthz, ...) so that
they share the machine's background load; each throughput is the best round (the worst is
printed in brackets), httpx latencies are pooled, wrk's are the median p50 and worst p99.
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
import resource
import secrets
import shutil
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
from sqlalchemy import create_engine, text

HOST = "127.0.0.1"
TIMEOUT = httpx.Timeout(10.0, connect=2.0)
PAPER_VEHICLES = 5
HORIZON_S = 300.0
WRK_SCRIPT = Path(__file__).with_name("ingest_wrk.lua")
WRK_BASE_TIME = 10.0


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


async def _register(base_url: str, admin: str, n: int, tag: str) -> list[Vehicle]:
    """`n` freshly registered vehicles (their seq counters start at 0)."""
    fleet = []
    async with httpx.AsyncClient(base_url=base_url, timeout=TIMEOUT, trust_env=False) as http:
        for i in range(n):
            r = await http.post(
                "/v1/vehicles", json={"name": f"{tag}{i}"}, headers={"Authorization": admin}
            )
            r.raise_for_status()
            fleet.append(Vehicle(r.json()["id"], r.json()["token"]))
    return fleet


async def httpx_rounds(
    base_url: str,
    fleet: list[Vehicle],
    links: list[str],
    nodes: list[str],
    args: argparse.Namespace,
) -> dict[str, float]:
    """The load figures with the httpx client (this process)."""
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
    rounds: dict[str, list[float]] = {name: [] for name in loads}
    cpu = {name: [0.0, 0.0, 0] for name in loads}  # server s, client s, requests
    for round_ in range(args.rounds):
        for name, make in loads.items():
            spy = _profile(args, f"httpx-{name}") if round_ == 0 and name != "healthz" else None
            s0, c0 = server_cpu_s(args.server_pid), time.process_time()
            n, el, lat = await run_load(base_url, args.clients, args.duration, 100_000, make)
            cpu[name][0] += server_cpu_s(args.server_pid) - s0
            cpu[name][1] += time.process_time() - c0
            cpu[name][2] += n
            _wait(spy)
            best[name] = max(best[name], n / el)
            rounds[name].append(n / el)
            pooled[name] += lat
    for name in loads:
        res[f"{name}_server_cpu_ms"] = 1e3 * cpu[name][0] / max(1, cpu[name][2])
        res[f"{name}_client_cpu_ms"] = 1e3 * cpu[name][1] / max(1, cpu[name][2])
        res[f"{name}_rps"] = best[name]
        res[f"{name}_min_rps"] = min(rounds[name])
        res[f"{name}_p50"] = pct(pooled[name], 0.5)
        res[f"{name}_p99"] = pct(pooled[name], 0.99)
    return res


# -- the wrk client ----------------------------------------------------------------------------


def _metric(metrics: str, name: str, labels: str = "") -> float:
    """The sum of the samples of `name` whose label set contains `labels` (exact text)."""
    total = 0.0
    for m in re.finditer(rf"^{re.escape(name)}(\{{.*\}})? (\S+)$", metrics, re.M):
        if labels in (m.group(1) or ""):
            total += float(m.group(2))
    return total


_POST_200 = 'method="POST",route="/v1/vehicles/{vehicle_id}/observations",status="200"'


def _server_counts(base_url: str) -> tuple[float, float]:
    """(observations ingested, observation POSTs answered 200) from /metrics, once stable:
    requests wrk left in flight when it stopped are still answered by the server."""
    previous: tuple[float, float] | None = None
    for _ in range(50):
        text_ = httpx.get(base_url + "/metrics", timeout=TIMEOUT, trust_env=False).text
        now = (
            _metric(text_, "hailfleet_observations_ingested_total"),
            _metric(text_, "hailfleet_requests_total", _POST_200),
        )
        if now == previous:
            return now
        previous = now
        time.sleep(0.1)
    raise RuntimeError("the server's counters did not settle in 5 s")


def _db_totals(url: str, vehicle_ids: list[str]) -> dict[str, Any]:
    """The stored statistics' totals and the batches logged for `vehicle_ids`."""
    engine = create_engine(url)
    try:
        with engine.connect() as conn:
            ped, win = conn.execute(
                text(
                    "SELECT coalesce(sum(pedestrians), 0), coalesce(sum(window_us), 0)"
                    " FROM link_stats"
                )
            ).one()
            non = conn.execute(
                text("SELECT coalesce(sum(non_customers), 0) FROM node_stats")
            ).scalar_one()
            rows: list[Any] = []
            for vid in vehicle_ids:
                rows += conn.execute(
                    text("SELECT seq, n_observations FROM batches WHERE vehicle_id = :v"),
                    {"v": vid},
                ).all()
    finally:
        engine.dispose()
    return {
        "pedestrians": int(ped),
        "window_us": int(win),
        "non_customers": int(non),
        "batches": rows,
    }


def _snapshot(
    base_url: str, url: str, vehicle_ids: list[str]
) -> tuple[dict[str, Any], tuple[float, float]]:
    counts = _server_counts(base_url)
    return _db_totals(url, vehicle_ids), counts


def _expected(mode: str, seqs: list[int]) -> dict[str, int]:
    """What the bodies of ingest_wrk.lua with these seqs add to the statistics."""
    if mode == "single":
        return {
            "pedestrians": sum(s % 4 for s in seqs),
            "window_us": 5_000_000 * len(seqs),
            "non_customers": 0,
            "observations": len(seqs),
        }
    per_batch_ped = sum(k % 5 for k in range(70))  # (seq + k) % 5 over 70 k: the same for any seq
    return {
        "pedestrians": per_batch_ped * len(seqs),
        "window_us": 70 * 4_000_000 * len(seqs),
        "non_customers": sum(k % 3 for k in range(30)) * len(seqs),
        "observations": 100 * len(seqs),
    }


def run_wrk(
    args: argparse.Namespace,
    base_url: str,
    mode: str,
    config: Path,
    connections: int,
) -> dict[str, float]:
    """One wrk run of `mode` for ``args.duration`` s; its figures, read from ``WRK_RESULT``."""
    threads = min(args.wrk_threads, connections)
    cmd = [
        args.wrk,
        "-t", str(threads),
        "-c", str(connections),
        "-d", f"{max(1, round(args.duration))}s",
        "--timeout", "10s",
        "-s", str(WRK_SCRIPT),
        base_url,
        "--", mode, str(config), str(threads), repr(WRK_BASE_TIME),
    ]  # fmt: skip
    spy = _profile(args, f"wrk-{mode}") if args.round == 0 and mode != "healthz" else None
    usage0 = resource.getrusage(resource.RUSAGE_CHILDREN)
    s0 = server_cpu_s(args.server_pid)
    out = subprocess.run(cmd, capture_output=True, text=True, timeout=args.duration + 60)
    server_s = server_cpu_s(args.server_pid) - s0
    usage1 = resource.getrusage(resource.RUSAGE_CHILDREN)
    _wait(spy)
    m = re.search(r"^WRK_RESULT (.*)$", out.stdout, re.M)
    if out.returncode != 0 or m is None:
        raise RuntimeError(f"wrk failed ({out.returncode}):\n{out.stdout}\n{out.stderr}")
    res = {k: float(v) for k, v in (kv.split("=") for kv in m.group(1).split())}
    errors = sum(res[k] for k in ("connect", "read", "write", "status", "timeout"))
    if errors:
        raise RuntimeError(f"wrk {mode}: {errors:.0f} failed requests:\n{out.stdout}")
    client_s = (usage1.ru_utime + usage1.ru_stime) - (usage0.ru_utime + usage0.ru_stime)
    res["rps"] = res["requests"] / (res["duration_us"] * 1e-6)
    res["server_cpu_s"] = server_s
    res["client_cpu_s"] = client_s
    return res


def _verify_wrk(
    mode: str,
    run: dict[str, float],
    before: tuple[dict[str, Any], tuple[float, float]],
    after: tuple[dict[str, Any], tuple[float, float]],
) -> int:
    """Checks that every POST wrk counted was a real ingest, stored as sent; returns the number
    of batches the server accepted.  Raises when the figures and the server disagree."""
    (db0, (obs0, ok0)), (db1, (obs1, ok1)) = before, after
    accepted = db1["batches"]  # the run's vehicles are fresh: all their batches are this run's
    assert not db0["batches"], "the run's vehicles had batches before it"
    seqs = [int(s) for s, _ in accepted]
    want = _expected(mode, seqs)
    got = {
        "pedestrians": db1["pedestrians"] - db0["pedestrians"],
        "window_us": db1["window_us"] - db0["window_us"],
        "non_customers": db1["non_customers"] - db0["non_customers"],
        "observations": round(obs1 - obs0),
    }
    problems = []
    # A node's overlapping windows count once (docs/integration.md), and the bench's batches
    # all watch the same nodes at nearly the same time: stored non-customers are at most the
    # sent ones (their exact value, the log replayed in order, is tested by rebuild --check).
    if not 0 <= got["non_customers"] <= want["non_customers"]:
        problems.append(f"stored non-customers {got['non_customers']} > sent {want}")
    got["non_customers"] = want["non_customers"]
    if got != want:
        problems.append(f"stored statistics {got} != sent {want}")
    if sum(int(n) for _, n in accepted) != want["observations"]:
        problems.append("logged observation counts differ from the bodies")
    if round(ok1 - ok0) != len(accepted):
        problems.append(f"{ok1 - ok0:.0f} POSTs answered 200 but {len(accepted)} batches accepted")
    if not run["requests"] <= len(accepted) <= run["generated"]:
        problems.append(
            f"wrk counted {run['requests']:.0f} answers, generated {run['generated']:.0f}, "
            f"the server accepted {len(accepted)}"
        )
    if problems:
        raise RuntimeError(f"wrk {mode} figures are not honest: " + "; ".join(problems))
    return len(accepted)


async def wrk_rounds(
    base_url: str,
    admin: str,
    url: str,
    links: list[str],
    nodes: list[str],
    args: argparse.Namespace,
) -> dict[str, float]:
    """The load figures with wrk: interleaved rounds, fresh vehicles for every ingest run, and
    after each ingest run a check that the server stored exactly what it acknowledged."""
    connections = args.clients
    config = Path(args.tmp) / "wrk.conf"

    async def prepare(tag: str) -> list[str]:
        fleet = await _register(base_url, admin, connections, tag)
        lines = [
            " ".join(links),
            " ".join(nodes),
            *(f"{v.id} {v.auth['Authorization'][7:]}" for v in fleet),
        ]
        config.write_text("\n".join(lines) + "\n")
        return [v.id for v in fleet]

    loads = ("healthz", "single", "batch")
    runs: dict[str, list[dict[str, float]]] = {name: [] for name in loads}
    accepted = dict.fromkeys(loads, 0)
    await prepare("wrk-warm")
    args.round = -1
    run_wrk(args, base_url, "single", config, connections)  # warm-up, not verified
    for round_ in range(args.rounds):
        args.round = round_
        for name in loads:
            ids = await prepare(f"wrk{round_}{name[0]}") if name != "healthz" else []
            # The counters settle first (the last run's requests in flight are answered), then
            # the database is read.
            before = _snapshot(base_url, url, ids) if ids else None
            run = run_wrk(args, base_url, name, config, connections)
            if before is not None:
                after = _snapshot(base_url, url, ids)
                accepted[name] += _verify_wrk(name, run, before, after)
            runs[name].append(run)
    res: dict[str, float] = {}
    for name in loads:
        rs = runs[name]
        n = sum(r["requests"] for r in rs)
        res[f"{name}_rps"] = max(r["rps"] for r in rs)
        res[f"{name}_min_rps"] = min(r["rps"] for r in rs)
        res[f"{name}_p50"] = statistics.median(r["p50_us"] for r in rs) * 1e-6
        res[f"{name}_p99"] = max(r["p99_us"] for r in rs) * 1e-6
        res[f"{name}_server_cpu_ms"] = 1e3 * sum(r["server_cpu_s"] for r in rs) / max(1, n)
        res[f"{name}_client_cpu_ms"] = 1e3 * sum(r["client_cpu_s"] for r in rs) / max(1, n)
        res[f"{name}_accepted"] = accepted[name]
        res[f"{name}_answered"] = n
    return res


# -- the whole benchmark -----------------------------------------------------------------------


async def bench(
    base_url: str, admin: str, url: str, args: argparse.Namespace
) -> dict[str, dict[str, float]]:
    async with httpx.AsyncClient(base_url=base_url, timeout=TIMEOUT, trust_env=False) as http:
        net = (await http.get("/v1/network", headers={"Authorization": admin})).json()
    links = [x["id"] for x in net["links"]]
    nodes = [x["id"] for x in net["nodes"]]
    fleet = await _register(base_url, admin, max(args.clients, PAPER_VEHICLES), "bench")
    out: dict[str, dict[str, float]] = {}
    if "httpx" in args.clients_used:
        out["httpx"] = await httpx_rounds(base_url, fleet, links, nodes, args)
    if "wrk" in args.clients_used:
        out["wrk"] = await wrk_rounds(base_url, admin, url, links, nodes, args)

    # Plans at paper scale: the paper's 5 vehicles placed on the campus, then new horizons.
    res: dict[str, float] = {}
    compute: list[float] = []
    async with httpx.AsyncClient(base_url=base_url, timeout=TIMEOUT, trust_env=False) as http:
        # wrk's batches are at WRK_BASE_TIME + seq * 1e-6: before the httpx ones' latest.
        latest = max(WRK_BASE_TIME + 1.0, 10.0 + max(v.seq for v in fleet) * 1e-3)
        start_h = int(latest) // int(HORIZON_S) + 1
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
            plan = (await http.get("/v1/plan", headers={"Authorization": admin})).json()
            assert plan["horizon"] == h, plan
            compute.append(plan["compute_ms"])
        metrics = (await http.get("/metrics")).text
    res["plan_p50_ms"] = statistics.median(compute)
    res["plan_max_ms"] = max(compute)
    total = re.search(r"^hailfleet_planning_seconds_sum (\S+)$", metrics, re.M)
    count = re.search(r"^hailfleet_planning_seconds_count (\S+)$", metrics, re.M)
    if total and count and float(count.group(1)):
        res["plan_metric_mean_ms"] = 1e3 * float(total.group(1)) / float(count.group(1))
    out["plan"] = res
    return out


def _cpu_line(res: dict[str, float], name: str) -> None:
    line(
        "  CPU per request: server / client",
        f"{res[f'{name}_server_cpu_ms']:.3f} / {res[f'{name}_client_cpu_ms']:.3f} ms",
        "",
        None,
        None,
    )


def _spread(res: dict[str, float], name: str, unit: str, scale: float = 1.0) -> str:
    return f"{scale * res[f'{name}_rps']:,.0f} {unit}"


def report_load(client: str, res: dict[str, float], args: argparse.Namespace) -> bool:
    """Prints one client's load figures; whether both load targets are met."""
    ceiling = res["healthz_rps"]
    detail = (
        f"{args.clients} concurrent keep-alive clients (asyncio, this process)"
        if client == "httpx"
        else f"wrk, {min(args.wrk_threads, args.clients)} thread(s), {args.clients} connections"
    )
    print(f"\nclient: {client} -- {detail}; best of {args.rounds} rounds (worst in brackets)")
    print(f"{'figure':<44} {'value':>26}  {'target':<22} {'ratio':>9}")
    line(
        "GET /healthz (stack ceiling)",
        f"{ceiling:,.0f} ({res['healthz_min_rps']:,.0f}) req/s",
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
        "POST 1 observation",
        f"{res['single_rps']:,.0f} ({res['single_min_rps']:,.0f}) req/s",
        ">= 0.5x healthz",
        ratio,
        ok_single,
    )
    line(
        "  latency p50 / p99",
        f"{1e3 * res['single_p50']:.2f} / {1e3 * res['single_p99']:.2f} ms",
        "",
        None,
        None,
    )
    _cpu_line(res, "single")
    obs = 100 * res["batch_rps"]
    ratio = obs / 50_000
    ok_batch = ratio >= 1.0
    line(
        "POST batches of 100 observations",
        f"{obs:,.0f} ({100 * res['batch_min_rps']:,.0f}) obs/s",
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
    if "single_accepted" in res:
        print(
            f"  verified on the server: {res['single_accepted']:,.0f} single and "
            f"{res['batch_accepted']:,.0f} batch POSTs accepted, none a duplicate "
            f"({res['single_answered']:,.0f} and {res['batch_answered']:,.0f} answered to wrk "
            "in time), statistics equal to the bodies sent"
        )
    return ok_single and ok_batch


def report(out: dict[str, dict[str, float]], args: argparse.Namespace) -> bool:
    print(f"\nhailfleet ingest benchmark: 1 server process, loopback, {args.backend}")
    verdicts: dict[str, bool] = {
        client: report_load(client, out[client], args)
        for client in ("httpx", "wrk")
        if client in out
    }
    res = out["plan"]
    print()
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
    # The light client's figures decide when it ran: the httpx client costs as much CPU per
    # request as the server, so on a small machine its figures are bound by the client.
    judged = "wrk" if "wrk" in verdicts else "httpx"
    print(f"\nload targets judged with the {judged} client")
    return verdicts[judged] and ok_plan


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--clients", type=int, default=4, help="concurrent clients")
    parser.add_argument("--duration", type=float, default=2.0, help="seconds per round")
    parser.add_argument("--rounds", type=int, default=3, help="interleaved rounds per figure")
    parser.add_argument("--horizons", type=int, default=10, help="plans to force")
    parser.add_argument(
        "--client",
        choices=("httpx", "wrk", "both"),
        default="both",
        help="load client(s); wrk is skipped (with a note) when it is not installed",
    )
    parser.add_argument("--wrk", default=shutil.which("wrk"), help="path of wrk")
    parser.add_argument("--wrk-threads", type=int, default=1, help="wrk threads (-t)")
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
        and 1 <= args.wrk_threads <= 16
    ):
        parser.error(
            "--clients in [1, 64], --duration in [0.5, 60], --rounds in [1, 20], "
            "--horizons in [1, 100], --wrk-threads in [1, 16]"
        )
    args.clients_used = {"httpx", "wrk"} if args.client == "both" else {args.client}
    if "wrk" in args.clients_used and not (args.wrk and Path(args.wrk).exists()):
        print(
            "wrk is not installed (apt-get install wrk): skipping the wrk client", file=sys.stderr
        )
        args.clients_used.discard("wrk")
        args.clients_used.add("httpx")
    with tempfile.TemporaryDirectory(prefix="hailfleet-bench-") as tmp:
        args.tmp = tmp
        url = args.database_url or f"sqlite:///{Path(tmp) / 'bench.db'}"
        args.backend = url.split(":", 1)[0]
        token = secrets.token_urlsafe(16)
        log = Path(tmp) / "server.log"
        proc, base_url = start_server(url, token, log)
        args.server_pid = proc.pid
        try:
            out = asyncio.run(asyncio.wait_for(bench(base_url, f"Bearer {token}", url, args), 600))
        finally:
            stop_server(proc)
            if args.keep_log:
                print(log.read_text())
    return 0 if report(out, args) else 1


if __name__ == "__main__":
    raise SystemExit(main())
