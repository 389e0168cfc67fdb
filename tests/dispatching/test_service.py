"""Plans per horizon: made once, made again when the fleet grows, moved on by event time."""

from __future__ import annotations

import os
import socket
import threading
import time
from collections.abc import Iterator
from contextlib import contextmanager
from types import SimpleNamespace
from typing import Any

import pytest
from fastapi.testclient import TestClient
from sqlalchemy import create_engine, event, update

from app.dispatching import service
from app.dispatching.service import Dispatcher
from app.models import PlanRecord
from app.runtime import Runtime
from app.store import _driver
from app.store.sql import SqlStores
from tests.conftest import ViewerClient, register


def _report(
    client: TestClient, vid: str, auth: dict[str, str], seq: int, node: str, t: float
) -> None:
    body = {"seq": seq, "event_time": t, "status": {"node": node, "state": "free", "time": t}}
    r = client.post(f"/v1/vehicles/{vid}/observations", json=body, headers=auth)
    assert r.status_code == 200, r.text


def test_a_plan_made_before_any_vehicle_reported_is_made_again(client: TestClient) -> None:
    empty = client.get("/v1/plan").json()
    assert empty["horizon"] == 0 and empty["vehicles"] == {}
    node = client.get("/v1/network").json()["nodes"][3]["id"]
    vid, auth = register(client)
    _report(client, vid, auth, 1, node, 5.0)
    plan = client.get("/v1/plan").json()
    assert plan["horizon"] == 0
    # Under the uniform prior every node looks busy: the one free vehicle is told to wait.
    assert sum(plan["vehicles"].values()) == 1
    order = client.get(f"/v1/vehicles/{vid}/assignment", headers=auth).json()
    assert order["kind"] == "wait" and order["node"] in plan["vehicles"]


def test_the_event_time_clock_moves_the_horizon(client: TestClient) -> None:
    node = client.get("/v1/network").json()["nodes"][0]["id"]
    vid, auth = register(client)
    _report(client, vid, auth, 1, node, 10.0)
    assert client.get("/v1/plan").json()["horizon"] == 0
    _report(client, vid, auth, 2, node, 610.0)
    plan = client.get("/v1/plan").json()
    assert (plan["horizon"], plan["horizon_start"], plan["horizon_end"]) == (2, 600.0, 900.0)
    assert client.get(f"/v1/vehicles/{vid}/assignment", headers=auth).json()["horizon"] == 2


def test_an_explorer_keeps_its_route_until_it_is_driven(database_url: str) -> None:
    from app.main import create_app
    from tests.conftest import make_settings

    with ViewerClient(create_app(make_settings(database_url, planner="sensing"))) as c:
        net = c.get("/v1/network").json()
        dest = {link["id"]: link["destination"] for link in net["links"]}
        a, auth_a = register(c, "a")
        _report(c, a, auth_a, 1, net["nodes"][0]["id"], 1.0)
        first = c.get(f"/v1/vehicles/{a}/assignment", headers=auth_a).json()
        assert first["kind"] == "route" and len(first["route"]) == 5
        # Mid-route, and while another vehicle joins: the same order.
        _report(c, a, auth_a, 2, dest[first["route"][0]], 20.0)
        b, auth_b = register(c, "b")
        _report(c, b, auth_b, 1, net["nodes"][5]["id"], 21.0)
        assert c.get(f"/v1/vehicles/{b}/assignment", headers=auth_b).json()["kind"] == "route"
        again = c.get(f"/v1/vehicles/{a}/assignment", headers=auth_a).json()
        assert (again["route"], again["version"]) == (first["route"], first["version"])
        # At the route's end it gets a new one, starting where it is.
        end = dest[first["route"][-1]]
        _report(c, a, auth_a, 3, end, 90.0)
        new = c.get(f"/v1/vehicles/{a}/assignment", headers=auth_a).json()
        assert new["version"] == first["version"] + 1
        origin = {link["id"]: link["origin"] for link in net["links"]}
        assert new["kind"] == "route" and origin[new["route"][0]] == end


def _runtime(client: TestClient) -> Runtime:
    runtime: Runtime = client.app.state.runtime  # type: ignore[attr-defined]
    return runtime


