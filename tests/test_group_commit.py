"""Group commit: jobs that wait together share a transaction, each applied whole or not at all."""

from __future__ import annotations

import asyncio
from collections.abc import Callable, Iterator
from typing import Any

import anyio
import pytest
from sqlalchemy import select
from sqlalchemy.exc import OperationalError
from sqlalchemy.orm import Session, sessionmaker

from app.db import create_db_engine, create_session_factory, writer_slots
from app.errors import Invalid, Unavailable
from app.group_commit import GroupCommit
from app.main import create_app
from app.models import Vehicle
from app.store.sql import SqlStore, SqlStores
from app.write_gate import WriteGate
from tests.conftest import make_settings


@pytest.fixture
def factory(database_url: str) -> Iterator[sessionmaker[Session]]:
    engine = create_db_engine(database_url)
    yield create_session_factory(engine)
    engine.dispose()


def _group_commit(
    factory: sessionmaker[Session], *, max_group: int, timeout: float = 5.0
) -> GroupCommit:
    bind = factory.kw["bind"]
    gate = WriteGate(writer_slots(bind), timeout=timeout)
    stores = SqlStores(bind, bind, route_links=5)
    stores.session_factory = factory  # the test's sessions (some break on purpose)
    return GroupCommit(gate, stores, max_group=max_group)


def _names(factory: sessionmaker[Session]) -> list[str]:
    with factory() as session:
        return sorted(session.scalars(select(Vehicle.id)))


Trace = list[tuple[str, SqlStore]]  # the store object itself: its id is reused once freed


def _register(name: str, trace: Trace, *, fail: bool = False) -> Callable[[SqlStore], str]:
    """A job that adds vehicle `name` (and then fails, if asked), noting its transaction."""

    def job(store: SqlStore) -> str:
        trace.append((name, store))
        store.add_vehicle(name, name, "0" * 64)
        if fail:
            raise Invalid(f"{name} refused", field="name")
        return name

    return job


async def _together(
    gc: GroupCommit, jobs: list[Callable[[SqlStore], Any]]
) -> list[tuple[bool, Any]]:
    """Queue every job while the gate is held, so they wait together; their outcomes."""
    outcomes: list[tuple[bool, Any]] = [(False, None)] * len(jobs)

    async def one(i: int) -> None:
        try:
            outcomes[i] = (True, await gc.run(jobs[i]))
        except Exception as error:
            outcomes[i] = (False, error)

    async with anyio.create_task_group() as tg, gc.gate.turn():
        for i in range(len(jobs)):
            tg.start_soon(one, i)
        await anyio.wait_all_tasks_blocked()
    return outcomes


def _groups(trace: Trace) -> list[list[str]]:
    groups: dict[int, list[str]] = {}
    for name, store in trace:
        groups.setdefault(id(store), []).append(name)
    return list(groups.values())


def test_max_group_is_validated() -> None:
    gate = WriteGate(1, timeout=1.0)
    for bad in (0, -1, True, 1.5):
        with pytest.raises(ValueError, match="max_group"):
            GroupCommit(gate, None, max_group=bad)  # type: ignore[arg-type]


def test_jobs_that_wait_together_commit_together_and_fail_alone(
    factory: sessionmaker[Session],
) -> None:
    gc = _group_commit(factory, max_group=8)
    trace: Trace = []
    jobs = [
        _register("a", trace),
        _register("b", trace, fail=True),
        _register("c", trace),
    ]
    outcomes = anyio.run(_together, gc, jobs)
    if gc.gate.slots == 1:
        assert _groups(trace) == [["a", "b", "c"]]  # one transaction, in queue order
    assert outcomes[0] == (True, "a")
    assert outcomes[2] == (True, "c")
    assert not outcomes[1][0] and isinstance(outcomes[1][1], Invalid)
    assert _names(factory) == ["a", "c"]  # b's insert was undone, and only b's


def test_a_group_holds_at_most_max_group_jobs(sqlite_url: str) -> None:
    engine = create_db_engine(sqlite_url)
    factory = create_session_factory(engine)
    gc = _group_commit(factory, max_group=2)
    trace: Trace = []
    names = ["a", "b", "c", "d", "e"]
    outcomes = anyio.run(_together, gc, [_register(n, trace) for n in names])
    assert outcomes == [(True, n) for n in names]
    assert _groups(trace) == [["a", "b"], ["c", "d"], ["e"]]
    assert _names(factory) == names
    engine.dispose()


def test_a_job_alone_fails_without_a_savepoint(factory: sessionmaker[Session]) -> None:
    gc = _group_commit(factory, max_group=1)
    trace: Trace = []

    async def main() -> None:
        with pytest.raises(Invalid):
            await gc.run(_register("a", trace, fail=True))
        assert await gc.run(_register("b", trace)) == "b"

    anyio.run(main)
    assert _names(factory) == ["b"]


