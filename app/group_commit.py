"""Group commit: write requests that arrive together share one transaction and one commit.

On a single SQLite writer most of a small write is fixed cost (a turn at the write gate, a hop
to a worker thread, a session, ``BEGIN IMMEDIATE``, ``COMMIT``), paid once per request.
:class:`GroupCommit` pays it once per group instead: requests queue their job on the event
loop; a drainer takes a turn at the gate, then runs every job that is waiting (up to a limit)
in one transaction on one worker thread, each job in its own savepoint, and commits.  Each job
is still applied whole or not at all: one that raises is rolled back to its savepoint and gets
its error; the others are unaffected.  Results are delivered only after the commit, so an
acknowledged write is a committed write; if the commit fails every job of the group fails and
none was applied.
"""

from __future__ import annotations

import asyncio
from collections import deque
from collections.abc import Callable
from dataclasses import dataclass, field
from typing import Any, Generic, TypeVar

import anyio.to_thread
from anyio.lowlevel import RunVar

from app.engine._validation import integer
from app.store.sql import SqlStore, SqlStores
from app.write_gate import WriteGate

__all__ = ["GroupCommit"]

T = TypeVar("T")
Job = Callable[[SqlStore], Any]


@dataclass
class _Queued(Generic[T]):
    job: Callable[[SqlStore], T]
    future: asyncio.Future[T]


@dataclass
class _LoopState:
    """What one event loop's requests share: the waiting jobs and the running drainers."""

    waiting: deque[_Queued[Any]] = field(default_factory=deque)
    drainers: set[asyncio.Task[None]] = field(default_factory=set)


class GroupCommit:
    """Runs write jobs in shared transactions, at most `max_group` per transaction.

    Parameters
    ----------
    gate
        The write gate: a drainer holds a turn while its transaction is open, so groups share
        the writer with every other write of the service.  At most ``gate.slots`` drainers run.
    stores
        The database the transactions are opened on.
    max_group
        The most jobs in one transaction; 1 gives every job its own (no savepoints).

    Examples
    --------
    In a request, ``ack = await group_commit.run(lambda store: ingest(store, ...))``: the job
    runs on a worker thread and must not commit; its result is returned once committed.
    """

    def __init__(
        self,
        gate: WriteGate,
        stores: SqlStores,
        *,
        max_group: int,
    ) -> None:
        self.gate = gate
        self.max_group = integer(max_group, "max_group", low=1, allow_numpy=False)
        self._stores = stores
        self._state: RunVar[_LoopState] = RunVar(f"hailfleet_group_commit_{id(self)}")

    def _loop_state(self) -> _LoopState:
        try:
            return self._state.get()
        except LookupError:
            state = _LoopState()
            self._state.set(state)
            return state

    async def run(self, job: Callable[[SqlStore], T]) -> T:
        """`job`'s result once its transaction has committed, or the error it raised.

        :class:`app.errors.Unavailable` (nothing done) when no turn at the gate came within
        its timeout.  The job may run with other jobs before and after it in its transaction:
        it must not commit, and sees what they wrote (as if they ran just before it).
        """
        state = self._loop_state()
        future: asyncio.Future[T] = asyncio.get_running_loop().create_future()
        state.waiting.append(_Queued(job, future))
        if len(state.drainers) < self.gate.slots:
            task = asyncio.get_running_loop().create_task(self._drain(state))
            state.drainers.add(task)
            task.add_done_callback(state.drainers.discard)  # also if it never ran
        try:
            # Shielded: a cancelled request's job may be running already; it finishes anyway.
            return await asyncio.shield(future)
        except asyncio.CancelledError:
            future.add_done_callback(_retrieve)
            raise

    async def _drain(self, state: _LoopState) -> None:
        try:
            while state.waiting:
                group: list[_Queued[Any]] = []
                try:
                    async with self.gate.turn():
                        taken = min(len(state.waiting), self.max_group)
                        group = [state.waiting.popleft() for _ in range(taken)]
                        if not group:  # another drainer took them
                            return
                        outcomes = await anyio.to_thread.run_sync(self._commit, group)
                except Exception as error:
                    if not group:
                        # No turn came in time (Unavailable: the writer is overloaded) or the
                        # gate broke: shed every waiting job (each gets the error; none was
                        # done) rather than queue more behind them.
                        while state.waiting:
                            _deliver(state.waiting.popleft(), (False, error))
                        return
                    outcomes = [(False, error)] * len(group)  # _commit itself broke
                except BaseException as error:  # cancelled: the loop is shutting down
                    for queued in group:
                        _deliver(queued, (False, error))
                    raise
                for queued, outcome in zip(group, outcomes, strict=True):
                    _deliver(queued, outcome)
        finally:
            # Before the task ends, with no await since the last look at the queue: a job
            # queued after that look finds a free drainer slot and starts its own drainer.
            state.drainers.discard(asyncio.current_task())

    def _commit(self, group: list[_Queued[Any]]) -> list[tuple[bool, Any]]:
        """Run `group` in one transaction (on a worker thread); (ok, result or error) each."""
        outcomes: list[tuple[bool, Any]] = []
        with self._stores.session_factory() as session:
            store = self._stores.on(session)
            try:
                if len(group) == 1:
                    outcomes.append(_attempt(group[0].job, store))
                    if not outcomes[0][0]:
                        session.rollback()
                        return outcomes
                else:
                    for queued in group:
                        store.savepoint()
                        outcome = _attempt(queued.job, store)
                        if outcome[0]:
                            store.release_savepoint()
                        else:
                            store.rollback_to_savepoint()
                            session.expunge_all()
                        outcomes.append(outcome)
                session.commit()
            except Exception as error:
                session.rollback()
                # Nothing of the group was applied: the jobs that had succeeded, and any not
                # run yet, fail with the group's error; those that had failed keep their own.
                done = outcomes + [(False, error)] * (len(group) - len(outcomes))
                return [(False, error) if ok else (False, value) for ok, value in done]
        return outcomes


def _attempt(job: Job, store: SqlStore) -> tuple[bool, Any]:
    try:
        return True, job(store)
    except Exception as error:
        return False, error


def _deliver(queued: _Queued[Any], outcome: tuple[bool, Any]) -> None:
    future = queued.future
    if future.done():
        return
    ok, value = outcome
    if ok:
        future.set_result(value)
    elif isinstance(value, asyncio.CancelledError):
        future.cancel()
    else:
        future.set_exception(value)


def _retrieve(future: asyncio.Future[Any]) -> None:
    """Marks the outcome of a job whose request went away as seen (no 'never retrieved')."""
    if not future.cancelled():
        future.exception()
