"""Alembic migrations applied programmatically (start-up, ``hailfleet db upgrade``, tests).

Every run is one transaction that begins with the database's migration lock, so replicas
that start together take turns and the later finds the work done (the version table at
head): on PostgreSQL the transaction advisory lock :data:`MIGRATION_LOCK`, on SQLite the
database's write lock (``BEGIN IMMEDIATE``; SQLite's DDL is transactional too).  Alembic runs
on that transaction's connection (``migrations/env.py``), and the commit releases the lock.
A migration that fails leaves the database as it was.
"""

from __future__ import annotations

import sqlite3
import time
from collections.abc import Iterator
from contextlib import contextmanager
from pathlib import Path
from typing import Any

from alembic import command
from alembic.config import Config
from sqlalchemy import (
    BigInteger,
    Connection,
    NullPool,
    bindparam,
    create_engine,
    event,
    func,
    select,
)

import migrations

__all__ = ["MIGRATIONS", "MIGRATION_LOCK", "downgrade", "upgrade"]

# The migrations ship as a package of their own, so an installed (non-editable) copy finds them.
MIGRATIONS = Path(migrations.__file__).resolve().parent

MIGRATION_LOCK = 0x6861_696C_6D69_6772
"""The key of the PostgreSQL advisory lock migrations run under: any fixed 64-bit number
("hailmigr"), distinct from the node windows' lock (:data:`app.store.sql.NODE_WINDOWS_LOCK`)."""

_LOCK = select(func.pg_advisory_xact_lock(bindparam("key", type_=BigInteger)))
_BUSY_TIMEOUT_S = 60.0


def _config(url: str, connection: Connection) -> Config:
    cfg = Config()
    cfg.set_main_option("script_location", str(MIGRATIONS))
    cfg.set_main_option("sqlalchemy.url", url.replace("%", "%%"))
    cfg.attributes["connection"] = connection
    return cfg


@contextmanager
def _locked(url: str) -> Iterator[Connection]:
    """A connection to `url` in a transaction that holds the migration lock; committed when
    the block ends, rolled back if it raises."""
    sqlite = url.startswith("sqlite")
    # On SQLite: no foreign-key enforcement (batch migrations copy tables that others refer
    # to, as Alembic's own engine would), and the later starter waits for the lock.
    options: dict[str, Any] = {"connect_args": {"timeout": _BUSY_TIMEOUT_S}} if sqlite else {}
    engine = create_engine(url, poolclass=NullPool, **options)
    if sqlite:

        @event.listens_for(engine, "connect")
        def _connect(dbapi_connection: Any, _record: Any) -> None:
            dbapi_connection.isolation_level = None  # the begin hook below issues BEGIN
            _wal(dbapi_connection)

        @event.listens_for(engine, "begin")
        def _begin(conn: Connection) -> None:
            conn.exec_driver_sql("BEGIN IMMEDIATE")

    try:
        with engine.connect() as connection, connection.begin():
            if not sqlite:
                connection.execute(_LOCK, {"key": MIGRATION_LOCK})
            yield connection
    finally:
        engine.dispose()


def _wal(dbapi_connection: sqlite3.Connection) -> None:
    """Put a SQLite database in WAL mode, as :func:`app.db.create_db_engine`'s connections
    expect it, before it is migrated.

    Switching a new database to WAL needs it to itself, and fails at once when another
    connection holds a lock (the busy handler does not wait for it): replicas starting
    together on a new file would fail so, here or in their first connection.  Once it is in
    WAL mode, asking again is a no-op that needs no lock.
    """
    deadline = time.monotonic() + _BUSY_TIMEOUT_S
    while True:
        try:
            dbapi_connection.execute("PRAGMA journal_mode=WAL")
            return
        except sqlite3.OperationalError as error:
            if error.sqlite_errorcode != sqlite3.SQLITE_BUSY or time.monotonic() > deadline:
                raise
            time.sleep(0.01)


def upgrade(url: str, revision: str = "head") -> None:
    """Upgrade the database at `url` to `revision`, under the migration lock.

    Parameters
    ----------
    url
        The database's SQLAlchemy URL.
    revision
        The Alembic revision to reach (``"head"``: the latest).
    """
    with _locked(url) as connection:
        command.upgrade(_config(url, connection), revision)


def downgrade(url: str, revision: str = "base") -> None:
    """Downgrade the database at `url` to `revision`, under the migration lock.

    Parameters
    ----------
    url
        The database's SQLAlchemy URL.
    revision
        The Alembic revision to go back to (``"base"``: an empty schema).
    """
    with _locked(url) as connection:
        command.downgrade(_config(url, connection), revision)