def _plans_made(runtime: Runtime) -> float:
    value = runtime.metrics.registry.get_sample_value("hailfleet_planning_seconds_count")
    return 0.0 if value is None else value


def _owner() -> str:
    return f"{socket.gethostname()}:{os.getpid()}"


def test_the_plan_lock_has_one_holder_across_replicas_and_is_given_back(
    database_url: str,
) -> None:
    first = SqlStores.connect(database_url, route_links=5)
    second = SqlStores.connect(database_url, route_links=5)
    try:
        with first.plan_lock(1, 0) as held:
            assert held
            with second.plan_lock(1, 0) as again, first.plan_lock(1, 0) as twice:
                assert not again and not twice  # another replica, and another thread
        with second.plan_lock(1, 0) as held:
            assert held
    finally:
        first.dispose()
        second.dispose()


def test_a_claim_whose_lock_is_free_is_taken_over_at_once(client: TestClient) -> None:
    """A worker that died mid-plan left its claim "computing", just made, and its lock went
    with it: the next read takes the claim over without waiting for any timeout."""
    runtime = _runtime(client)
    with runtime.stores.write() as store:
        network_id, _net = store.current_network()
        assert store.claim_plan(
            network_id, 0, "chance_constrained", 0.9, by="gone:4242", now=time.time()
        )
    start = time.monotonic()
    r = client.get("/v1/plan")
    elapsed = time.monotonic() - start
    assert r.status_code == 200, r.text
    assert r.json()["horizon"] == 0 and r.json()["planner"] == "chance_constrained"
    assert elapsed < 2.0, f"the dead worker's claim was taken over after {elapsed:.1f} s"
    with runtime.stores.read() as store:
        row = store.plan(network_id, 0)
    assert row is not None and row.status == "done" and row.claimed_by == _owner()


def test_a_claim_without_an_owner_is_taken_over_after_the_timeout(
    client: TestClient, monkeypatch: pytest.MonkeyPatch
) -> None:
    """A claim made by a version that took no lock (no owner) cannot be checked: it is taken
    over only once it is older than the wall-clock timeout."""
    monkeypatch.setattr(service, "_TAKEOVER_S", 0.5)
    runtime = _runtime(client)
    with runtime.stores.write() as store:
        network_id, _net = store.current_network()
        assert store.claim_plan(network_id, 0, "chance_constrained", 0.9, by="x", now=time.time())
    engine = create_engine(runtime.settings.database_url)
    with engine.begin() as conn:
        conn.execute(update(PlanRecord).values(claimed_by=None))
    engine.dispose()
    start = time.monotonic()
    r = client.get("/v1/plan")
    assert r.status_code == 200, r.text
    assert time.monotonic() - start >= 0.4  # it waited for the timeout (no upper bound)
    with runtime.stores.read() as store:
        row = store.plan(network_id, 0)
    assert row is not None and row.status == "done" and row.claimed_by == _owner()


def test_a_live_claim_is_waited_for_without_a_turn_at_the_write_gate(client: TestClient) -> None:
    """While another worker holds the plan's lock, a read waits for its plan, and holds no
    turn at the write gate meanwhile: a batch gets through (the SQLite gate has one slot, so
    it would queue behind the read); when the lock is given up unfinished, the read takes the
    claim over."""
    runtime = _runtime(client)
    node = client.get("/v1/network").json()["nodes"][0]["id"]
    vid, auth = register(client)
    answer: list[Any] = []
    with runtime.stores.write() as store:
        network_id, _net = store.current_network()
    with runtime.stores.plan_lock(network_id, 0) as held:
        assert held
        with runtime.stores.write() as store:
            assert store.claim_plan(
                network_id, 0, "chance_constrained", 0.9, by="elsewhere:1", now=time.time()
            )
        waiter = threading.Thread(target=lambda: answer.append(client.get("/v1/plan")))
        waiter.start()
        time.sleep(0.3)  # the read is waiting for the plan by now
        _report(client, vid, auth, 1, node, 5.0)  # through the gate, as the read waits
        assert not answer, "the read did not wait for the claimer's plan"
    waiter.join(10.0)
    assert not waiter.is_alive() and answer[0].status_code == 200, answer
    with runtime.stores.read() as store:
        row = store.plan(network_id, 0)
    assert row is not None and row.status == "done" and row.claimed_by == _owner()


