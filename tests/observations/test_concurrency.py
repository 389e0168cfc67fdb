"""Concurrent clients lose no update: a real ``hailfleet serve`` process, many vehicles posting at
once to the SAME links and nodes, on SQLite and PostgreSQL.  The stored sufficient statistics
must be the exact sums (node windows: counted against the watermarks in log order, which must
be the order they were applied in); no request may fail with a 5xx; concurrent retries of one
batch count once; and ``rebuild --check`` run while the writes go on sees a consistent
snapshot."""

from __future__ import annotations

import random
import threading
from collections import Counter
from pathlib import Path
from typing import Any

import httpx
import pytest

from app import cli
from tests.conftest import ADMIN
from tests.e2e.server import Server, Totals, logged_batches, stored_totals
from tests.observations.reference import log_totals, stored_watermarks

VEHICLES = 6
BATCHES = 30
TIMEOUT = httpx.Timeout(30.0, connect=5.0)


def _batch(rng: random.Random, seq: int, links: list[str], nodes: list[str]) -> dict[str, Any]:
    t = float(seq)
    return {
        "seq": seq,
        "event_time": t,
        # Every batch touches the same hot links and nodes (and the same hail counter row).
        "link_counts": [
            {"link": link, "pedestrians": rng.randint(0, 5), "window_s": 2.5, "time": t}
            for link in links[:4]
        ]
        + [{"link": rng.choice(links), "pedestrians": 1, "window_s": 0.125, "time": t}],
        # The same hot nodes too, with overlapping windows of several lengths: what each counts
        # depends on the order they are applied in.
        "node_observations": [
            {
                "node": node,
                "non_customers": rng.randint(0, 9),
                "window_s": rng.choice((0.5, 1.5, 10.0)),
                "time": t,
            }
            for node in nodes[:3]
        ],
        "pickups": [{"node": nodes[0], "time": t}],
        "status": {"node": rng.choice(nodes), "state": "free", "time": t},
    }


