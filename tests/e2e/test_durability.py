"""Durability: a real ``hailfleet serve`` process is SIGKILLed while batches are in flight.

After a restart on the same database every acknowledged batch is in the event log exactly once,
batches that committed without their acknowledgement are there whole (never partially), the
statistics are exactly the sums of the logged batches and equal the rebuild from the log, and
retrying every unacknowledged batch now succeeds (as a duplicate if it had committed).

The kill moment is random; the seed is printed (and can be fixed with HAILFLEET_E2E_SEED).

A process SIGKILLed mid-plan leaves its claim "computing": its lock dies with it, so the
claim is taken over at once, by a live replica that was waiting for the plan and by a service
restarted after the kill alike.
"""

from __future__ import annotations

import multiprocessing
import os
import random
import socket
import threading
import time
from multiprocessing.synchronize import Event
from pathlib import Path
from typing import Any

import httpx
import pytest

from app.db import create_db_engine, create_session_factory
from app.observations.rebuild import rebuild
from app.store.log import LogStore
from app.store.sql import SqlStores
from tests.conftest import ADMIN, make_settings
from tests.e2e.server import Server, Totals, logged_batches, random_batch, stored_totals
from tests.observations.reference import log_totals

VEHICLES = 6
ROUNDS = 2  # kill, restart, verify; twice
BUDGET_S = 55.0
TIMEOUT = httpx.Timeout(10.0, connect=2.0)

Key = tuple[str, int]


class Stream:
    """One client thread per vehicle posting consecutive batches until the server goes away."""

    def __init__(
        self,
        url: str,
        fleet: list[tuple[str, dict[str, str]]],
        links: list[str],
        nodes: list[str],
        next_seq: dict[str, int],
        seed: int,
    ) -> None:
        self.url, self.fleet, self.links, self.nodes = url, fleet, links, nodes
        self.next_seq = next_seq
        self.seed = seed
        self.lock = threading.Lock()
        self.sent: dict[Key, dict[str, Any]] = {}
        self.acked: set[Key] = set()
        self.unacked: set[Key] = set()
        self.in_flight = 0
        self.failures: list[str] = []
        self.stop = threading.Event()
        self.threads = [
            threading.Thread(target=self._run, args=(vid, auth, i), daemon=True)
            for i, (vid, auth) in enumerate(fleet)
        ]

    def start(self) -> None:
        for t in self.threads:
            t.start()

    def join(self, timeout: float) -> None:
        deadline = time.monotonic() + timeout
        for t in self.threads:
            t.join(max(0.0, deadline - time.monotonic()))
        assert not any(t.is_alive() for t in self.threads), "client threads did not stop"

    def _run(self, vid: str, auth: dict[str, str], i: int) -> None:
        rng = random.Random(self.seed * 1000 + i)
        with httpx.Client(base_url=self.url, timeout=TIMEOUT, trust_env=False) as http:
            while not self.stop.is_set():
                seq = self.next_seq[vid]
                body = random_batch(rng, seq, 10.0 + seq, self.links, self.nodes, max_items=20)
                key = (vid, seq)
                with self.lock:
                    self.sent[key] = body
                    self.in_flight += 1
                try:
                    r = http.post(f"/v1/vehicles/{vid}/observations", json=body, headers=auth)
                except httpx.TransportError:
                    with self.lock:
                        self.unacked.add(key)
                    return  # the server is gone
                finally:
                    with self.lock:
                        self.in_flight -= 1
                with self.lock:
                    if r.status_code == 200 and r.json()["duplicate"] is False:
                        self.acked.add(key)
                        self.next_seq[vid] = seq + 1
                    else:
                        self.failures.append(f"{key}: {r.status_code} {r.text[:200]}")
                        return


def _register(srv: Server, n: int) -> tuple[list[tuple[str, dict[str, str]]], list[str], list[str]]:
    with httpx.Client(base_url=srv.url, timeout=TIMEOUT, trust_env=False) as http:
        net = http.get("/v1/network", headers=srv.admin).json()
        fleet = []
        for i in range(n):
            r = http.post("/v1/vehicles", json={"name": f"d{i}"}, headers=srv.admin)
            assert r.status_code == 201, r.text
            fleet.append((r.json()["id"], {"Authorization": f"Bearer {r.json()['token']}"}))
    return fleet, [x["id"] for x in net["links"]], [x["id"] for x in net["nodes"]]


def _rebuild_differences(url: str) -> tuple[int, list[str]]:
    settings = make_settings(url)
    engine = create_db_engine(url)
    try:
        with create_session_factory(engine).begin() as session:
            result = rebuild(LogStore(session, settings.route_links), settings.horizon_s, fix=False)
        return result.batches, result.differences
    finally:
        engine.dispose()


