"""Pacing a simulated episode against the wall clock: the only place the world meets real time.

:class:`~sim_client.world.World` runs in simulated time only; :func:`run_paced` advances it
so that simulated time tracks ``speed`` times the elapsed wall-clock time, sleeping until the
next event is due.  The clock and the sleep are arguments, so tests can drive it with a fake
clock; the events, and therefore the trace, are the same as :meth:`World.run`'s.
"""

from __future__ import annotations

import time
from collections.abc import Callable

from app.engine._validation import positive_float
from sim_client.transport import Transport
from sim_client.world import EpisodeResult, World

__all__ = ["run_paced"]


def run_paced(
    world: World,
    transport: Transport,
    *,
    speed: float = 10.0,
    until: float | None = None,
    clock: Callable[[], float] = time.monotonic,
    sleep: Callable[[float], None] = time.sleep,
    max_sleep_s: float = 1.0,
) -> EpisodeResult:
    """Run `world` against `transport`, ``speed`` simulated seconds per wall-clock second.

    Parameters
    ----------
    world : World
        A world that has not been started.
    transport : Transport
        The dispatcher.
    speed : float, default 10.0
        Simulated seconds per wall-clock second, finite and ``> 0``.
    until : float, optional
        As in :meth:`World.start`.
    clock : callable, default time.monotonic
        Wall-clock seconds, non-decreasing.
    sleep : callable, default time.sleep
        Sleeps for the given seconds.
    max_sleep_s : float, default 1.0
        Longest single sleep, finite and ``> 0``, so a slow clock is re-read regularly.

    Returns
    -------
    EpisodeResult

    Raises
    ------
    ValueError
        If `speed` or `max_sleep_s` is out of range (or as :meth:`World.start`).
    """
    speed = positive_float(speed, "speed")
    max_sleep_s = positive_float(max_sleep_s, "max_sleep_s")
    world.start(transport, until=until)
    origin = clock()
    reached = 0.0
    while True:
        sim_now = max((clock() - origin) * speed, reached)
        world.step_until(sim_now)
        due = world.next_event_time()
        if due is None:
            return world.result()
        wait = (due - sim_now) / speed
        if wait > max_sleep_s:
            sleep(max_sleep_s)
            reached = sim_now
        else:
            # After sleeping the whole wait the event is due, whatever the clock's rounding.
            if wait > 0:
                sleep(wait)
            reached = due
