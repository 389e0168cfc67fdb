"""The event core: (time, priority, seq) order, and stepping."""

from __future__ import annotations

import math

import pytest

from sim_client.world import EventQueue


def test_order_is_time_then_priority_then_scheduling_order() -> None:
    q = EventQueue()
    out: list[str] = []
    q.schedule(1.0, 2, out.append, "late-priority")
    q.schedule(1.0, 1, out.append, "first-a")
    q.schedule(0.5, 9, out.append, "earliest")
    q.schedule(1.0, 1, out.append, "first-b")
    assert q.run_until(1.0) == 4
    assert out == ["earliest", "first-a", "first-b", "late-priority"]


def test_events_scheduled_while_running_run_in_order() -> None:
    q = EventQueue()
    out: list[tuple[float, str]] = []

    def first() -> None:
        out.append((q.now, "first"))
        q.schedule(q.now, 0, lambda: out.append((q.now, "same-time")))
        q.schedule(q.now + 1.0, 0, lambda: out.append((q.now, "later")))

    q.schedule(2.0, 5, first)
    q.schedule(2.0, 6, lambda: out.append((q.now, "lower-priority")))
    q.run_until(2.5)
    assert out == [(2.0, "first"), (2.0, "same-time"), (2.0, "lower-priority")]
    assert q.now == 2.5 and q.next_time() == 3.0 and len(q) == 1
    q.run_until(3.0)
    assert out[-1] == (3.0, "later")


def test_run_until_stops_at_the_time_and_keeps_later_events() -> None:
    q = EventQueue(start=10.0)
    out: list[float] = []
    for t in (10.0, 11.0, 12.0):
        q.schedule(t, 0, out.append, t)
    q.run_until(11.0)
    assert out == [10.0, 11.0] and q.next_time() == 12.0


def test_invalid_times_are_rejected() -> None:
    q = EventQueue(start=5.0)
    with pytest.raises(ValueError, match=r"time = 4\.0"):
        q.schedule(4.0, 0, print)
    with pytest.raises(ValueError, match="time = inf"):
        q.schedule(math.inf, 0, print)
    with pytest.raises(ValueError, match="time = nan"):
        q.schedule(math.nan, 0, print)
    with pytest.raises(ValueError, match=r"time = 1\.0"):
        q.run_until(1.0)
    with pytest.raises(ValueError, match="start"):
        EventQueue(start=math.nan)
    assert q.next_time() is None