def test_a_plan_is_claimed_once_per_horizon_across_replicas(client: TestClient) -> None:
    """Two replicas (runtimes with engines of their own) and four workers each ask for the
    plan at once: one computes it, the others wait for it."""
    first = _runtime(client)
    node = client.get("/v1/network").json()["nodes"][0]["id"]
    vid, auth = register(client)
    _report(client, vid, auth, 1, node, 5.0)
    second = Runtime.create(first.settings)
    try:
        barrier = threading.Barrier(8)
        plans: list[tuple[int, int]] = []

        def ask(runtime: Runtime) -> None:
            barrier.wait(10.0)
            current = Dispatcher(runtime).refresh()
            plans.append((current.plan.id, current.horizon))

        threads = [threading.Thread(target=ask, args=(runtime,)) for runtime in [first, second] * 4]
        for t in threads:
            t.start()
        for t in threads:
            t.join(30.0)
        assert not any(t.is_alive() for t in threads)
        assert len(plans) == 8 and len(set(plans)) == 1
        assert _plans_made(first) + _plans_made(second) == 1
    finally:
        second.stores.dispose()


def test_a_growing_fleet_is_planned_for_again_once_it_has_grown_by_a_quarter(
    client: TestClient,
) -> None:
    runtime = client.app.state.runtime  # type: ignore[attr-defined]
    nodes = [n["id"] for n in client.get("/v1/network").json()["nodes"]]

    def plans() -> float:
        return _plans_made(runtime)

    made = []
    for i in range(12):
        vid, auth = register(client, f"v{i}")
        _report(client, vid, auth, 1, nodes[i], 1.0 + i)
        before = plans()
        r = client.get(f"/v1/vehicles/{vid}/assignment", headers=auth)
        assert r.status_code == 200, r.text
        if plans() > before:
            made.append(i + 1)
    # Placed vehicles at each plan: every newcomer up to five, then a quarter more each time.
    assert made == [1, 2, 3, 4, 5, 7, 9, 12]


def _pickup(
    client: TestClient, vid: str, auth: dict[str, str], seq: int, node: str, t: float
) -> None:
    body = {
        "seq": seq,
        "event_time": t,
        "pickups": [{"node": node, "time": t}],
        "status": {"node": node, "state": "serving", "time": t},
    }
    r = client.post(f"/v1/vehicles/{vid}/observations", json=body, headers=auth)
    assert r.status_code == 200, r.text


def test_a_fresh_deployment_explores_before_it_waits(database_url: str) -> None:
    from app.main import create_app
    from tests.conftest import make_settings

    # The service's own default prior (prior_link_alpha unset): app.engine.exploring_prior.
    with ViewerClient(create_app(make_settings(database_url, prior_link_alpha=None))) as c:
        nodes = [n["id"] for n in c.get("/v1/network").json()["nodes"]]
        fleet = [register(c, f"v{i}") for i in range(5)]
        for i, (vid, auth) in enumerate(fleet):
            _report(c, vid, auth, 1, nodes[i * 5], 1.0 + i)
        assert c.get("/v1/plan").json()["vehicles"] == {}
        kinds = {c.get(f"/v1/vehicles/{v}/assignment", headers=a).json()["kind"] for v, a in fleet}
        assert kinds == {"route"}
        posterior = c.get("/v1/posteriors/links").json()[0]
        assert posterior["beta"] == 60.0 and 0.0 < posterior["alpha"] < 0.05


