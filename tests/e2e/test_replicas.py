"""Replicas on one database: started at the same instant on a new database they all come up
(the migrations run under a lock, the later starter finds them done) and the default network
is loaded once; a horizon's plan is computed once across them; and the repository's
``docker-compose.yml`` runs two of them on PostgreSQL 16 behind nginx."""

from __future__ import annotations

import asyncio
import json
import multiprocessing
import os
import threading
import time
from collections.abc import Callable, Iterator
from multiprocessing.queues import Queue
from multiprocessing.synchronize import Barrier
from pathlib import Path
from typing import Any

import httpx
import pytest
from sqlalchemy import create_engine, func, select, text
from websockets.sync.client import ClientConnection, connect

from app.models import NetworkRecord, PlanRecord, ServiceState
from tests.conftest import ADMIN, PG_ENV, scratch_postgres
from tests.e2e.server import Server

ROOT = Path(__file__).resolve().parents[2]
REPLICAS = 3
TIMEOUT = httpx.Timeout(30.0, connect=5.0)


def _empty(kind: str, tmp_path: Path) -> Iterator[str]:
    """The URL of a new database with nothing in it (not migrated)."""
    if kind == "sqlite":
        yield f"sqlite:///{tmp_path / 'replicas.db'}"
        return
    base = os.environ.get(PG_ENV)
    if not base:
        pytest.skip(f"{PG_ENV} is not set")
    yield from scratch_postgres(base, "hailfleet_replicas")


@pytest.fixture(params=["sqlite", "postgres"])
def empty_url(request: pytest.FixtureRequest, tmp_path: Path) -> Iterator[str]:
    """A new, empty database, once per backend."""
    yield from _empty(request.param, tmp_path)


@pytest.fixture
def empty_postgres_url(tmp_path: Path) -> Iterator[str]:
    """A new, empty PostgreSQL database (skipped without one)."""
    yield from _empty("postgres", tmp_path)


def _count(url: str, *tables: Any) -> list[int]:
    engine = create_engine(url)
    try:
        with engine.connect() as conn:
            return [conn.execute(select(func.count()).select_from(t)).scalar_one() for t in tables]
    finally:
        engine.dispose()


def _start_replica(url: str, barrier: Barrier, errors: Queue[str]) -> None:
    """What ``hailfleet serve`` does before it answers (the app's start-up: migrations, the
    default network, the forgetting sums), released at the same instant as the others."""
    from app.main import create_app
    from app.settings import Settings

    app = create_app(Settings(database_url=url, admin_token=ADMIN))

    async def start_up() -> None:
        async with app.router.lifespan_context(app):
            pass

    barrier.wait(120.0)
    try:
        asyncio.run(start_up())
    except BaseException as error:
        errors.put(f"{type(error).__name__}: {error}"[:400])
        raise


@pytest.mark.timeout(240)
def test_replicas_started_at_the_same_instant_all_come_up_with_one_network(
    empty_url: str,
) -> None:
    ctx = multiprocessing.get_context("spawn")
    barrier = ctx.Barrier(REPLICAS)
    errors: Queue[str] = ctx.Queue()
    replicas = [
        ctx.Process(target=_start_replica, args=(empty_url, barrier, errors))
        for _ in range(REPLICAS)
    ]
    for p in replicas:
        p.start()
    for p in replicas:
        p.join(180.0)
    alive = [p for p in replicas if p.is_alive()]
    for p in alive:
        p.kill()
    failures = []
    while not errors.empty():
        failures.append(errors.get())
    assert not alive, "a replica's start-up did not finish"
    assert [p.exitcode for p in replicas] == [0] * REPLICAS, failures
    assert _count(empty_url, NetworkRecord, ServiceState) == [1, 1]
    engine = create_engine(empty_url)
    with engine.connect() as conn:
        versions = conn.execute(text("SELECT version_num FROM alembic_version")).scalars().all()
    engine.dispose()
    assert versions == ["0008"]


def _metric(srv: Server, name: str) -> float:
    r = httpx.get(srv.url + "/metrics", timeout=TIMEOUT, trust_env=False)
    for line in r.text.splitlines():
        if line.startswith(name + " "):
            return float(line.split()[-1])
    return 0.0


