"""The SQL store's node watermarks: read however the nodes are spread, moved only forward, and
on PostgreSQL the turn of batches with node windows held to the end of the transaction."""

from __future__ import annotations

import threading
import time
from typing import Any

import pytest
from sqlalchemy import create_engine, text

from app.main import create_app
from app.observations.delta import count_node_windows
from app.store import OrderRow
from app.store.delta import Delta
from app.store.sql import NODE_WINDOWS_LOCK, SqlStores
from tests.conftest import ADMIN, ViewerClient, make_settings, register

N = 120


def _ring() -> dict[str, Any]:
    return {
        "name": "ring",
        "nodes": [{"id": f"r{i}", "x": 50.0 * i, "y": 0.0} for i in range(N)],
        "links": [
            {"origin": f"r{i}", "destination": f"r{(i + 1) % N}", "length": 60.0, "kind": "street"}
            for i in range(N)
        ],
    }


def _window_delta(*windows: tuple[int, int, int, int]) -> Delta:
    return Delta(node_windows=list(windows))


def test_watermarks_are_read_for_any_nodes_and_only_move_forward(database_url: str) -> None:
    with ViewerClient(create_app(make_settings(database_url), migrate_on_start=False)) as client:
        r = client.put("/v1/network", json=_ring(), headers={"Authorization": f"Bearer {ADMIN}"})
        assert r.status_code == 200, r.text
        stores = client.app.state.runtime.stores  # type: ignore[attr-defined]
        with stores.write() as store:
            nid, net = store.current_network()
            assert net.n_nodes == N
            assert store.node_watermarks(nid, []) == {}
            assert store.node_watermarks(nid, [0, N - 1]) == {0: 0, N - 1: 0}
            # Counted windows must come with their watermarks.
            with pytest.raises(ValueError, match="not counted"):
                store.add_stats(nid, _window_delta((3, 0, 10, 1)))
            d = _window_delta((3, 0, 40, 4), (110, 0, 25, 2), (3, 20, 30, 9))
            d.node_customers.update({3: 1, 50: 2})  # a pickup-only node keeps its watermark
            count_node_windows(d, store.node_watermarks(nid, [3, 50, 110]))
            store.add_stats(nid, d)
        with stores.write() as store:
            # Nodes few and far apart, close together, every node: the same answers.
            assert store.node_watermarks(nid, [3, 110]) == {3: 40, 110: 25}
            assert store.node_watermarks(nid, [2, 3, 4]) == {2: 0, 3: 40, 4: 0}
            every = store.node_watermarks(nid, range(N))
            assert {i: m for i, m in every.items() if m} == {3: 40, 110: 25}
            stats = store.stats(nid, net)
            assert (stats.non_customers[3], stats.customers[3], stats.customers[50]) == (4, 1, 2)
            # A delta whose watermark is behind the stored one never moves it back.
            behind = _window_delta((3, 0, 10, 1))
            count_node_windows(behind, {3: 0})
            store.add_stats(nid, behind)
            assert store.node_watermarks(nid, [3]) == {3: 40}


def test_postgres_batches_with_node_windows_take_turns(database_url: str) -> None:
    if not database_url.startswith("postgresql"):
        pytest.skip("an advisory lock on PostgreSQL only (SQLite's writers are serial)")
    other = create_engine(database_url, isolation_level="AUTOCOMMIT")
    with ViewerClient(create_app(make_settings(database_url), migrate_on_start=False)) as client:
        stores = client.app.state.runtime.stores  # type: ignore[attr-defined]

        def free() -> bool:
            with other.connect() as conn:
                taken = conn.execute(
                    text("SELECT pg_try_advisory_xact_lock(:k)"), {"k": NODE_WINDOWS_LOCK}
                ).scalar_one()
            return bool(taken)

        with stores.write() as store:
            assert free()
            store.lock_node_windows()
            assert not free()  # held by this transaction
            store.lock_node_windows()  # taking it again in the same transaction is fine
        assert free()  # released with the transaction
    other.dispose()


def test_an_assignment_marks_the_fleet_revision_it_was_computed_from(database_url: str) -> None:
    """A fleet change committed while assignments are computed leaves them stale."""
    with ViewerClient(create_app(make_settings(database_url), migrate_on_start=False)) as client:
        stores = client.app.state.runtime.stores  # type: ignore[attr-defined]
        with stores.write() as store:
            seen = store.state().fleet_revision
            store.bump_fleet()  # a change the assigner did not see
            store.mark_assigned(7, seen)
            state = store.state()
        assert (state.assigned_revision, state.assigned_horizon) == (seen, 7)
        assert state.fleet_revision == seen + 1


