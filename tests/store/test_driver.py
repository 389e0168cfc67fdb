"""Precompiled statements run as driver SQL give what the same Core statements give."""

from __future__ import annotations

from collections.abc import Callable
from typing import Any

import pytest
from sqlalchemy import (
    Column,
    Connection,
    Integer,
    MetaData,
    String,
    Table,
    bindparam,
    case,
    create_engine,
    select,
    update,
)
from sqlalchemy.exc import IntegrityError, MultipleResultsFound, NoResultFound

from app.store._driver import Precompiled

_META = MetaData()
_T = Table(
    "t",
    _META,
    Column("id", Integer, primary_key=True),
    Column("n", Integer, nullable=False),
    Column("name", String(20), nullable=False),
)
# A bound parameter used twice and literal values compiled into the statement.
_BUMP = (
    update(_T)
    .where(_T.c.id == 1)
    .values(
        n=case((_T.c.n < bindparam("b_n"), bindparam("b_n")), else_=_T.c.n + 1),
        name="bumped",
    )
    .returning(_T.c.n)
)


@pytest.mark.parametrize("bound", [0, 10])
def test_the_same_rows_as_core(bound: int) -> None:
    engine = create_engine("sqlite://")
    _META.create_all(engine)
    results = []
    pre = Precompiled(_BUMP)
    runs: list[Callable[[Connection], Any]] = [
        lambda c: c.execute(_BUMP, {"b_n": bound}),
        lambda c: pre.execute(c, {"b_n": bound}),
    ]
    for run in runs:
        with engine.begin() as conn:
            conn.execute(_T.delete())
            conn.execute(
                _T.insert(), [{"id": 1, "n": 5, "name": "a"}, {"id": 2, "n": 7, "name": "b"}]
            )
            returned = run(conn).scalar_one()
            rows = conn.execute(select(_T).order_by(_T.c.id)).all()
            results.append((returned, rows))
    assert results[0] == results[1]
    assert results[0][0] == (10 if bound == 10 else 6)


def test_executemany_applies_every_row() -> None:
    engine = create_engine("sqlite://")
    _META.create_all(engine)
    add = Precompiled(
        update(_T).where(_T.c.id == bindparam("b_id")).values(n=_T.c.n + bindparam("b_d"))
    )
    with engine.begin() as conn:
        conn.execute(_T.insert(), [{"id": i, "n": 0, "name": "x"} for i in range(1, 4)])
        add.executemany(conn, [{"b_id": 1, "b_d": 2}, {"b_id": 3, "b_d": 5}])
        assert conn.execute(select(_T.c.n).order_by(_T.c.id)).scalars().all() == [2, 0, 5]


def test_per_dialect_statements_need_the_dialect() -> None:
    engine = create_engine("sqlite://")
    only_pg = Precompiled({"postgresql": select(_T.c.id)})
    with engine.connect() as conn, pytest.raises(ValueError, match="sqlite"):
        only_pg.execute(conn)


def test_a_missing_parameter_is_named() -> None:
    engine = create_engine("sqlite://")
    _META.create_all(engine)
    with engine.connect() as conn, pytest.raises(ValueError, match="b_n"):
        Precompiled(_BUMP).execute(conn, {})


def test_executemany_columns_applies_every_row_with_constants() -> None:
    engine = create_engine("sqlite://")
    _META.create_all(engine)
    add = Precompiled(
        update(_T)
        .where(_T.c.id == bindparam("b_id"), _T.c.name == bindparam("b_name"))
        .values(n=_T.c.n + bindparam("b_d"))
    )
    with engine.begin() as conn:
        conn.execute(_T.insert(), [{"id": i, "n": 0, "name": "x"} for i in range(1, 4)])
        add.executemany_columns(conn, {"b_id": [1, 3], "b_d": [2, 5]}, b_name="x")
        add.executemany_columns(conn, {"b_id": [2], "b_d": [7]}, b_name="other")
        assert conn.execute(select(_T.c.n).order_by(_T.c.id)).scalars().all() == [2, 0, 5]
        with pytest.raises(ValueError, match="b_name"):
            add.executemany_columns(conn, {"b_id": [1], "b_d": [1]})


def test_driver_errors_are_sqlalchemys() -> None:
    engine = create_engine("sqlite://")
    _META.create_all(engine)
    dup = Precompiled(_T.insert().values(id=bindparam("b_id"), n=0, name="x"))
    with engine.connect() as conn:
        dup.execute(conn, {"b_id": 1})
        with pytest.raises(IntegrityError):
            dup.execute(conn, {"b_id": 1})


def test_rows_of_a_statement() -> None:
    engine = create_engine("sqlite://")
    _META.create_all(engine)
    ids = Precompiled(select(_T.c.id).where(_T.c.n >= bindparam("b_n")).order_by(_T.c.id))
    with engine.begin() as conn:
        conn.execute(_T.insert(), [{"id": i, "n": i, "name": "x"} for i in range(1, 4)])
        assert ids.execute(conn, {"b_n": 2}).all() == [(2,), (3,)]
        assert ids.execute(conn, {"b_n": 3}).scalar_one() == 3
        assert ids.execute(conn, {"b_n": 9}).first() is None
        assert ids.execute(conn, {"b_n": 9}).scalar() is None
        with pytest.raises(MultipleResultsFound):
            ids.execute(conn, {"b_n": 1}).one()
        with pytest.raises(NoResultFound):
            ids.execute(conn, {"b_n": 9}).scalar_one()
