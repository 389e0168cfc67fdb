"""Engines: what their pools guarantee."""

from __future__ import annotations

from pathlib import Path

from sqlalchemy import text

from app.db import create_db_engine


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