def _expected(bodies: dict[Key, dict[str, Any]], keys: set[Key], url: str) -> Totals:
    """The sums of the batches `keys` as sent; node non-customers as the log replays them (a
    node's overlapping windows count once, in the order the batches were applied)."""
    out = Totals()
    for key in keys:
        out.add({**bodies[key], "node_observations": []})
    replayed = log_totals(url)[0]
    out.non_customers, out.node_window_us = replayed.non_customers, replayed.node_window_us
    return out


def test_sigkill_mid_stream_loses_no_acknowledged_batch(database_url: str, tmp_path: Path) -> None:
    began = time.monotonic()
    seed = int(os.environ.get("HAILFLEET_E2E_SEED", random.randrange(2**31)))
    print(f"HAILFLEET_E2E_SEED={seed}")
    rng = random.Random(seed)
    srv = Server(database_url, ADMIN, log_dir=tmp_path)
    try:
        srv.start()
        fleet, links, nodes = _register(srv, VEHICLES)
        next_seq = {vid: 1 for vid, _ in fleet}
        sent: dict[Key, dict[str, Any]] = {}
        accepted: set[Key] = set()  # acknowledged, or found committed after a restart
        for round_ in range(ROUNDS):
            stream = Stream(srv.url, fleet, links, nodes, next_seq, seed + round_)
            stream.start()
            # A random moment mid-stream, with at least one request in flight.
            want = rng.randint(10, 120)
            deadline = time.monotonic() + 15.0
            while len(stream.acked) < want and time.monotonic() < deadline:
                time.sleep(0.002)
            while stream.in_flight == 0 and time.monotonic() < deadline:
                time.sleep(0.0005)
            time.sleep(rng.uniform(0.0, 0.004))
            in_flight = stream.in_flight
            srv.kill()
            stream.join(20.0)
            assert stream.failures == [], stream.failures[:5]
            assert stream.acked, "nothing was acknowledged before the kill"
            assert in_flight > 0 and stream.unacked, "no request was in flight at the kill"
            sent.update(stream.sent)

            srv.start()  # the same database, a new process
            log = logged_batches(database_url)
            assert all(n == 1 for n, _body in log.values()), "a batch is logged twice"
            missing = (accepted | stream.acked) - set(log)
            assert not missing, f"acknowledged batches lost: {sorted(missing)[:5]}"
            assert set(log) <= set(sent), "the log holds batches nobody sent"
            for key, (_n, body) in log.items():
                assert body == sent[key], f"{key} is not logged as sent"
            committed_unacked = set(log) & stream.unacked
            print(
                f"round {round_}: killed after {len(stream.acked)} acks with {in_flight} in "
                f"flight; {len(committed_unacked)} of {len(stream.unacked)} unacknowledged "
                f"batches had committed"
            )
            # Whole batches only: the statistics are exactly the sums of the logged batches.
            assert stored_totals(database_url) == _expected(sent, set(log), database_url)
            batches, differences = _rebuild_differences(database_url)
            assert differences == [] and batches == len(log)

            # Retrying every unacknowledged batch now works, and counts it once.
            vehicles = dict(fleet)
            with httpx.Client(base_url=srv.url, timeout=TIMEOUT, trust_env=False) as http:
                for key in sorted(stream.unacked):
                    vid, seq = key
                    url = f"/v1/vehicles/{vid}/observations"
                    for _attempt in range(2):
                        r = http.post(url, json=sent[key], headers=vehicles[vid])
                        assert r.status_code == 200, r.text
                        assert r.json()["duplicate"] is (_attempt == 1 or key in log)
                    next_seq[vid] = max(next_seq[vid], seq + 1)
            accepted |= set(log) | stream.unacked
            assert stored_totals(database_url) == _expected(sent, accepted, database_url)
            batches, differences = _rebuild_differences(database_url)
            assert differences == [] and batches == len(accepted)

        # The restarted service keeps accepting new batches after all that.
        vid, auth = fleet[0]
        body = random_batch(rng, next_seq[vid], 10.0 + next_seq[vid], links, nodes)
        r = httpx.post(
            f"{srv.url}/v1/vehicles/{vid}/observations", json=body, headers=auth, timeout=TIMEOUT
        )
        assert r.status_code == 200 and r.json()["duplicate"] is False
    finally:
        srv.kill()
    elapsed = time.monotonic() - began
    assert elapsed < BUDGET_S, f"took {elapsed:.1f} s"


# -- a SIGKILL mid-plan ---------------------------------------------------------------------

TAKEN_OVER_S = 2.0
"""The issue's bound on the first answers once the claimer is dead: the request's whole round
trip, less the time the plan itself took to compute (which the service reports, from its
inputs read, the writer's lock held: a wait for a connection or a lock is not subtracted).  What
is bounded is the takeover: a claimer found gone at once, not after a timeout.  The computation is
not: alone it takes 30 ms on this machine and 0.39 s beside a parallel run of the heaviest
tests; two full runs here answered 3.4 and 4.2 s after the SIGKILL, before the test told the
two apart."""