@pytest.mark.timeout(240)
def test_two_served_replicas_share_one_postgres_database(
    empty_postgres_url: str, tmp_path: Path
) -> None:
    """Two real ``hailfleet serve`` processes started together on a new database: both come
    up, one network is loaded, either answers for the vehicles the other registered, and the
    plan that reads on both ask for at once is computed once."""
    url = empty_postgres_url
    servers = [Server(url, ADMIN, log_dir=tmp_path / f"replica-{i}") for i in range(2)]
    for srv in servers:
        srv.log_dir.mkdir()
    failures: list[str] = []

    def start(srv: Server) -> None:
        try:
            srv.start()
        except Exception as error:
            failures.append(str(error))

    threads = [threading.Thread(target=start, args=(srv,)) for srv in servers]
    try:
        for t in threads:
            t.start()
        for t in threads:
            t.join(120.0)
        assert failures == [] and all(srv.process is not None for srv in servers), failures
        assert _count(url, NetworkRecord) == [1]

        a = servers[0]
        with httpx.Client(base_url=a.url, timeout=TIMEOUT, trust_env=False) as http:
            r = http.post("/v1/vehicles", json={"name": "shared"}, headers=a.admin)
            assert r.status_code == 201, r.text
            vid, auth = r.json()["id"], {"Authorization": f"Bearer {r.json()['token']}"}
            node = http.get("/v1/network", headers=a.admin).json()["nodes"][2]["id"]
            status = {"node": node, "state": "free", "time": 5.0}
            body = {"seq": 1, "event_time": 5.0, "status": status}
            r = http.post(f"/v1/vehicles/{vid}/observations", json=body, headers=auth)
            assert r.status_code == 200, r.text

        barrier = threading.Barrier(8)
        plans: list[Any] = []

        def read_plan(srv: Server) -> None:
            with httpx.Client(base_url=srv.url, timeout=TIMEOUT, trust_env=False) as http:
                barrier.wait(30.0)
                r = http.get("/v1/plan", headers=srv.admin)
                plans.append((r.status_code, r.json()))

        readers = [threading.Thread(target=read_plan, args=(srv,)) for srv in servers * 4]
        for t in readers:
            t.start()
        for t in readers:
            t.join(60.0)
        assert len(plans) == 8 and all(code == 200 for code, _ in plans), plans
        assert len({(p["horizon"], str(p["vehicles"])) for _, p in plans}) == 1
        made = sum(_metric(srv, "hailfleet_planning_seconds_count") for srv in servers)
        assert made == 1, f"the horizon's plan was computed {made} times"
        assert _count(url, PlanRecord) == [1]
        # The other replica answers the vehicle the first one registered, with the same order.
        orders = []
        for srv in servers:
            r = httpx.get(
                f"{srv.url}/v1/vehicles/{vid}/assignment",
                headers=auth,
                timeout=TIMEOUT,
                trust_env=False,
            )
            assert r.status_code == 200, r.text
            orders.append(r.json())
        assert orders[0] == orders[1]
    finally:
        for srv in servers:
            srv.kill()


def _next(ws: ClientConnection, until: Callable[[dict[str, Any]], bool]) -> dict[str, Any]:
    """The first message of `ws` for which `until` holds (the stream may send others first)."""
    deadline = time.monotonic() + 30.0
    while True:
        message = json.loads(ws.recv(timeout=max(0.1, deadline - time.monotonic())))
        if until(message):
            return message


