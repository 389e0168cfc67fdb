"""Migrations: an empty database goes to head, back to base, and to head again; on SQLite and
PostgreSQL; each migration goes down and up again (existing rows kept); the migrated schema is
exactly the ORM's; and upgrades that run at the same time take turns under the migration
lock."""

from __future__ import annotations

import os
import threading
from collections.abc import Iterator
from pathlib import Path

import pytest
from alembic.autogenerate import compare_metadata
from alembic.migration import MigrationContext
from sqlalchemy import Connection, create_engine, inspect, select, text

from app import migrate
from app.main import create_app
from app.models import Base, ServiceState
from tests.conftest import PG_ENV, ViewerClient, make_settings, register, scratch_postgres

TABLES = set(Base.metadata.tables)
HEAD = "0008"


@pytest.fixture(params=["sqlite", "postgres"])
def empty_url(request: pytest.FixtureRequest, tmp_path: Path) -> Iterator[str]:
    """A new database with nothing in it."""
    if request.param == "sqlite":
        path = tmp_path / "empty.db"
        assert not path.exists()
        yield f"sqlite:///{path}"
        return
    base = os.environ.get(PG_ENV)
    if not base:
        pytest.skip(f"{PG_ENV} is not set")
    yield from scratch_postgres(base, "hailfleet_migrate")


def _tables(url: str) -> set[str]:
    engine = create_engine(url)
    try:
        return set(inspect(engine).get_table_names())
    finally:
        engine.dispose()


def _version(url: str) -> str | None:
    engine = create_engine(url)
    try:
        with engine.connect() as conn:
            return MigrationContext.configure(conn).get_current_revision()
    finally:
        engine.dispose()


def _schema_differences(url: str) -> list[object]:
    engine = create_engine(url)
    try:
        with engine.connect() as conn:
            ctx = MigrationContext.configure(conn, opts={"compare_type": True})
            return list(compare_metadata(ctx, Base.metadata))
    finally:
        engine.dispose()


def _up_to_head_and_current(url: str) -> None:
    """Upgrade `url` to head again: the schema is then exactly the models'."""
    migrate.upgrade(url)
    assert _version(url) == HEAD
    assert _schema_differences(url) == []


def _insert_network(conn: Connection) -> None:
    """Network 1, current, with 2 nodes: what rows of the per-network tables refer to."""
    conn.execute(
        text(
            "INSERT INTO networks (id, name, data, n_nodes, n_links, current) "
            "VALUES (1, 'n', '{}', 2, 0, true)"
        )
    )


def test_upgrade_downgrade_upgrade(empty_url: str) -> None:
    assert _tables(empty_url) == set()
    migrate.upgrade(empty_url)
    assert _tables(empty_url) == TABLES | {"alembic_version"}
    assert _version(empty_url) == HEAD
    engine = create_engine(empty_url)
    with engine.connect() as conn:
        # The first migration seeds the one service-state row; no vehicle has reported.
        assert conn.execute(select(ServiceState.id, ServiceState.clock)).all() == [(1, 0.0)]
        quorum = select(
            ServiceState.clock_lead_vehicle, ServiceState.clock_lead, ServiceState.clock_second
        )
        assert conn.execute(quorum).all() == [(None, 0.0, None)]
    engine.dispose()

    migrate.downgrade(empty_url)
    assert _tables(empty_url) == {"alembic_version"}
    assert _version(empty_url) is None

    migrate.upgrade(empty_url)
    assert _tables(empty_url) == TABLES | {"alembic_version"}
    assert _version(empty_url) == HEAD
    # Upgrading a database at head is a no-op.
    migrate.upgrade(empty_url)
    assert _version(empty_url) == HEAD


def test_migrated_schema_matches_the_models(empty_url: str) -> None:
    migrate.upgrade(empty_url)
    assert _schema_differences(empty_url) == []