def test_a_failed_commit_fails_every_job_and_applies_none(sqlite_url: str) -> None:
    engine = create_db_engine(sqlite_url)

    class Broken(Session):
        def commit(self) -> None:
            raise OperationalError("COMMIT", (), Exception("disk I/O error"))

    factory = sessionmaker(engine, class_=Broken, expire_on_commit=False)
    gc = _group_commit(factory, max_group=8)
    trace: Trace = []
    outcomes = anyio.run(_together, gc, [_register("a", trace), _register("b", trace, fail=True)])
    assert not outcomes[0][0] and isinstance(outcomes[0][1], OperationalError)
    assert not outcomes[1][0] and isinstance(outcomes[1][1], Invalid)  # its own error
    assert _names(create_session_factory(engine)) == []
    engine.dispose()


def test_jobs_get_a_503_when_no_turn_comes_and_nothing_is_done(
    factory: sessionmaker[Session],
) -> None:
    gc = _group_commit(factory, max_group=8, timeout=0.2)
    trace: Trace = []
    outcomes: list[Any] = []

    async def main() -> None:
        async def one(name: str) -> None:
            try:
                outcomes.append(await gc.run(_register(name, trace)))
            except Unavailable as error:
                outcomes.append(error)

        async with (
            anyio.create_task_group() as tg,
            gc.gate.turn(),
            anyio.create_task_group() as held,
        ):
            # Every slot of the gate taken, so no drainer gets a turn.
            for _ in range(gc.gate.slots - 1):
                held.start_soon(_hold, gc.gate)
            await anyio.wait_all_tasks_blocked()
            for name in ("a", "b"):
                tg.start_soon(one, name)
            await anyio.sleep(0.5)
            held.cancel_scope.cancel()

    anyio.run(main)
    assert len(outcomes) == 2 and all(isinstance(o, Unavailable) for o in outcomes)
    assert trace == []
    assert _names(factory) == []


async def _hold(gate: WriteGate) -> None:
    async with gate.turn():
        await anyio.sleep_forever()


def test_a_cancelled_request_s_job_still_commits(sqlite_url: str) -> None:
    engine = create_db_engine(sqlite_url)
    factory = create_session_factory(engine)
    gc = _group_commit(factory, max_group=8)
    trace: Trace = []

    async def main() -> None:
        async with anyio.create_task_group() as tg, gc.gate.turn():
            tg.start_soon(gc.run, _register("a", trace))
            await anyio.wait_all_tasks_blocked()
            tg.cancel_scope.cancel()  # the request goes away; its job was queued
        # Not lost: the queued job runs in the next group.
        assert await gc.run(_register("b", trace)) == "b"

    anyio.run(main)
    assert _names(factory) == ["a", "b"]
    engine.dispose()


def test_transactions_are_shared_only_on_sqlite(database_url: str) -> None:
    app = create_app(make_settings(database_url), migrate_on_start=False)
    runtime = app.state.runtime
    shared = runtime.stores.dialect == "sqlite"
    assert runtime.group_commit.max_group == (runtime.settings.group_commit_max if shared else 1)
    runtime.stores.dispose()


def test_a_job_queued_as_the_last_drainer_finishes_still_runs(sqlite_url: str) -> None:
    """The drainer leaves the set before it ends: no loop turn in which a new job would find
    the only slot taken by a drainer that will never look at the queue again."""
    engine = create_db_engine(sqlite_url)
    gc = _group_commit(create_session_factory(engine), max_group=8)
    trace: Trace = []

    async def main() -> None:
        first = asyncio.ensure_future(gc.run(_register("a", trace)))
        state = gc._loop_state()
        while not first.done():  # one loop turn at a time
            await asyncio.sleep(0)
            assert not any(d.done() for d in state.drainers), "a finished drainer holds a slot"
        with anyio.fail_after(5.0):
            assert await gc.run(_register("b", trace)) == "b"

    anyio.run(main)
    engine.dispose()


def test_a_broken_transaction_fails_its_group_and_the_queue_goes_on(sqlite_url: str) -> None:
    engine = create_db_engine(sqlite_url)
    broken = {"on": True}

    class Flaky(Session):
        """The first transaction cannot commit, nor roll back."""

        def commit(self) -> None:
            if broken["on"]:
                raise OperationalError("COMMIT", (), Exception("disk I/O error"))
            super().commit()

        def rollback(self) -> None:
            if broken["on"]:
                broken["on"] = False
                raise OperationalError("ROLLBACK", (), Exception("disk I/O error"))
            super().rollback()

    gc = _group_commit(sessionmaker(engine, class_=Flaky), max_group=1)
    trace: Trace = []

    async def main() -> list[tuple[bool, Any]]:
        with anyio.fail_after(5.0):  # b waits behind a's broken group, and is not stranded
            return await _together(gc, [_register("a", trace), _register("b", trace)])

    outcomes = anyio.run(main)
    assert not outcomes[0][0] and "ROLLBACK" in str(outcomes[0][1])
    assert outcomes[1] == (True, "b")
    assert _names(create_session_factory(engine)) == ["b"]
    engine.dispose()
