"""What the running service shares between requests, built once at start-up."""

from __future__ import annotations

import json
import math
import threading
from collections.abc import AsyncIterator
from contextlib import asynccontextmanager
from dataclasses import dataclass, field

import anyio
from anyio.lowlevel import RunVar
from sqlalchemy import Engine, select
from sqlalchemy.orm import Session, sessionmaker

from app.db import POOL_TIMEOUT_S, writer_slots
from app.engine import Network
from app.errors import Unavailable
from app.group_commit import GroupCommit
from app.models import NetworkRecord
from app.observability import Metrics
from app.settings import Settings
from app.store.sql import SqlStores

__all__ = ["NetworkCache", "Runtime", "WriteGate"]


class NetworkCache:
    """Engine networks by record id: building one (all-pairs travel times) is not free."""

    def __init__(self, route_links: int) -> None:
        self._route_links = route_links
        self._built: dict[int, Network] = {}
        self._records: dict[int, NetworkRecord] = {}
        self._lock = threading.Lock()

    def get(self, record: NetworkRecord) -> Network:
        """The engine network of `record`, built on first use."""
        with self._lock:
            net = self._built.get(record.id)
            if net is None:
                net = Network.from_dict(json.loads(record.data), route_links=self._route_links)
                self._built[record.id] = net
            return net

    def current(self, session: Session) -> tuple[NetworkRecord, Network]:
        """The current network record and its engine network.

        Only the current record's id is read on every call; the record itself (with its JSON)
        is loaded once per id and kept, detached: records never change once written.
        """
        record_id = session.scalars(select(NetworkRecord.id).where(NetworkRecord.current)).one()
        with self._lock:
            record = self._records.get(record_id)
        if record is None:
            record = session.get_one(NetworkRecord, record_id)
            session.expunge(record)
            with self._lock:
                self._records[record_id] = record
        return record, self.get(record)


class WriteGate:
    """Turns at the database writer, taken on the event loop before any thread-pool work.

    A request that may write (or plan and assign) holds a turn for as long as it may hold a
    writer connection, so at most `slots` of them run at once: their connection checkouts never
    wait, and no more than ``slots - 1`` worker threads can wait on a database lock that
    another turn holds, so the holder always finds a thread to finish in.  Those waiting for a
    turn wait on the event loop and occupy no thread.  Waiting longer than `timeout` seconds
    (``None``: no limit) raises :class:`app.errors.Unavailable` (503): nothing was done.

    A turn is not reentrant: a request takes at most one (see :mod:`app.deps`).  The semaphore
    is made per event loop, so one gate serves any number of loops (each admitting `slots`).
    """

    def __init__(self, slots: int, *, timeout: float | None) -> None:
        if isinstance(slots, bool) or not isinstance(slots, int) or slots < 1:
            raise ValueError(f"slots must be a positive integer, got {slots!r}")
        if timeout is not None and not (math.isfinite(timeout) and timeout > 0):
            raise ValueError(f"timeout must be positive and finite or None, got {timeout!r}")
        self.slots = slots
        self.timeout = timeout
        self._semaphores: RunVar[anyio.Semaphore] = RunVar(f"hailfleet_write_gate_{id(self)}")

    def _semaphore(self) -> anyio.Semaphore:
        try:
            return self._semaphores.get()
        except LookupError:
            semaphore = anyio.Semaphore(self.slots)
            self._semaphores.set(semaphore)
            return semaphore

    @asynccontextmanager
    async def turn(self, *, bounded: bool = True) -> AsyncIterator[None]:
        """Hold a turn for the body of the ``async with``.

        With ``bounded=False`` the wait has no limit (for streams: no client is waiting on a
        response, and giving up would only close the connection).
        """
        semaphore = self._semaphore()
        with anyio.move_on_after(self.timeout if bounded else None) as waited:
            await semaphore.acquire()
        if waited.cancelled_caught:
            raise Unavailable(
                f"the service is overloaded: no turn at the database writer in {self.timeout} s"
            )
        try:
            yield
        finally:
            semaphore.release()


@dataclass
class Runtime:
    """Settings, database and caches of one service process.

    ``session_factory`` opens write transactions, ``read_factory`` read-only ones (on SQLite
    they differ in how a transaction begins; see :func:`app.db.create_db_engine`).  Requests
    that may write take a turn at ``write_gate`` first (see :class:`WriteGate`); observation
    batches go through ``group_commit``, which takes the turns for them.

    Group commit shares transactions only on SQLite (at most ``group_commit_max`` jobs each):
    its one writer runs them one after another anyway.  On PostgreSQL each job keeps its own
    transaction: concurrent groups would take their row locks in no common order and could
    deadlock each other.
    """

    settings: Settings
    engine: Engine
    session_factory: sessionmaker[Session]
    read_factory: sessionmaker[Session]
    metrics: Metrics = field(default_factory=Metrics)
    networks: NetworkCache = field(init=False)
    stores: SqlStores = field(init=False)
    write_gate: WriteGate = field(init=False)
    group_commit: GroupCommit = field(init=False)

    def __post_init__(self) -> None:
        self.write_gate = WriteGate(writer_slots(self.engine), timeout=POOL_TIMEOUT_S)
        self.networks = NetworkCache(self.settings.route_links)
        self.stores = SqlStores(self.session_factory, self.read_factory, self.networks)
        shared = self.engine.dialect.name == "sqlite"
        self.group_commit = GroupCommit(
            self.write_gate,
            self.session_factory,
            self.networks,
            max_group=self.settings.group_commit_max if shared else 1,
        )