def test_the_cli_migrates(empty_url: str, monkeypatch: pytest.MonkeyPatch) -> None:
    from app import cli

    monkeypatch.setenv("HAILFLEET_DATABASE_URL", empty_url)
    assert cli.main(["db", "upgrade"]) == 0
    assert _tables(empty_url) == TABLES | {"alembic_version"}
    assert cli.main(["db", "downgrade"]) == 0
    assert _tables(empty_url) == {"alembic_version"}
    engine = create_engine(empty_url)
    with engine.connect() as conn:
        assert conn.execute(text("SELECT count(*) FROM alembic_version")).scalar_one() == 0
    engine.dispose()


def test_the_second_migration_goes_down_to_the_first_and_back(empty_url: str) -> None:
    migrate.upgrade(empty_url)
    migrate.downgrade(empty_url, "0001")
    assert _version(empty_url) == "0001"
    engine = create_engine(empty_url)
    with engine.connect() as conn:
        columns = {c["name"] for c in inspect(conn).get_columns("vehicles")}
    engine.dispose()
    assert "last_link" not in columns
    migrate.upgrade(empty_url, "0002")
    assert _version(empty_url) == "0002"
    assert _schema_differences(empty_url) != []  # observed_until_us comes with 0003
    _up_to_head_and_current(empty_url)


def test_the_third_migration_gives_existing_nodes_a_zero_watermark_and_goes_back(
    empty_url: str,
) -> None:
    migrate.upgrade(empty_url, "0002")
    engine = create_engine(empty_url)
    with engine.begin() as conn:
        _insert_network(conn)
        conn.execute(
            text(
                "INSERT INTO node_stats (network_id, node_index, customers, non_customers) "
                "VALUES (1, 0, 3, 7), (1, 1, 0, 2)"
            )
        )
    migrate.upgrade(empty_url)
    assert _version(empty_url) == HEAD
    with engine.connect() as conn:
        rows = conn.execute(
            text(
                "SELECT node_index, customers, non_customers, observed_until_us FROM node_stats "
                "ORDER BY node_index"
            )
        ).all()
    assert [tuple(r) for r in rows] == [(0, 3, 7, 0), (1, 0, 2, 0)]
    migrate.downgrade(empty_url, "0002")
    assert _version(empty_url) == "0002"
    with engine.connect() as conn:
        columns = {c["name"] for c in inspect(conn).get_columns("node_stats")}
        kept = conn.execute(text("SELECT sum(non_customers) FROM node_stats")).scalar_one()
    engine.dispose()
    assert "observed_until_us" not in columns and kept == 9
    _up_to_head_and_current(empty_url)


def test_the_fifth_migration_starts_the_clock_s_quorum_at_the_clock_and_goes_back(
    empty_url: str,
) -> None:
    migrate.upgrade(empty_url, "0004")
    engine = create_engine(empty_url)
    with engine.begin() as conn:
        conn.execute(text("UPDATE service_state SET clock = 1234.5, started = true"))
    migrate.upgrade(empty_url)
    assert _version(empty_url) == HEAD
    query = select(
        ServiceState.clock,
        ServiceState.clock_lead_vehicle,
        ServiceState.clock_lead,
        ServiceState.clock_second,
    )
    with engine.connect() as conn:
        assert [tuple(r) for r in conn.execute(query)] == [(1234.5, None, 1234.5, None)]
    migrate.downgrade(empty_url, "0004")
    assert _version(empty_url) == "0004"
    with engine.connect() as conn:
        columns = {c["name"] for c in inspect(conn).get_columns("service_state")}
        kept = conn.execute(text("SELECT clock FROM service_state")).scalar_one()
    engine.dispose()
    assert not columns & {"clock_lead_vehicle", "clock_lead", "clock_second"} and kept == 1234.5
    _up_to_head_and_current(empty_url)


