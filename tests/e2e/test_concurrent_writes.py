"""Concurrency: a real ``hailfleet serve`` process answers a burst of concurrent writes.

More requests that take the writer connection than the server has worker threads (60
registrations, observation batches, assignment and plan reads that may plan and assign) are
released at once from client threads.  Every one must succeed.  Before the write gate, requests
that held the writer connection waited for a worker thread to finish while every thread waited
for that connection, until the pool timed out with a 500.

The per-request timeout is a hang detector, not a performance bound.
"""

from __future__ import annotations

import random
import threading
from collections.abc import Callable
from pathlib import Path
from typing import Any

import httpx

from tests.conftest import ADMIN
from tests.e2e.server import Server, random_batch
from tests.e2e.test_durability import _register

REGISTRATIONS = 60
FLEET = 10
BATCHES_PER_VEHICLE = 3
ASSIGNMENT_READS_PER_VEHICLE = 2
PLAN_READS = 4
HANG_S = 20.0
"""No single request may take longer than this (a hang detector: the old deadlock waited 30 s)."""
TIMEOUT = httpx.Timeout(HANG_S, connect=5.0)

Job = Callable[[httpx.Client], httpx.Response]


def _jobs(
    srv: Server, fleet: list[tuple[str, dict[str, str]]], links: list[str], nodes: list[str]
) -> list[tuple[str, Job]]:
    rng = random.Random(20170101)
    jobs: list[tuple[str, Job]] = []

    def register(name: str) -> Job:
        return lambda http: http.post("/v1/vehicles", json={"name": name}, headers=srv.admin)

    def post(vid: str, auth: dict[str, str], body: dict[str, Any]) -> Job:
        return lambda http: http.post(f"/v1/vehicles/{vid}/observations", json=body, headers=auth)

    def get(path: str, auth: dict[str, str] | None = None) -> Job:
        return lambda http: http.get(path, headers=auth)

    jobs += [(f"register {i}", register(f"burst-{i}")) for i in range(REGISTRATIONS)]
    for vid, auth in fleet:
        for seq in range(1, BATCHES_PER_VEHICLE + 1):
            body = random_batch(rng, seq, 10.0 * seq, links, nodes)
            # Every batch places its vehicle: the fleet changes, so assignment reads reassign.
            body["status"] = {"node": rng.choice(nodes), "state": "free", "time": 10.0 * seq}
            jobs.append((f"batch {vid}/{seq}", post(vid, auth, body)))
        for _ in range(ASSIGNMENT_READS_PER_VEHICLE):
            jobs.append((f"assignment {vid}", get(f"/v1/vehicles/{vid}/assignment", auth)))
    jobs += [(f"plan {i}", get("/v1/plan", srv.admin)) for i in range(PLAN_READS)]
    rng.shuffle(jobs)
    return jobs


def _burst(url: str, jobs: list[tuple[str, Job]]) -> list[str]:
    """Run every job in its own thread, all released together; the failures, described."""
    barrier = threading.Barrier(len(jobs))
    failures: list[str] = []
    lock = threading.Lock()

    def run(name: str, job: Job) -> None:
        with httpx.Client(base_url=url, timeout=TIMEOUT, trust_env=False) as http:
            barrier.wait(timeout=HANG_S)
            try:
                r = job(http)
            except httpx.HTTPError as exc:
                outcome = f"{name}: {type(exc).__name__} {exc}"
            else:
                outcome = "" if r.is_success else f"{name}: {r.status_code} {r.text[:160]}"
        if outcome:
            with lock:
                failures.append(outcome)

    threads = [threading.Thread(target=run, args=job, daemon=True) for job in jobs]
    for t in threads:
        t.start()
    for t in threads:
        t.join(3 * HANG_S)
    assert not any(t.is_alive() for t in threads), "client threads did not finish"
    return failures


def test_a_burst_of_concurrent_writes_all_succeed(database_url: str, tmp_path: Path) -> None:
    with Server(database_url, ADMIN, log_dir=tmp_path) as srv:
        fleet, links, nodes = _register(srv, FLEET)
        jobs = _jobs(srv, fleet, links, nodes)
        assert len(jobs) > 100  # well over the server's 40 worker threads
        failures = _burst(srv.url, jobs)
        assert failures == [], (
            f"{len(failures)} of {len(jobs)} requests failed: {failures[:5]}\n{srv.log_tail()}"
        )
        with httpx.Client(base_url=srv.url, timeout=TIMEOUT, trust_env=False) as http:
            vehicles = http.get("/v1/vehicles", headers=srv.admin).json()
            assert len(vehicles) == FLEET + REGISTRATIONS
            assert all(v["node"] is not None for v in vehicles if v["name"].startswith("f"))
            for vid, auth in fleet:
                r = http.get(f"/v1/vehicles/{vid}/assignment", headers=auth)
                assert r.status_code == 200, r.text
