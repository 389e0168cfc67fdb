"""A small, pure discrete-event core in the manner of SimPy's environment.

Events are callables scheduled at a simulated time with an integer priority; they run in
``(time, priority, seq)`` order, where ``seq`` is the order in which they were scheduled, so
ties are broken the same way on every run.  No wall clock, no threads: the caller decides how
far to advance.
"""

from __future__ import annotations

import heapq
import math
from collections.abc import Callable
from typing import Any

from app.engine._validation import real_number

__all__ = ["EventQueue"]


class EventQueue:
    """Pending events ordered by ``(time, priority, seq)``.

    Parameters
    ----------
    start : float, default 0.0
        Initial simulated time, finite.

    Raises
    ------
    ValueError
        If `start` is not a finite number.

    Examples
    --------
    >>> q = EventQueue()
    >>> out = []
    >>> q.schedule(2.0, 0, out.append, "b")
    >>> q.schedule(1.0, 5, out.append, "a")
    >>> q.schedule(2.0, 0, out.append, "c")
    >>> q.run_until(10.0), out, q.now
    (3, ['a', 'b', 'c'], 10.0)
    """

    __slots__ = ("_heap", "_now", "_seq")

    def __init__(self, start: float = 0.0) -> None:
        now = real_number(start, "start")
        if not math.isfinite(now):
            raise ValueError(f"start must be finite, got {start}")
        self._heap: list[tuple[float, int, int, Callable[..., None], tuple[Any, ...]]] = []
        self._now = now
        self._seq = 0

    @property
    def now(self) -> float:
        """The current simulated time: that of the running event, or where the last run stopped."""
        return self._now

    def __len__(self) -> int:
        return len(self._heap)

    def schedule(self, time: float, priority: int, action: Callable[..., None], *args: Any) -> None:
        """Schedule ``action(*args)`` at `time`.

        Parameters
        ----------
        time : float
            Simulated time, ``>= now`` and finite.
        priority : int
            Lower runs first among events at the same time.
        action : callable
            Called with `args` when the event runs.
        *args
            Arguments of `action`.

        Raises
        ------
        ValueError
            If `time` is in the past or not finite.
        """
        if not time >= self._now or time == math.inf:
            raise ValueError(f"time = {time} must be finite and >= now = {self._now}")
        heapq.heappush(self._heap, (time, priority, self._seq, action, args))
        self._seq += 1

    def next_time(self) -> float | None:
        """Time of the next pending event, or ``None`` if nothing is pending."""
        return self._heap[0][0] if self._heap else None

    def run_until(self, time: float) -> int:
        """Run every event at or before `time`, including events they schedule.

        Parameters
        ----------
        time : float
            Stop time, ``>= now``; afterwards ``now == time``.

        Returns
        -------
        int
            Number of events run.

        Raises
        ------
        ValueError
            If `time` is before ``now`` or NaN.
        """
        if not time >= self._now:
            raise ValueError(f"time = {time} must be >= now = {self._now}")
        heap = self._heap
        pop = heapq.heappop
        n = 0
        while heap and heap[0][0] <= time:
            t, _priority, _seq, action, args = pop(heap)
            self._now = t
            action(*args)
            n += 1
        self._now = float(time)
        return n