def test_postgres_assigners_take_turns_without_holding_the_state_row(database_url: str) -> None:
    """Two assigners exclude each other, and meanwhile reports (every write updates the state
    row) go on: the assigners' turn is an advisory lock, not the row's."""
    if not database_url.startswith("postgresql"):
        pytest.skip("an advisory lock on PostgreSQL only (SQLite's writers are serial)")
    with ViewerClient(create_app(make_settings(database_url), migrate_on_start=False)) as client:
        stores = client.app.state.runtime.stores  # type: ignore[attr-defined]
        second_done, waited = threading.Event(), threading.Event()

        def second_assigner() -> None:
            with stores.write() as store:
                store.lock_assignments()
                second_done.set()

        def waiter() -> None:  # a read that found an assigner at work, waiting without a turn
            stores.wait_for_assigner()
            waited.set()

        with stores.write() as first:
            assert first.lock_assignments()
            first.state()
            thread = threading.Thread(target=second_assigner)
            thread.start()
            waiting = threading.Thread(target=waiter)
            waiting.start()
            with stores.write() as report:  # not blocked by the assigner
                report.session.execute(text("SET LOCAL lock_timeout = '5s'"))
                report.advance("nobody", 5.0, fleet_changed=True, clock_start=0.0)
            with stores.write() as reader:  # a read that would assign is told no at once
                assert reader.lock_assignments(wait=False) is False
            assert not second_done.wait(0.3)  # the second assigner waits its turn
            assert not waited.is_set()
        thread.join(10.0)
        waiting.join(10.0)
        assert second_done.is_set() and waited.is_set()
        stores.wait_for_assigner()  # nobody at work: at once


def test_postgres_a_report_that_waited_for_its_vehicle_sees_the_order_given_meanwhile(
    database_url: str,
) -> None:
    """A report that waits for its vehicle's row (another batch of that vehicle holds it) reads
    the order as it is once the row is its own, not as it was when it began to wait."""
    if not database_url.startswith("postgresql"):
        pytest.skip("concurrent writers on PostgreSQL only (SQLite's writers are serial)")
    other = create_engine(database_url)
    with ViewerClient(create_app(make_settings(database_url), migrate_on_start=False)) as client:
        stores = client.app.state.runtime.stores  # type: ignore[attr-defined]
        vid, _auth = register(client)
        with stores.write() as store:
            store.put_orders([OrderRow(vid, 0, "wait", 1, (), 1)])
        found: list[Any] = []

        def report() -> None:
            with stores.write() as store:
                found.append(store.vehicle_and_order(vid))

        with other.connect() as holder:
            holder.execute(
                text("UPDATE vehicles SET revision = revision + 1 WHERE id = :v"), {"v": vid}
            )
            thread = threading.Thread(target=report)
            thread.start()
            with other.connect() as watcher:
                deadline = time.monotonic() + 10.0
                while not _waiting_on(watcher, "vehicles") and time.monotonic() < deadline:
                    time.sleep(0.02)
                assert _waiting_on(watcher, "vehicles"), "the report never waited for the row"
            with stores.write() as store:  # an assigner's new order, while the report waits
                store.put_orders([OrderRow(vid, 0, "wait", 2, (), 2)])
            holder.commit()
        thread.join(10.0)
        assert found and found[0] is not None
        assert found[0][1] == OrderRow(vid, 0, "wait", 2, (), 2)
    other.dispose()


def _waiting_on(conn: Any, table: str) -> bool:
    return bool(
        conn.execute(
            text(
                "SELECT count(*) FROM pg_stat_activity WHERE datname = current_database() "
                "AND wait_event_type = 'Lock' AND query LIKE :q"
            ),
            {"q": f"%FROM {table}%"},
        ).scalar_one()
    )


def test_a_plan_lock_is_waited_for_until_its_holder_gives_it_back(database_url: str) -> None:
    """``wait_for_plan_lock`` returns at once when nobody holds the plan's lock, and otherwise
    when the holder (another replica here) gives it back; threads of one process that wait
    together wait on one connection (or file)."""
    holder = SqlStores.connect(database_url, route_links=5)
    waiter = SqlStores.connect(database_url, route_links=5)
    try:
        waiter.wait_for_plan_lock(1, 0)  # free: at once
        done: list[float] = []
        with holder.plan_lock(1, 0) as held:
            assert held
            threads = [
                threading.Thread(
                    target=lambda: (waiter.wait_for_plan_lock(1, 0), done.append(time.monotonic()))
                )
                for _ in range(4)
            ]
            for t in threads:
                t.start()
            time.sleep(0.3)
            assert not done, "a waiter returned while the lock was held"
            released = time.monotonic()
        for t in threads:
            t.join(10.0)
        assert len(done) == 4 and min(done) >= released
        with waiter.plan_lock(1, 0) as held:
            assert held  # the waiters kept nothing
    finally:
        holder.dispose()
        waiter.dispose()


def test_threads_that_wait_together_share_one_wait() -> None:
    from app.store.sql import _SharedWaits

    waits, calls, gate = _SharedWaits(), [], threading.Event()

    def slow() -> None:
        calls.append(1)
        gate.wait(10.0)

    threads = [threading.Thread(target=waits.wait, args=("k", slow)) for _ in range(5)]
    for t in threads:
        t.start()
    time.sleep(0.2)
    gate.set()
    for t in threads:
        t.join(10.0)
    assert not any(t.is_alive() for t in threads)
    assert len(calls) == 1
    waits.wait("k", lambda: calls.append(2))  # nobody waiting: its own wait
    assert calls == [1, 2]