@pytest.mark.timeout(240)
def test_each_replica_s_websockets_follow_changes_made_through_the_other(
    empty_postgres_url: str, tmp_path: Path
) -> None:
    """A batch accepted by replica A reaches the dashboard stream and the vehicle's order
    stream held open on replica B (through the database, no broker), within the streams'
    polling interval and a plan's computation; the delays are printed (``-s``)."""
    servers = []
    for i in range(2):  # one after the other: the second finds the database migrated
        srv = Server(empty_postgres_url, ADMIN, log_dir=tmp_path / f"replica-{i}")
        srv.log_dir.mkdir()
        servers.append(srv.start())
    a, b = servers
    try:
        with httpx.Client(base_url=a.url, timeout=TIMEOUT, trust_env=False) as http:
            r = http.post("/v1/vehicles", json={"name": "crossing"}, headers=a.admin)
            assert r.status_code == 201, r.text
            vid, token = r.json()["id"], r.json()["token"]
            auth = {"Authorization": f"Bearer {token}"}
            node = http.get("/v1/network", headers=a.admin).json()["nodes"][2]["id"]
            status = {"node": node, "state": "free", "time": 5.0}
            r = http.post(
                f"/v1/vehicles/{vid}/observations",
                json={"seq": 1, "event_time": 5.0, "status": status},
                headers=auth,
            )
            assert r.status_code == 200, r.text

            ws_base = b.url.replace("http://", "ws://")
            with (
                connect(f"{ws_base}/v1/stream", additional_headers=b.admin) as dashboard,
                connect(
                    f"{ws_base}/v1/vehicles/{vid}/assignments", additional_headers=auth
                ) as orders,
            ):
                snapshot = json.loads(dashboard.recv(timeout=30.0))
                first = json.loads(orders.recv(timeout=30.0))
                assert snapshot["type"] == "snapshot" and first["horizon"] == 0
                # Through A: the one shuttle's clock into the next horizon (a new plan, a
                # new order for it).
                later = 5.0 + float(first["horizon_end"])
                status = {"node": node, "state": "free", "time": later}
                sent = time.monotonic()
                r = http.post(
                    f"/v1/vehicles/{vid}/observations",
                    json={"seq": 2, "event_time": later, "status": status},
                    headers=auth,
                )
                assert r.status_code == 200, r.text
                acked = time.monotonic()
                update = _next(dashboard, lambda m: m["clock"] >= later)
                seen_on_dashboard = time.monotonic()
                order = _next(orders, lambda m: m["horizon"] == first["horizon"] + 1)
                seen_by_vehicle = time.monotonic()
        assert update["type"] == "update" and update["plan"]["horizon"] == 1
        assert order["version"] > first["version"]
        print(
            f"replica B saw replica A's batch (acknowledged in {1e3 * (acked - sent):.0f} ms): "
            f"dashboard stream after {1e3 * (seen_on_dashboard - acked):.0f} ms, "
            f"vehicle's order stream after {1e3 * (seen_by_vehicle - acked):.0f} ms"
        )
    finally:
        for srv in servers:
            srv.kill()


# -- docker-compose.yml ---------------------------------------------------------------------


def _unescaped(value: str) -> str:
    """A Compose value as the container sees it (``$$`` is a literal ``$``)."""
    return value.replace("$$", "$")


def test_the_compose_file_runs_two_replicas_on_postgres_behind_nginx() -> None:
    yaml = pytest.importorskip("yaml")
    spec = yaml.safe_load((ROOT / "docker-compose.yml").read_text())
    services = spec["services"]
    assert set(services) == {"postgres", "hailfleet", "nginx"}
    assert services["postgres"]["image"].startswith("postgres:16")

    app = services["hailfleet"]
    assert app["build"] == "." and (ROOT / "Dockerfile").is_file()
    assert app["deploy"]["replicas"] == 2
    env = app["environment"]
    assert env["HAILFLEET_DATABASE_URL"].startswith("postgresql+psycopg://")
    assert "@postgres:5432/" in env["HAILFLEET_DATABASE_URL"]
    # One admin token for every replica, from the environment, required.
    assert env["HAILFLEET_ADMIN_TOKEN"].startswith("${HAILFLEET_ADMIN_TOKEN:?")
    assert app["depends_on"]["postgres"]["condition"] == "service_healthy"

    nginx = services["nginx"]
    assert nginx["image"].startswith("nginx:")
    (mount,) = nginx["configs"]
    config = _unescaped(spec["configs"][mount["source"]]["content"])
    assert mount["target"].startswith("/etc/nginx/conf.d/")
    assert "proxy_pass http://$hailfleet" in config and "set $hailfleet hailfleet:8000;" in config
    assert "proxy_http_version 1.1;" in config
    assert "proxy_set_header Upgrade $http_upgrade;" in config
    assert "proxy_set_header Connection $connection_upgrade;" in config
    # No `$name` left for Compose to interpolate: every nginx variable is escaped.
    raw = spec["configs"][mount["source"]]["content"]
    assert "$" not in raw.replace("$$", "")
