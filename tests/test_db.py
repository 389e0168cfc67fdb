"""Engines: what their pools guarantee."""

from __future__ import annotations

from collections.abc import Iterator
from pathlib import Path
from typing import Any

import psycopg
import pytest
from sqlalchemy import Connection, Engine, text
from sqlalchemy.exc import DBAPIError

from app.db import PG_POOL_SIZE, create_db_engine
from app.runtime import Runtime
from app.settings import Settings
from app.store._driver import run_sql
from app.store.sql import SqlStores
from tests.conftest import fresh_database
from tests.e2e.server import admin_exec


def test_a_sqlite_reader_never_waits_for_a_connection(tmp_path: Path) -> None:
    """More read transactions at once than the pool keeps (and than the server's 40 worker
    threads): none waits, so a thread can never block on a connection that a request holds
    until a thread frees up for its teardown."""
    engine = create_db_engine(f"sqlite:///{tmp_path / 'r.db'}", writer=False)
    held = [engine.connect() for _ in range(64)]
    try:
        assert all(c.execute(text("select 1")).scalar_one() == 1 for c in held)
    finally:
        for c in held:
            c.close()
        engine.dispose()


def test_the_sqlite_writer_has_one_connection(tmp_path: Path) -> None:
    engine = create_db_engine(f"sqlite:///{tmp_path / 'w.db'}", writer=True)
    assert engine.pool.size() == 1  # type: ignore[attr-defined]
    engine.dispose()


@pytest.fixture
def pg_url(tmp_path: Path, _pg_template: str | None) -> Iterator[str]:
    yield from fresh_database("postgres", tmp_path, _pg_template)


def _backend_pid(conn: Connection) -> int:
    return int(conn.execute(text("select pg_backend_pid()")).scalar_one())


def _terminate(url: str, pid: int) -> None:
    admin_exec(url, f"select pg_terminate_backend({pid})")


def _counting_pings(engine: Engine) -> list[int]:
    pings: list[int] = []
    ping = engine.dialect.do_ping

    def counted(dbapi_connection: Any) -> bool:
        pings.append(1)
        return ping(dbapi_connection)

    engine.dialect.do_ping = counted  # type: ignore[method-assign]
    return pings


def test_a_postgres_connection_in_steady_use_is_not_pinged(pg_url: str) -> None:
    """No round trip of its own per transaction: a connection back in the pool for less than
    the idle limit is handed out as it is."""
    engine = create_db_engine(pg_url, idle_ping_s=3600.0)
    pings = _counting_pings(engine)
    try:
        for _ in range(5):
            with engine.connect() as conn:
                conn.execute(text("select 1"))
        assert pings == []
    finally:
        engine.dispose()


def test_a_postgres_connection_that_idled_is_pinged_and_replaced_if_gone(pg_url: str) -> None:
    """The server ended the connection while it sat in the pool (a restart, an idle timeout):
    the ping at checkout finds it gone, and the caller gets a new connection, no error."""
    engine = create_db_engine(pg_url, idle_ping_s=0.0)
    pings = _counting_pings(engine)
    try:
        with engine.connect() as conn:
            first = _backend_pid(conn)
        _terminate(pg_url, first)
        with engine.connect() as conn:
            second = _backend_pid(conn)
        assert second != first
        assert pings == [1]
    finally:
        engine.dispose()


def test_a_disconnect_in_use_replaces_every_older_connection(pg_url: str) -> None:
    """A statement that finds the server gone fails (its request with it) and marks every pooled
    connection made before it: they are replaced at their next checkout, without a ping and
    without failing a request each."""
    engine = create_db_engine(pg_url, idle_ping_s=3600.0)
    try:
        a, b = engine.connect(), engine.connect()
        pids = {_backend_pid(a), _backend_pid(b)}
        a.commit()
        b.close()  # back in the pool, older than the disconnect below
        for pid in pids:
            _terminate(pg_url, pid)
        with pytest.raises(DBAPIError) as failed:
            run_sql(a, "select 1", (), many=False)
        assert failed.value.connection_invalidated
        a.close()
        for _ in range(2):
            with engine.connect() as conn:
                assert _backend_pid(conn) not in pids
    finally:
        engine.dispose()


def test_a_postgres_read_is_one_round_trip_and_cannot_write(pg_url: str) -> None:
    """The reader opens no transaction (no BEGIN before a read, no ROLLBACK after it: one
    round trip), and its connections refuse writes, which autocommit would otherwise keep."""
    stores = SqlStores.connect(pg_url, route_links=4)
    try:
        with stores.read() as store:
            store.state()
            dbapi = store.session.connection().connection.dbapi_connection
            assert dbapi is not None
            assert dbapi.info.transaction_status == psycopg.pq.TransactionStatus.IDLE
            with pytest.raises(DBAPIError, match="read-only transaction"):
                store.bump_fleet()
        with stores.write() as store:
            before = store.state().revision
            store.bump_fleet()
        with stores.read() as store:
            assert store.state().revision == before + 1
    finally:
        stores.dispose()


def test_a_replica_runs_as_many_postgres_writes_at_once_as_its_write_slots(pg_url: str) -> None:
    """``HAILFLEET_DB_WRITE_SLOTS`` sizes the writer pool and so the write gate; the reader's
    pool keeps its own size."""
    for slots in (1, 4, 7):
        runtime = Runtime.create(
            Settings(database_url=pg_url, admin_token="a" * 16, db_write_slots=slots)
        )
        try:
            assert runtime.stores.writer_slots == slots
            assert runtime.write_gate.slots == slots
            assert runtime.stores.reader.pool.size() == PG_POOL_SIZE  # type: ignore[attr-defined]
        finally:
            runtime.stores.dispose()
