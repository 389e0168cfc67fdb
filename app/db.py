"""Database engine and session factory, built from the settings at start-up."""

from __future__ import annotations

import sqlite3
import time
from typing import Any

from sqlalchemy import Engine, QueuePool, create_engine, event, make_url
from sqlalchemy.exc import DBAPIError, DisconnectionError
from sqlalchemy.orm import Session, sessionmaker

__all__ = [
    "IDLE_PING_S",
    "PG_POOL_SIZE",
    "POOL_TIMEOUT_S",
    "create_db_engine",
    "create_session_factory",
    "writer_slots",
]

POOL_TIMEOUT_S = 10.0
"""How long a checkout waits for a pooled connection before giving up (answered with a 503)."""
PG_POOL_SIZE = 10
"""A PostgreSQL pool's steady size unless told (readers; the service's writer has
``HAILFLEET_DB_WRITE_SLOTS``)."""
IDLE_PING_S = 1.0
"""A PostgreSQL connection that sat in the pool longer than this is pinged before it is used."""


def create_db_engine(
    url: str,
    *,
    writer: bool = True,
    idle_ping_s: float = IDLE_PING_S,
    pool_size: int = PG_POOL_SIZE,
) -> Engine:
    """An engine for `url`; SQLite gets WAL mode and a busy timeout.

    On PostgreSQL an engine that is not a `writer` reads in autocommit mode, on read-only
    connections: every statement is its own transaction (a connection can still be given
    another isolation level, as ``db rebuild --check`` gives its REPEATABLE READ).

    `pool_size` is a PostgreSQL pool's steady size (20 more may be opened for a while; a
    writer's steady size is what :func:`writer_slots` admits).  A PostgreSQL connection is
    checked (a ping, replaced if the server is gone) when it is taken from the pool after
    more than `idle_ping_s` there (:func:`_ping_when_idle`).

    On SQLite a `writer` engine starts every transaction with ``BEGIN IMMEDIATE``, so that
    concurrent writers queue on the database lock (up to the busy timeout) instead of failing
    when a transaction that read first upgrades to a write.  Read-only work uses an engine
    with ``writer=False``: in WAL mode its transactions neither wait for nor block writers.
    """
    if not url.startswith("sqlite"):
        # A reader runs each statement in a transaction of its own: under READ COMMITTED a
        # transaction's statements each see a snapshot of their own anyway, and a read is
        # then one round trip instead of three (BEGIN, the statement, ROLLBACK).  Its
        # connections are read-only, so that nothing written by mistake on one persists.
        options: dict[str, Any] = {} if writer else {"isolation_level": "AUTOCOMMIT"}
        engine = create_engine(
            url, pool_size=pool_size, max_overflow=20, pool_timeout=POOL_TIMEOUT_S, **options
        )
        if not writer:
            event.listen(engine, "connect", _read_only)
        _ping_when_idle(engine, idle_ping_s)
        return engine
    # A writer engine has one connection: at most one of its transactions can hold the
    # database lock anyway (BEGIN IMMEDIATE), and waiting threads then queue on the pool, woken
    # the moment it is returned, instead of polling the lock in SQLite's busy handler (which
    # sleeps up to 100 ms between tries).  Other processes still wait in the busy handler.
    # (In-memory databases keep SQLAlchemy's own single-connection pools.)
    database = make_url(url).database or ":memory:"
    in_memory = database == ":memory:" or "mode=memory" in url
    # A reader engine never makes a thread wait for a connection: a request that holds one
    # gives it back in its dependency's teardown, which itself needs a worker thread; with a
    # bounded pool, 40 worker threads all waiting for connections held by requests waiting
    # for a thread stalled the service for good (1,000 shuttles on SQLite).  Read connections
    # to a WAL database are cheap; past `pool_size` they are closed when given back.
    pool: dict[str, Any]
    if in_memory:
        pool = {}
    elif writer:
        pool = {"pool_size": 1, "max_overflow": 0, "pool_timeout": POOL_TIMEOUT_S}
    else:
        pool = {"pool_size": 16, "max_overflow": -1}
    engine = create_engine(url, connect_args={"check_same_thread": False, "timeout": 30}, **pool)

    @event.listens_for(engine, "connect")
    def _pragmas(dbapi_connection: Any, _record: Any) -> None:
        dbapi_connection.isolation_level = None  # let the begin hook below issue BEGIN
        cursor = dbapi_connection.cursor()
        cursor.execute("PRAGMA journal_mode=WAL")
        cursor.execute("PRAGMA synchronous=NORMAL")
        cursor.execute("PRAGMA foreign_keys=ON")
        cursor.execute("PRAGMA busy_timeout=30000")
        cursor.close()

    begin = "BEGIN IMMEDIATE" if writer else "BEGIN"

    @event.listens_for(engine, "begin")
    def _begin(conn: Any) -> None:
        # On the driver's connection: SQLAlchemy's execution context would cost several
        # times the statement.  A driver error is raised as SQLAlchemy's, as it would be.
        try:
            conn.connection.dbapi_connection.execute(begin)
        except sqlite3.Error as error:
            raise DBAPIError.instance(begin, (), error, sqlite3.Error) from error

    return engine


def _read_only(dbapi_connection: Any, _record: Any) -> None:
    """Make a new PostgreSQL connection's transactions read-only (writes fail)."""
    with dbapi_connection.cursor() as cursor:
        cursor.execute("SET default_transaction_read_only = on")
    dbapi_connection.commit()


def _ping_when_idle(engine: Engine, idle_s: float) -> None:
    """Ping a pooled connection at checkout if it was idle more than `idle_s` seconds.

    ``pool_pre_ping`` pings at every checkout: a round trip per transaction, a 14th of a
    report's on PostgreSQL.  A connection in steady use needs none: if the server went away
    under it, its next statement fails, :func:`app.store._driver.run_sql` then invalidates
    every connection of the pool made before (as SQLAlchemy does), and those are replaced at
    their next checkout.  One idle longer (the server may have restarted meanwhile) is
    pinged, and replaced if the ping finds it gone: the pool retries the checkout on a new
    connection when this hook raises :class:`~sqlalchemy.exc.DisconnectionError`.
    """
    dialect = engine.dialect

    @event.listens_for(engine, "checkin")
    def _checked_in(_dbapi_connection: Any, record: Any) -> None:
        record.info["hailfleet_idle_since"] = time.monotonic()

    @event.listens_for(engine, "checkout")
    def _checked_out(dbapi_connection: Any, record: Any, _proxy: Any) -> None:
        since = record.info.pop("hailfleet_idle_since", None)
        if since is None or time.monotonic() - since <= idle_s:
            return
        try:
            dialect.do_ping(dbapi_connection)
        except dialect.loaded_dbapi.Error as error:
            if dialect.is_disconnect(error, dbapi_connection, None):
                raise DisconnectionError(str(error)) from error
            raise


def writer_slots(engine: Engine) -> int:
    """How many write transactions on `engine` can hold a connection at once without waiting.

    One on SQLite (its writer engine has one connection: ``BEGIN IMMEDIATE`` serialises
    writers anyway), else the pool's steady size (its overflow is left to unguarded users).
    :class:`app.write_gate.WriteGate` admits this many requests to the writer at a time.
    """
    if engine.dialect.name == "sqlite":
        return 1
    pool = engine.pool
    return max(1, pool.size()) if isinstance(pool, QueuePool) else 1


def create_session_factory(engine: Engine) -> sessionmaker[Session]:
    """Sessions that keep loaded objects usable after commit."""
    return sessionmaker(engine, expire_on_commit=False)