@pytest.mark.parametrize("half_life", [None, "300"], ids=["static", "forgetting"])
def test_concurrent_vehicles_lose_no_update(
    database_url: str, tmp_path: Path, monkeypatch: pytest.MonkeyPatch, half_life: str | None
) -> None:
    """With forgetting on, its sums too are what the log replays to (``rebuild --check``)."""
    env = {} if half_life is None else {"HAILFLEET_HALF_LIFE_S": half_life}
    for name, value in env.items():
        monkeypatch.setenv(name, value)
    with (
        Server(database_url, ADMIN, log_dir=tmp_path, env=env) as srv,
        httpx.Client(
            base_url=srv.url, timeout=TIMEOUT, trust_env=False, headers=srv.admin
        ) as http,  # reads as the admin; every vehicle's write names its own token
    ):
        net = http.get("/v1/network").json()
        nodes = [n["id"] for n in net["nodes"]]
        links = [link["id"] for link in net["links"]]
        fleet = []
        for i in range(VEHICLES):
            r = http.post("/v1/vehicles", json={"name": f"c{i}"}, headers=srv.admin)
            assert r.status_code == 201, r.text
            fleet.append((r.json()["id"], {"Authorization": f"Bearer {r.json()['token']}"}))

        rng = random.Random(99)
        plans = {
            vid: [_batch(rng, s, links, nodes) for s in range(1, BATCHES + 1)] for vid, _ in fleet
        }
        statuses: Counter[int] = Counter()
        acks: dict[tuple[str, int], list[bool]] = {}
        errors: list[str] = []
        lock = threading.Lock()
        start = threading.Barrier(2 * VEHICLES + 1, timeout=30)

        def client(vid: str, auth: dict[str, str], order: list[dict[str, Any]]) -> None:
            try:
                with httpx.Client(base_url=srv.url, timeout=TIMEOUT, trust_env=False) as c:
                    start.wait()
                    for body in order:
                        r = c.post(f"/v1/vehicles/{vid}/observations", json=body, headers=auth)
                        with lock:
                            statuses[r.status_code] += 1
                            if r.status_code == 200:
                                acks.setdefault((vid, body["seq"]), []).append(
                                    r.json()["duplicate"]
                                )
                            else:
                                errors.append(f"{vid} seq {body['seq']}: {r.status_code} {r.text}")
            except Exception as exc:  # reported below; a thread must not die silently
                with lock:
                    errors.append(f"{vid}: {exc!r}")

        threads = []
        for vid, auth in fleet:
            # Two clients per vehicle send the same batches (one of them shuffled): concurrent
            # retries of one (vehicle, seq) must be counted exactly once.
            order = plans[vid]
            shuffled = order[:]
            random.Random(vid).shuffle(shuffled)
            threads += [
                threading.Thread(target=client, args=(vid, auth, order), daemon=True),
                threading.Thread(target=client, args=(vid, auth, shuffled), daemon=True),
            ]
        for t in threads:
            t.start()
        start.wait()
        # While the writes go on: the check must see one consistent snapshot.
        monkeypatch.setenv("HAILFLEET_DATABASE_URL", database_url)
        checks: list[int] = []
        while any(t.is_alive() for t in threads) and len(checks) < 20:
            checks.append(cli.main(["db", "rebuild", "--check"]))
            # Reads run alongside the writes, too.
            assert http.get("/v1/posteriors/links").status_code == 200
        for t in threads:
            t.join(60)
        assert not any(t.is_alive() for t in threads), "clients did not finish in time"
        assert errors == [], errors[:5]
        assert statuses == Counter({200: 2 * VEHICLES * BATCHES})
        assert checks and all(c == 0 for c in checks), checks

        # Every batch: accepted exactly once, acknowledged as a duplicate the other time.
        assert len(acks) == VEHICLES * BATCHES
        assert all(sorted(dups) == [False, True] for dups in acks.values()), acks

        summed = Totals()
        for order in plans.values():
            for body in order:
                summed.add(body)
        # Links, pickups and hails: the exact sums.  Node windows: the log replayed in id order
        # (one order of application among many: the watermarks make them count differently).
        expected, marks = log_totals(database_url)
        stored = stored_totals(database_url)
        assert stored == expected
        assert stored_watermarks(database_url) == marks
        for name in ("pedestrians", "window_us", "customers", "hails"):
            assert getattr(stored.clean(), name) == getattr(summed.clean(), name), name
        # Co-located shuttles: the hot nodes count far fewer than the sums of the reports.  (One
        # node may count 0: when the first window applied there is the latest one, which may
        # have seen nobody, it counts alone.)
        for node in nodes[:3]:
            assert stored.non_customers[node] < summed.non_customers[node] / 2
        assert sum(stored.non_customers[node] for node in nodes[:3]) > 0
        assert marks == dict.fromkeys(nodes[:3], BATCHES * 1_000_000)
        log = logged_batches(database_url)
        assert len(log) == VEHICLES * BATCHES and all(n == 1 for n, _ in log.values())

        # Each vehicle ends in the state of its latest report, whatever order they arrived in.
        shown = {v["id"]: v for v in http.get("/v1/vehicles").json()}
        for vid, _auth in fleet:
            last = plans[vid][-1]["status"]
            assert (shown[vid]["state_time"], shown[vid]["node"]) == (last["time"], last["node"])

        node = next(p for p in http.get("/v1/posteriors/nodes").json() if p["node"] == nodes[0])
        if half_life is None:
            assert node["customers"] == VEHICLES * BATCHES
        else:  # 30 s of pickups, a half-life of 300 s: the oldest weigh 2^-0.1 less
            assert 0.9 * VEHICLES * BATCHES < node["customers"] < VEHICLES * BATCHES
        assert http.get("/v1/counters").json() == [
            {"node": nodes[0], "horizon": 0, "served": VEHICLES * BATCHES}
        ]
    assert cli.main(["db", "rebuild", "--check"]) == 0