def _computing_s(http: httpx.Client) -> float:
    """How long the current plan took to compute, as the service measured it."""
    r = http.get("/v1/plan")
    assert r.status_code == 200, r.text
    return float(r.json()["compute_ms"]) / 1e3


def _claim_and_compute_forever(url: str, horizon: int, claimed: Event) -> None:
    """What a worker does when it claims a plan (``Dispatcher._ensure_plan``: the plan's lock,
    then the claim, committed), then "computing" until it is killed."""
    stores = SqlStores.connect(url, route_links=5)
    with stores.read() as store:
        network_id, _net = store.current_network()
    with stores.plan_lock(network_id, horizon) as held:
        assert held, "another worker holds the plan's lock"
        owner = f"{socket.gethostname()}:{os.getpid()}"
        with stores.write() as store:
            assert store.claim_plan(
                network_id, horizon, "pooled_served", None, by=owner, now=time.time()
            )
        claimed.set()
        time.sleep(600)


def _claimer(url: str, horizon: int) -> multiprocessing.process.BaseProcess:
    """A process that has claimed the horizon's plan and is computing it (until killed)."""
    ctx = multiprocessing.get_context("spawn")
    claimed = ctx.Event()
    process = ctx.Process(target=_claim_and_compute_forever, args=(url, horizon, claimed))
    process.start()
    if not claimed.wait(60.0):
        process.kill()
        raise AssertionError("the claimer did not claim the plan")
    return process


def _report(http: httpx.Client, vid: str, auth: dict[str, str], seq: int, t: float) -> None:
    node = http.get("/v1/network").json()["nodes"][0]["id"]
    body = {"seq": seq, "event_time": t, "status": {"node": node, "state": "free", "time": t}}
    r = http.post(f"/v1/vehicles/{vid}/observations", json=body, headers=auth)
    assert r.status_code == 200, r.text


def _timed_get(http: httpx.Client, path: str, auth: dict[str, str]) -> tuple[float, Any]:
    start = time.monotonic()
    r = http.get(path, headers=auth)
    assert r.status_code == 200, r.text
    return time.monotonic() - start, r.json()


@pytest.mark.timeout(180)
def test_a_claim_left_by_a_process_killed_mid_plan_is_taken_over_at_once(
    database_url: str, tmp_path: Path
) -> None:
    srv = Server(database_url, ADMIN, log_dir=tmp_path)
    try:
        srv.start()
        fleet, _links, _nodes = _register(srv, 1)
        ((vid, auth),) = fleet
        http = httpx.Client(base_url=srv.url, timeout=TIMEOUT, trust_env=False, headers=srv.admin)
        _report(http, vid, auth, 1, 5.0)

        # A replica that waits for the plan of a worker killed mid-plan: it waits while the
        # claimer lives (and lets batches through meanwhile), and answers at once after.
        claimer = _claimer(database_url, 0)
        answers: list[tuple[float, Any]] = []
        waiter = threading.Thread(
            target=lambda: answers.append(_timed_get(http, f"/v1/vehicles/{vid}/assignment", auth)),
            daemon=True,
        )
        waiter.start()
        time.sleep(0.5)
        _report(http, vid, auth, 2, 6.0)
        assert not answers, "the assignment was answered while the plan was being computed"
        killed = time.monotonic()
        claimer.kill()
        claimer.join(10.0)
        waiter.join(TAKEN_OVER_S + 10.0)
        after_kill = time.monotonic() - killed
        assert answers and answers[0][1]["horizon"] == 0
        computing = _computing_s(http)
        print(
            f"waiting replica: answered {after_kill:.2f} s after the claimer's SIGKILL, "
            f"{computing:.2f} s of it computing the plan"
        )
        assert computing <= after_kill and after_kill - computing < TAKEN_OVER_S, srv.log_tail()

        # The service and the claimer of the next horizon both die: once restarted, the
        # service's first answers take the claim over at once.
        _report(http, vid, auth, 3, 305.0)
        http.close()
        srv.kill()
        claimer = _claimer(database_url, 1)
        claimer.kill()
        claimer.join(10.0)
        srv.start()
        with httpx.Client(base_url=srv.url, timeout=TIMEOUT, trust_env=False) as http:
            took, order = _timed_get(http, f"/v1/vehicles/{vid}/assignment", auth)
            took_plan, plan = _timed_get(http, "/v1/plan", srv.admin)
        computing = plan["compute_ms"] / 1e3
        print(
            f"after the restart: the assignment in {took:.2f} s ({computing:.2f} s of it "
            f"computing the plan), the plan in {took_plan:.2f} s"
        )
        assert order["horizon"] == 1 and plan["horizon"] == 1
        assert computing <= took and took - computing < TAKEN_OVER_S, srv.log_tail()
        assert took_plan < TAKEN_OVER_S
    finally:
        srv.kill()