def test_a_vehicle_leaving_its_slot_does_not_move_another_waiting_one(database_url: str) -> None:
    from app.main import create_app
    from tests.conftest import make_settings

    settings = make_settings(database_url, planner="expected_value", prior_link_alpha=None)
    with ViewerClient(create_app(settings)) as c:
        net = c.get("/v1/network").json()
        nodes = [n["id"] for n in net["nodes"]]
        fleet = [register(c, f"v{i}") for i in range(2)]
        busy = (nodes[0], nodes[20])
        # 60 pedestrians a minute leave each of the two nodes, nobody elsewhere: the plan
        # keeps one vehicle waiting at each (each starts there).
        for (vid, auth), node in zip(fleet, busy, strict=True):
            out = [link["id"] for link in net["links"] if link["origin"] == node]
            counts = [
                {"link": link, "pedestrians": 60 // len(out), "window_s": 60.0, "time": 1.0}
                for link in out
            ]
            body = {
                "seq": 1,
                "event_time": 1.0,
                "link_counts": counts,
                "status": {"node": node, "state": "free", "time": 1.0},
            }
            assert c.post(f"/v1/vehicles/{vid}/observations", json=body, headers=auth).is_success
        orders = [c.get(f"/v1/vehicles/{v}/assignment", headers=a).json() for v, a in fleet]
        assert [(o["kind"], o["node"]) for o in orders] == [("wait", busy[0]), ("wait", busy[1])]
        # The vehicle at the lower-index node leaves to serve.  The plan still wants two
        # waiting vehicles and one is free: the vacated slot is the one given up (the old code
        # gave up the highest-index node's and moved the other vehicle to the vacated one).
        _pickup(c, *fleet[0], 2, busy[0], 20.0)
        vid, auth = fleet[1]
        again = c.get(f"/v1/vehicles/{vid}/assignment", headers=auth).json()
        assert (again["kind"], again["node"], again["version"]) == (
            "wait",
            busy[1],
            orders[1]["version"],
        )


def test_an_explorer_keeps_its_route_into_the_next_horizon(database_url: str) -> None:
    from app.main import create_app
    from tests.conftest import make_settings

    with ViewerClient(create_app(make_settings(database_url, planner="sensing"))) as c:
        net = c.get("/v1/network").json()
        dest = {link["id"]: link["destination"] for link in net["links"]}
        vid, auth = register(c)
        _report(c, vid, auth, 1, net["nodes"][0]["id"], 290.0)
        first = c.get(f"/v1/vehicles/{vid}/assignment", headers=auth).json()
        assert first["kind"] == "route" and first["horizon"] == 0
        # Mid-route when horizon 1 starts: the order it drives stands (no new route, which
        # would send it back to the start of another one).
        _report(c, vid, auth, 2, dest[first["route"][1]], 310.0)
        assert c.get("/v1/plan").json()["horizon"] == 1
        again = c.get(f"/v1/vehicles/{vid}/assignment", headers=auth).json()
        assert (again["route"], again["version"]) == (first["route"], first["version"])


def test_a_pooled_planner_plans_and_reads_under_the_pooled_prior(database_url: str) -> None:
    from app.engine import Prior, pooled_prior
    from app.main import create_app
    from tests.conftest import make_settings

    settings = make_settings(database_url, planner="pooled_served", prior_link_alpha=0.02)
    with ViewerClient(create_app(settings)) as c:
        net = c.get("/v1/network").json()
        node = net["nodes"][0]["id"]
        out = [link["id"] for link in net["links"] if link["origin"] == node]
        vid, auth = register(c, "v0")
        body = {
            "seq": 1,
            "event_time": 1.0,
            "link_counts": [
                {"link": link, "pedestrians": 6, "window_s": 30.0, "time": 1.0} for link in out
            ],
            "status": {"node": node, "state": "free", "time": 1.0},
        }
        assert c.post(f"/v1/vehicles/{vid}/observations", json=body, headers=auth).is_success
        plan = c.get("/v1/plan").json()
        configured = Prior(0.02, 60.0, 1.0, 1.0)
        n_links, n_nodes = len(net["links"]), len(net["nodes"])
        want = pooled_prior(
            configured,
            pedestrians=[6.0] * len(out) + [0.0] * (n_links - len(out)),
            window_s=[30.0] * len(out) + [0.0] * (n_links - len(out)),
            customers=[0.0] * n_nodes,
            non_customers=[0.0] * n_nodes,
        )
        assert plan["planner"] == "pooled_served"
        assert plan["prior"] == {
            "link_alpha": 0.02,
            "link_beta": 60.0,
            "fraction_a": 1.0,
            "fraction_b": 1.0,
        }
        assert plan["pooled_prior"] == pytest.approx(
            {
                "link_alpha": want.link_alpha,
                "link_beta": want.link_beta,
                "fraction_a": want.fraction_a,
                "fraction_b": want.fraction_b,
            }
        )
        # A link nobody drove reads the network's pooled rate, not the configured prior's.
        links = {p["link"]: p for p in c.get("/v1/posteriors/links").json()}
        quiet = next(link["id"] for link in net["links"] if link["origin"] != node)
        assert links[quiet]["alpha"] == pytest.approx(want.link_alpha)
        assert links[out[0]]["alpha"] == pytest.approx(want.link_alpha + 6.0)


def test_the_paper_planners_report_no_pooled_prior(client: TestClient) -> None:
    assert client.get("/v1/plan").json()["pooled_prior"] is None


def test_the_default_planner_is_pooled_served(database_url: str) -> None:
    from app.main import create_app
    from app.settings import DEFAULT_PLANNER, Settings
    from tests.conftest import ADMIN, VIEWER

    assert DEFAULT_PLANNER == "pooled_served"
    settings = Settings(database_url=database_url, admin_token=ADMIN, viewer_token=VIEWER)
    assert settings.planner == "pooled_served"
    with ViewerClient(create_app(settings)) as c:
        plan = c.get("/v1/plan").json()
        assert plan["planner"] == "pooled_served"
        # Nothing observed yet: the pooled prior is the configured one.
        assert plan["pooled_prior"] == plan["prior"]


def test_a_current_order_is_read_in_one_statement(
    client: TestClient, monkeypatch: pytest.MonkeyPatch
) -> None:
    """The hot read: once the plan is made and the orders are current, a vehicle's read is
    one statement (token, clock, plan and order in one snapshot), and answers as before."""
    node = client.get("/v1/network").json()["nodes"][3]["id"]
    vid, auth = register(client)
    _report(client, vid, auth, 1, node, 5.0)
    first = client.get(f"/v1/vehicles/{vid}/assignment", headers=auth)
    assert first.status_code == 200, first.text
    statements: list[str] = []
    run_sql = _driver.run_sql

    def counted(conn: Any, sql: str, args: Any, *, many: bool) -> Any:
        statements.append(sql)
        return run_sql(conn, sql, args, many=many)

    def executed(*args: Any) -> None:
        statements.append(args[2])

    monkeypatch.setattr(_driver, "run_sql", counted)
    engine = client.app.state.runtime.stores.engine  # type: ignore[attr-defined]
    event.listen(engine, "before_cursor_execute", executed)
    try:
        again = client.get(f"/v1/vehicles/{vid}/assignment", headers=auth)
    finally:
        event.remove(engine, "before_cursor_execute", executed)
    assert again.json() == first.json()
    assert len(statements) == 1, statements
    # A refused read still goes the long way, and is refused as before.
    _other, other_auth = register(client)
    r = client.get(f"/v1/vehicles/{vid}/assignment", headers=other_auth)
    assert (r.status_code, r.json()["error"]) == (403, "forbidden"), r.text


class _ChangeMeanwhile:
    """Stores whose write transactions bump the fleet right after the first state read that
    follows the assigners' lock: a report committed while the assigner works, as it would
    interleave on PostgreSQL."""

    def __init__(self, stores: Any) -> None:
        self._stores = stores
        self.revisions: list[int] = []

    def __getattr__(self, name: str) -> Any:
        return getattr(self._stores, name)

    @contextmanager
    def write(self) -> Iterator[Any]:
        with self._stores.write() as store:
            yield _Store(store, self.revisions)


class _Store:
    def __init__(self, store: Any, revisions: list[int]) -> None:
        self._store, self._revisions, self._locked = store, revisions, False

    def __getattr__(self, name: str) -> Any:
        return getattr(self._store, name)

    def lock_assignments(self, *, wait: bool = True) -> bool:
        self._locked = self._store.lock_assignments(wait=wait)
        return self._locked

    def state(self, *, for_update: bool = False) -> Any:
        state = self._store.state(for_update=for_update)
        if self._locked:
            self._locked = False
            self._revisions.append(state.fleet_revision)
            self._store.bump_fleet()  # the change the assigner did not see
        return state


def test_a_change_committed_while_the_fleet_is_assigned_leaves_it_stale(
    client: TestClient,
) -> None:
    """The assigner records the fleet revision it read before the vehicles, so a change that
    lands meanwhile is assigned by the next read, not taken as done."""
    node = client.get("/v1/network").json()["nodes"][3]["id"]
    vid, auth = register(client)
    _report(client, vid, auth, 1, node, 5.0)
    assert client.get(f"/v1/vehicles/{vid}/assignment", headers=auth).status_code == 200
    runtime = client.app.state.runtime  # type: ignore[attr-defined]
    with runtime.stores.write() as store:
        store.bump_fleet()  # the fleet changed (a registration, say): assignments are stale
    stores = _ChangeMeanwhile(runtime.stores)
    ctx = SimpleNamespace(settings=runtime.settings, metrics=runtime.metrics, stores=stores)
    assert Dispatcher(ctx).try_refresh() is not None  # type: ignore[arg-type]
    with runtime.stores.read() as store:
        state = store.state()
    assert stores.revisions, "no assignment was made"
    assert state.assigned_revision == stores.revisions[0]
    assert state.fleet_revision == stores.revisions[0] + 1  # still stale


def test_a_read_is_answered_by_assignments_made_since_it_asked(client: TestClient) -> None:
    """A read needs the assignments to reflect the fleet as it was when it asked (`since`),
    not as it is by the time it is answered: under a fleet that changes all the time, it waits
    for one assigner at most, instead of for the fleet to stand still."""
    node = client.get("/v1/network").json()["nodes"][3]["id"]
    vid, auth = register(client)
    _report(client, vid, auth, 1, node, 5.0)
    assert client.get(f"/v1/vehicles/{vid}/assignment", headers=auth).status_code == 200
    runtime = _runtime(client)
    dispatcher = Dispatcher(runtime)
    with runtime.stores.write() as store:
        asked = store.state().fleet_revision
        store.bump_fleet()  # changes after the read asked: it need not wait for them
    assert dispatcher.fresh(since=asked) is not None
    assert dispatcher.fresh() is None  # a read asking now does
    assert dispatcher.try_refresh(since=asked) is not None
    with runtime.stores.read() as store:
        state = store.state()
    assert state.assigned_revision == asked and state.fleet_revision == asked + 1  # not assigned
    assert dispatcher.try_refresh(since=asked + 1) is not None
    with runtime.stores.read() as store:
        assert store.state().assigned_revision == asked + 1


class _CountedReads:
    """Stores whose read transactions are counted."""

    def __init__(self, stores: Any) -> None:
        self._stores, self.reads = stores, 0

    def __getattr__(self, name: str) -> Any:
        return getattr(self._stores, name)

    def read(self) -> Any:
        self.reads += 1
        return self._stores.read()


def test_a_plan_is_waited_for_on_its_lock_without_reading_it_again(client: TestClient) -> None:
    """While another worker holds the plan's lock, a waiter blocks on the lock: one read of
    the plan, however long the plan takes, and it returns once the lock is given back."""
    runtime = _runtime(client)
    with runtime.stores.write() as store:
        network_id, _net = store.current_network()
    stores = _CountedReads(runtime.stores)
    ctx = SimpleNamespace(settings=runtime.settings, metrics=runtime.metrics, stores=stores)
    returned = threading.Event()
    with runtime.stores.plan_lock(network_id, 0) as held:
        assert held
        with runtime.stores.write() as store:
            assert store.claim_plan(
                network_id, 0, "chance_constrained", 0.9, by="elsewhere:1", now=time.time()
            )
        waiter = threading.Thread(
            target=lambda: (Dispatcher(ctx).wait_for_plan(), returned.set())  # type: ignore[arg-type]
        )
        waiter.start()
        assert not returned.wait(0.5), "the waiter did not wait for the plan's lock"
    waiter.join(10.0)
    assert returned.is_set()
    assert stores.reads == 1, f"the plan was read {stores.reads} times while it was waited for"


def test_a_vehicle_that_did_not_change_reads_its_order_without_a_reassignment(
    client: TestClient,
) -> None:
    """A read needs the assignments made since the vehicle's own last change: another
    vehicle's change (one that opens no waiting slot: a drop-off here) leaves it answered from
    the stored orders (one snapshot, no assignment), while the changed vehicle's own read has
    the fleet assigned again."""
    runtime = _runtime(client)
    nodes = [n["id"] for n in client.get("/v1/network").json()["nodes"]]
    a, auth_a = register(client, "a")
    b, auth_b = register(client, "b")
    _report(client, a, auth_a, 1, nodes[0], 5.0)
    _report(client, b, auth_b, 1, nodes[5], 6.0)

    def report_a(seq: int, state: str, t: float) -> None:
        body = {
            "seq": seq,
            "event_time": t,
            "status": {"node": nodes[0], "state": state, "time": t},
        }
        r = client.post(f"/v1/vehicles/{a}/observations", json=body, headers=auth_a)
        assert r.status_code == 200, r.text

    report_a(2, "serving", 6.5)  # picks up a customer (it may leave a slot)
    for vid, auth in ((a, auth_a), (b, auth_b)):
        assert client.get(f"/v1/vehicles/{vid}/assignment", headers=auth).status_code == 200
    with runtime.stores.read() as store:
        before = store.state()
    assert before.assigned_revision == before.fleet_revision
    report_a(3, "free", 7.0)  # drops the customer off: a change of a's own order only
    order_b = client.get(f"/v1/vehicles/{b}/assignment", headers=auth_b)
    assert order_b.status_code == 200
    with runtime.stores.read() as store:
        after_b = store.state()
    assert after_b.fleet_revision == before.fleet_revision + 1
    assert after_b.assigned_revision == before.assigned_revision  # b's read assigned nothing
    order_a = client.get(f"/v1/vehicles/{a}/assignment", headers=auth_a)
    assert order_a.status_code == 200 and order_a.json()["kind"] != "serve"
    with runtime.stores.read() as store:
        after_a = store.state()
    assert after_a.assigned_revision == after_a.fleet_revision  # a's read had it assigned


def test_a_slot_left_by_a_waiting_vehicle_is_given_again_by_the_next_read(
    client: TestClient,
) -> None:
    """A vehicle that held a waiting slot and leaves the free fleet opens the slot, which can
    change another vehicle's order with no change of its own: the fleet is assigned again in
    the background once the report commits, no read needed, and the slot goes to a free
    vehicle."""
    runtime = _runtime(client)
    nodes = [n["id"] for n in client.get("/v1/network").json()["nodes"]]
    vehicles = [register(client, name) for name in ("a", "b", "c")]
    for i, ((vid, auth), k) in enumerate(zip(vehicles, (0, 1, 8), strict=True)):
        _report(client, vid, auth, 1, nodes[k], 5.0 + i)
    Dispatcher(runtime).refresh()
    with runtime.stores.write() as store:  # a plan that wants one vehicle waiting, at a's node
        network_id, net = store.current_network()
        horizon = Dispatcher(runtime).current_horizon(store)
        plan = store.plan(network_id, horizon)
        assert plan is not None
        want = [0] * net.n_nodes
        want[net.node_index(nodes[0])] = 1
        store.finish_plan(
            network_id,
            horizon,
            vehicles=tuple(want),
            objective=0.0,
            expected=(1.0,) * net.n_nodes,
            compute_ms=0.0,
            n_vehicles=plan.n_vehicles,
        )
        store.bump_fleet()
    Dispatcher(runtime).refresh()

    def order(i: int) -> dict[str, Any]:
        vid, auth = vehicles[i]
        r = client.get(f"/v1/vehicles/{vid}/assignment", headers=auth)
        assert r.status_code == 200, r.text
        return dict(r.json())

    assert (order(0)["kind"], order(0)["node"]) == ("wait", nodes[0])
    assert order(1)["kind"] != "wait" and order(2)["kind"] != "wait"
    a, auth_a = vehicles[0]
    status = {"node": nodes[0], "state": "serving", "time": 9.0}
    r = client.post(
        f"/v1/vehicles/{a}/observations",
        json={"seq": 2, "event_time": 9.0, "status": status},
        headers=auth_a,
    )
    assert r.status_code == 200, r.text
    deadline = time.monotonic() + 10.0
    while True:  # nobody reads meanwhile: a, serving, does not ask, and b and c not yet
        with runtime.stores.read() as store:
            state = store.state()
        if state.assigned_revision == state.fleet_revision or time.monotonic() > deadline:
            break
        time.sleep(0.02)
    assert state.assigned_revision == state.fleet_revision
    b, c = order(1), order(2)
    assert "wait" in (b["kind"], c["kind"]), (b, c)
