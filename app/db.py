"""Database engine and session factory, built from the settings at start-up."""

from __future__ import annotations

import sqlite3
from typing import Any

from sqlalchemy import Engine, QueuePool, create_engine, event, make_url
from sqlalchemy.exc import DBAPIError
from sqlalchemy.orm import Session, sessionmaker

__all__ = ["POOL_TIMEOUT_S", "create_db_engine", "create_session_factory", "writer_slots"]

POOL_TIMEOUT_S = 10.0
"""How long a checkout waits for a pooled connection before giving up (answered with a 503)."""
_PG_POOL_SIZE = 10


def create_db_engine(url: str, *, writer: bool = True) -> Engine:
    """An engine for `url`; SQLite gets WAL mode and a busy timeout.

    On SQLite a `writer` engine starts every transaction with ``BEGIN IMMEDIATE``, so that
    concurrent writers queue on the database lock (up to the busy timeout) instead of failing
    when a transaction that read first upgrades to a write.  Read-only work uses an engine
    with ``writer=False``: in WAL mode its transactions neither wait for nor block writers.
    """
    if not url.startswith("sqlite"):
        return create_engine(
            url,
            pool_pre_ping=True,
            pool_size=_PG_POOL_SIZE,
            max_overflow=20,
            pool_timeout=POOL_TIMEOUT_S,
        )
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
