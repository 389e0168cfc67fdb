"""Driver-level execution of compiled statements: SQLAlchemy's error translation and
disconnect handling without its per-statement execution context.

:class:`Precompiled` compiles a Core statement once per dialect and runs its text on the
DB-API cursor of a connection, in that connection's transaction; :class:`Rows` holds what it
fetched.  Used for the hot statements of :mod:`app.store.sql`.
"""

from __future__ import annotations

from collections.abc import Sequence
from itertools import repeat
from typing import Any

from sqlalchemy import Connection, Dialect
from sqlalchemy.exc import DBAPIError, MultipleResultsFound, NoResultFound
from sqlalchemy.sql.elements import ClauseElement

__all__ = ["Precompiled", "Rows", "run_sql"]


class Precompiled:
    """A Core statement compiled once per dialect and run as driver SQL.

    The hot statements of ingest take only bound parameters, so their SQL never changes;
    running the compiled text on the DB-API cursor of the connection, in its transaction, skips
    SQLAlchemy's compilation-cache lookup, parameter processing and execution context (about
    three quarters of a statement's cost on SQLite) while keeping its error translation and
    disconnect handling.  Cursor execution events do not fire for these statements.  The
    parameter values must be what the driver takes as they are (numbers, strings, bools): no
    bind processors run.

    Parameters
    ----------
    statements
        One statement for every dialect, or a statement per dialect name.
    """

    def __init__(self, statements: ClauseElement | dict[str, ClauseElement]) -> None:
        self._statements = statements
        self._compiled: dict[str, tuple[str, tuple[str, ...] | None, dict[str, Any]]] = {}

    def _sql(self, dialect: Dialect) -> tuple[str, tuple[str, ...] | None, dict[str, Any]]:
        entry = self._compiled.get(dialect.name)
        if entry is None:
            stmt = self._statements
            if isinstance(stmt, dict):
                if dialect.name not in stmt:
                    raise ValueError(f"no statement for the dialect {dialect.name!r}")
                stmt = stmt[dialect.name]
            compiled: Any = stmt.compile(dialect=dialect)
            fixed = {n: b.value for b, n in compiled.bind_names.items() if not b.required}
            order = tuple(compiled.positiontup) if compiled.positional else None
            entry = (compiled.string, order, fixed)
            self._compiled[dialect.name] = entry
        return entry

    def _args(self, order: tuple[str, ...] | None, fixed: dict[str, Any], params: Any) -> Any:
        values = {**fixed, **params} if fixed else params
        try:
            return values if order is None else tuple(values[name] for name in order)
        except KeyError as missing:
            raise ValueError(f"params: no value for the bound parameter {missing}") from None

    def execute(self, conn: Connection, params: dict[str, Any] | None = None) -> Rows:
        """Run the statement on `conn` with `params` (by bind name); returns its rows."""
        sql, order, fixed = self._sql(conn.dialect)
        return run_sql(conn, sql, self._args(order, fixed, params or {}), many=False)

    def executemany(self, conn: Connection, rows: list[dict[str, Any]]) -> None:
        """Run the statement once per parameter row, as one driver ``executemany``."""
        sql, order, fixed = self._sql(conn.dialect)
        run_sql(conn, sql, [self._args(order, fixed, row) for row in rows], many=True)

    def executemany_columns(
        self, conn: Connection, columns: dict[str, list[Any]], **constants: Any
    ) -> None:
        """:meth:`executemany` with the rows given as columns (equal lengths) and `constants`
        for the parameters that are the same in every row: no dictionary per row."""
        sql, order, fixed = self._sql(conn.dialect)
        values = {**fixed, **constants}
        names = tuple(order) if order is not None else (*values, *columns)
        try:
            series = [columns[n] if n in columns else repeat(values[n]) for n in names]
        except KeyError as missing:
            raise ValueError(f"columns: no value for the bound parameter {missing}") from None
        rows = zip(*series, strict=False)
        run_sql(
            conn,
            sql,
            list(rows) if order is not None else [dict(zip(names, r, strict=True)) for r in rows],
            many=True,
        )


class Rows:
    """The rows a :class:`Precompiled` statement returned (all fetched)."""

    __slots__ = ("_rows",)

    def __init__(self, rows: Sequence[Any]) -> None:
        self._rows = rows

    def all(self) -> list[Any]:
        """Every row."""
        return list(self._rows)

    def first(self) -> Any:
        """The first row, or None."""
        return self._rows[0] if self._rows else None

    def one(self) -> Any:
        """The only row; :class:`sqlalchemy.exc.NoResultFound` or
        :class:`sqlalchemy.exc.MultipleResultsFound` otherwise."""
        if len(self._rows) != 1:
            if not self._rows:
                raise NoResultFound("no row was found when one was required")
            raise MultipleResultsFound("multiple rows were found when one was required")
        return self._rows[0]

    def scalar(self) -> Any:
        """The first column of the first row, or None."""
        return self._rows[0][0] if self._rows else None

    def scalar_one(self) -> Any:
        """The first column of the only row."""
        return self.one()[0]


def run_sql(conn: Connection, sql: str, args: Any, *, many: bool) -> Rows:
    """`sql` on the DB-API cursor of `conn`'s connection, in `conn`'s transaction (begun as
    SQLAlchemy would, so its ``begin`` hooks run).  SQLAlchemy's execution context is
    skipped (a fixed cost per statement); DB-API errors are raised as SQLAlchemy's, and a
    disconnect invalidates the connection and the pool's older ones, as
    :meth:`Connection.execute` does."""
    if not conn.in_transaction():
        conn.begin()
    dbapi_conn = conn.connection.dbapi_connection
    assert dbapi_conn is not None, "a connection in a transaction has a DB-API connection"
    cursor = dbapi_conn.cursor()
    dialect = conn.dialect
    try:
        if many:
            cursor.executemany(sql, args)
            rows: Sequence[Any] = ()
        else:
            cursor.execute(sql, args)
            rows = cursor.fetchall() if cursor.description is not None else ()
    except dialect.loaded_dbapi.Error as error:
        invalidated = dialect.is_disconnect(error, dbapi_conn, cursor)
        if invalidated:
            # As SQLAlchemy's own execution does: the server is likely gone for every
            # connection made before this one, so the pool replaces them all at checkout.
            conn.engine.pool._invalidate(conn.connection, error)
            conn.invalidate(error)
        raise DBAPIError.instance(
            sql,
            args,
            error,
            dialect.loaded_dbapi.Error,
            connection_invalidated=invalidated,
            dialect=dialect,
        ) from error
    finally:
        if not conn.invalidated:
            cursor.close()
    return Rows(rows)