def test_the_sixth_migration_gives_existing_claims_no_owner_and_goes_back(
    empty_url: str,
) -> None:
    migrate.upgrade(empty_url, "0005")
    engine = create_engine(empty_url)
    with engine.begin() as conn:
        _insert_network(conn)
        conn.execute(
            text(
                "INSERT INTO plans (network_id, horizon, status, planner, vehicles, objective, "
                "expected, compute_ms, n_vehicles, claimed_at) "
                "VALUES (1, 7, 'computing', 'served', '[]', 0, '[]', 0, 0, 1234.5)"
            )
        )
    migrate.upgrade(empty_url)
    assert _version(empty_url) == HEAD
    query = text("SELECT horizon, status, claimed_at, claimed_by FROM plans")
    with engine.connect() as conn:
        # Claimed by a version that took no lock: no owner, so the wall-clock timeout applies.
        assert [tuple(r) for r in conn.execute(query)] == [(7, "computing", 1234.5, None)]
    migrate.downgrade(empty_url, "0005")
    assert _version(empty_url) == "0005"
    with engine.connect() as conn:
        columns = {c["name"] for c in inspect(conn).get_columns("plans")}
        kept = conn.execute(text("SELECT horizon, claimed_at FROM plans")).all()
    engine.dispose()
    assert "claimed_by" not in columns and [tuple(r) for r in kept] == [(7, 1234.5)]
    _up_to_head_and_current(empty_url)


def test_upgrades_at_the_same_time_take_turns(empty_url: str) -> None:
    """Four upgrades of an empty database released together: each waits for the migration
    lock, the first migrates, the others find the database at head."""
    barrier = threading.Barrier(4)
    errors: list[BaseException] = []

    def upgrade() -> None:
        barrier.wait(30.0)
        try:
            migrate.upgrade(empty_url)
        except BaseException as error:
            errors.append(error)

    threads = [threading.Thread(target=upgrade) for _ in range(4)]
    for t in threads:
        t.start()
    for t in threads:
        t.join(60.0)
    assert not any(t.is_alive() for t in threads)
    assert errors == []
    assert _version(empty_url) == HEAD
    assert _schema_differences(empty_url) == []


def test_the_seventh_migration_leaves_the_watched_time_to_the_next_start_which_sums_it(
    empty_url: str,
) -> None:
    """A database upgraded with a log has its nodes' watched time summed from the log at the
    service's next start (before that its rows say 0 s, and its marker says so); an empty one
    needs nothing."""
    migrate.upgrade(empty_url)
    engine = create_engine(empty_url)
    marker = select(ServiceState.node_window_time)
    with engine.connect() as conn:
        assert conn.execute(marker).scalar_one() is True  # nothing to sum
    settings = make_settings(empty_url, planner="served")
    with ViewerClient(create_app(settings, migrate_on_start=False)) as client:
        node = client.get("/v1/network").json()["nodes"][2]["id"]
        vid, auth = register(client)
        body = {
            "seq": 1,
            "event_time": 600.0,
            "node_observations": [
                {"node": node, "non_customers": 4, "window_s": 600.0, "time": 600.0}
            ],
        }
        r = client.post(f"/v1/vehicles/{vid}/observations", json=body, headers=auth)
        assert r.status_code == 200, r.text
        before = {n["node"]: n for n in client.get("/v1/posteriors/nodes").json()}[node]
    assert before["observed_s"] == 600.0
    watched = text("SELECT sum(window_us) FROM node_stats")
    migrate.downgrade(empty_url, "0006")
    migrate.upgrade(empty_url)
    with engine.connect() as conn:
        assert conn.execute(watched).scalar_one() == 0
        assert conn.execute(marker).scalar_one() is False
    with ViewerClient(create_app(settings, migrate_on_start=False)) as client:
        after = {n["node"]: n for n in client.get("/v1/posteriors/nodes").json()}[node]
    assert after == before
    with engine.connect() as conn:
        assert conn.execute(watched).scalar_one() == 600_000_000
        assert conn.execute(marker).scalar_one() is True
    engine.dispose()
