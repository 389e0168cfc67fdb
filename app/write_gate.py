"""Turns at the database writer: how many requests may hold a write transaction at once."""

from __future__ import annotations

import math
from collections.abc import AsyncIterator
from contextlib import asynccontextmanager

import anyio
from anyio.lowlevel import RunVar

from app.engine._validation import integer
from app.errors import Unavailable

__all__ = ["WriteGate"]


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
        integer(slots, "slots", low=1, allow_numpy=False)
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
