"""Rate profiles: piecewise-constant multipliers of the pedestrian routes' rates over an episode.

A :class:`RateProfile` turns the paper's homogeneous world, where route ``r`` is a Poisson
process of rate ``gamma_r``, into an inhomogeneous one of intensity
``gamma_r * factor(r, t)``.  :func:`profile` builds the named ones:

* ``"constant"`` (:func:`constant_profile`): every factor 1, the paper's world;
* ``"diurnal"`` (:func:`diurnal_profile`): one weekday of real pedestrian counts in the City of
  Melbourne, compressed into the episode;
* ``"step"`` (:func:`step_profile`): a step change in where the demand is.

Data attribution: the hourly means of :data:`MELBOURNE_HOURLY_MEANS` are derived from the
City of Melbourne Pedestrian Counting System (hourly counts of four sensors, 2015-2016), as
packaged in the ``pedestrian`` data set of the R package tsibble (tidyverts/tsibble).
"""

from __future__ import annotations

import csv
import math
from bisect import bisect_right
from collections import defaultdict
from dataclasses import dataclass
from datetime import datetime
from os import PathLike
from typing import Final

from app.engine._validation import integer, real_number

__all__ = [
    "MELBOURNE_HOURLY_MEANS",
    "PROFILES",
    "RateProfile",
    "constant_profile",
    "diurnal_profile",
    "melbourne_hourly_means",
    "profile",
    "step_profile",
]

PROFILES: Final = ("constant", "diurnal", "step")
"""The names :func:`profile` knows."""

MELBOURNE_HOURLY_MEANS: Final[dict[str, tuple[float, ...]]] = {
    # Mean pedestrian count of each local hour 0..23 over the weekdays (Mon-Fri) of 2015-2016,
    # rounded to 0.1; what melbourne_hourly_means() derives from the CSV.  Source: City of
    # Melbourne Pedestrian Counting System, via the `pedestrian` data set of the R package
    # tsibble (tidyverts/tsibble).
    "Birrarung Marr": (
        57.9, 22.3, 14.0, 12.8, 14.5, 39.1, 163.9, 423.8, 669.3, 366.8, 402.9, 460.5,
        707.2, 752.5, 567.3, 512.1, 608.8, 1000.5, 1056.7, 703.8, 359.2, 325.8, 544.6, 294.6,
    ),
    "Bourke Street Mall (North)": (
        80.4, 47.0, 29.4, 23.2, 19.8, 37.3, 100.0, 290.5, 737.3, 912.9, 1367.1, 1941.3,
        3075.8, 3435.9, 2818.2, 2712.7, 2702.4, 2996.6, 2431.4, 1563.3, 1058.2, 691.8, 399.5,
        219.6,
    ),
    "QV Market-Elizabeth St (West)": (
        114.4, 75.6, 48.7, 35.7, 29.5, 59.2, 131.2, 272.0, 537.9, 615.7, 747.8, 928.9,
        1448.6, 1401.6, 959.7, 773.4, 687.3, 720.5, 659.1, 575.6, 496.5, 396.2, 278.8, 191.7,
    ),
    "Southern Cross Station": (
        19.3, 8.8, 4.5, 3.3, 4.6, 58.2, 410.7, 1377.9, 2760.1, 1381.0, 504.3, 467.2,
        1043.4, 954.3, 584.6, 750.9, 1596.5, 2312.9, 940.5, 301.8, 144.5, 107.6, 79.0, 48.1,
    ),
}  # fmt: skip
"""Sensor -> its 24 weekday hourly mean counts (pedestrians per hour), sensors sorted by name.

Derived by :func:`melbourne_hourly_means` from the City of Melbourne Pedestrian Counting
System's hourly counts of 2015-2016 (via the R package tsibble's ``pedestrian`` data set).
"""


def _finite(value: object, name: str) -> float:
    out = real_number(value, name)
    if not math.isfinite(out):
        raise ValueError(f"{name} must be finite, got {value!r}")
    return out


def _duration(value: object) -> float:
    out = _finite(value, "duration_s")
    if out <= 0.0:
        raise ValueError(f"duration_s must be > 0, got {value!r}")
    return out


@dataclass(frozen=True)
class RateProfile:
    """Piecewise-constant multipliers of the route rates over an episode.

    Piece ``k`` covers ``[breaks_s[k], breaks_s[k + 1])``; the first piece also covers every
    time before 0 and the last one every time after its start, so a factor is defined at all
    times (the world samples a warm-up before 0 and a tail after the episode).  Route ``r``
    follows *pattern* ``r % len(factors)``: its rate at time ``t`` is
    ``gamma_r * factor(r, t)``.

    Parameters
    ----------
    name : str
        Non-empty name, for reports.
    breaks_s : tuple of float
        Start times of the pieces in seconds: the first is 0.0, then strictly increasing.
    factors : tuple of tuple of float
        One row per pattern (at least one), each with one finite factor ``>= 0`` per piece.
    description : str, default ""
        One sentence stating where the numbers come from.

    Raises
    ------
    ValueError
        If a field is malformed or out of range; the message names it.

    Examples
    --------
    >>> p = RateProfile("rush", (0.0, 600.0), ((2.0, 0.5), (1.0, 1.0)))
    >>> p.factor(0, -5.0), p.factor(0, 599.0), p.factor(0, 600.0), p.factor(3, 900.0)
    (2.0, 2.0, 0.5, 1.0)
    >>> p.pieces(2, 300.0, 900.0)
    [(300.0, 600.0, 2.0), (600.0, 900.0, 0.5)]
    >>> p.mean_factor(0, 1200.0)
    1.25
    """

    name: str
    breaks_s: tuple[float, ...]
    factors: tuple[tuple[float, ...], ...]
    description: str = ""

    def __post_init__(self) -> None:
        if not isinstance(self.name, str) or not self.name:
            raise ValueError(f"RateProfile.name must be a non-empty str, got {self.name!r}")
        if not isinstance(self.description, str):
            raise ValueError(f"RateProfile.description must be a str, got {self.description!r}")
        if isinstance(self.breaks_s, (str, bytes)) or not hasattr(self.breaks_s, "__iter__"):
            raise ValueError(f"RateProfile.breaks_s must be a sequence, got {self.breaks_s!r}")
        breaks = tuple(
            _finite(b, f"RateProfile.breaks_s[{i}]") for i, b in enumerate(self.breaks_s)
        )
        if not breaks or breaks[0] != 0.0:
            raise ValueError(f"RateProfile.breaks_s must start at 0.0, got {self.breaks_s!r}")
        for i in range(1, len(breaks)):
            if not breaks[i] > breaks[i - 1]:
                raise ValueError(
                    f"RateProfile.breaks_s must be strictly increasing, got {self.breaks_s!r}"
                )
        if isinstance(self.factors, (str, bytes)) or not hasattr(self.factors, "__iter__"):
            raise ValueError(f"RateProfile.factors must be a sequence, got {self.factors!r}")
        rows: list[tuple[float, ...]] = []
        for k, row in enumerate(self.factors):
            if isinstance(row, (str, bytes)) or not hasattr(row, "__iter__"):
                raise ValueError(f"RateProfile.factors[{k}] must be a sequence, got {row!r}")
            values = tuple(_finite(f, f"RateProfile.factors[{k}]") for f in row)
            if len(values) != len(breaks):
                raise ValueError(
                    f"RateProfile.factors[{k}] has {len(values)} factors for "
                    f"{len(breaks)} pieces (breaks_s)"
                )
            if any(f < 0.0 for f in values):
                raise ValueError(f"RateProfile.factors[{k}] must be >= 0, got {row!r}")
            rows.append(values)
        if not rows:
            raise ValueError("RateProfile.factors must have at least one pattern")
        object.__setattr__(self, "breaks_s", breaks)
        object.__setattr__(self, "factors", tuple(rows))

    @property
    def is_constant(self) -> bool:
        """Whether every factor is 1: the paper's homogeneous world."""
        return all(f == 1.0 for row in self.factors for f in row)

    def _row(self, route: int) -> tuple[float, ...]:
        return self.factors[integer(route, "route") % len(self.factors)]

    def factor(self, route: int, t: float) -> float:
        """Multiplier of route `route`'s rate at time `t`.

        Parameters
        ----------
        route : int
            Route index ``>= 0``; it follows pattern ``route % len(factors)``.
        t : float
            Time in seconds; before 0 the first piece's factor, after the last break the last
            piece's.

        Returns
        -------
        float
        """
        row = self._row(route)
        k = max(bisect_right(self.breaks_s, float(t)) - 1, 0)
        return row[k]

    def pieces(self, route: int, start: float, end: float) -> list[tuple[float, float, float]]:
        """The constant pieces ``(t0, t1, factor)`` of route `route` covering ``[start, end)``.

        Consecutive pieces share their ends, the first starts at `start` and the last ends
        at `end`; empty if ``start == end``.

        Parameters
        ----------
        route : int
            Route index ``>= 0``.
        start, end : float
            Finite times in seconds, ``start <= end``.

        Returns
        -------
        list of (float, float, float)

        Raises
        ------
        ValueError
            If the interval is not finite or ``end < start``.
        """
        row = self._row(route)
        start = _finite(start, "start")
        end = _finite(end, "end")
        if end < start:
            raise ValueError(f"end = {end} must be >= start = {start}")
        out: list[tuple[float, float, float]] = []
        breaks = self.breaks_s
        k = max(bisect_right(breaks, start) - 1, 0)
        t0 = start
        while t0 < end:
            t1 = min(breaks[k + 1], end) if k + 1 < len(breaks) else end
            out.append((t0, t1, row[k]))
            t0 = t1
            k += 1
        return out

    def mean_factor(self, route: int, duration_s: float) -> float:
        """Time average of route `route`'s factor over ``[0, duration_s)``.

        Parameters
        ----------
        route : int
            Route index ``>= 0``.
        duration_s : float
            Episode length in seconds, ``> 0``.

        Returns
        -------
        float
        """
        duration = _duration(duration_s)
        total = math.fsum((t1 - t0) * f for t0, t1, f in self.pieces(route, 0.0, duration))
        return total / duration


def constant_profile() -> RateProfile:
    """The paper's world: one piece, every route at factor 1.

    Returns
    -------
    RateProfile

    Examples
    --------
    >>> p = constant_profile()
    >>> p.factor(7, 1e6), p.is_constant
    (1.0, True)
    """
    return RateProfile(
        "constant",
        (0.0,),
        ((1.0,),),
        "The paper's homogeneous world: every route at its rate gamma throughout.",
    )


def melbourne_hourly_means(csv_path: str | PathLike[str]) -> dict[str, tuple[float, ...]]:
    """Each sensor's mean count per local hour over the weekdays of 2015-2016, from the CSV.

    Reads the City of Melbourne hourly counts (columns ``sensor, date_time_local, hour,
    count``; missing hours are absent rows) and, per sensor and local hour ``0..23``, averages
    the counts of the rows whose local date (the date part of ``date_time_local``) is a Monday
    to Friday of 2015 or 2016, public holidays included; each mean is rounded to 0.1.
    :data:`MELBOURNE_HOURLY_MEANS` is its result on the project's copy of the data.

    Parameters
    ----------
    csv_path : str or path-like
        The CSV file.

    Returns
    -------
    dict of str to tuple of float
        Sensor (sorted by name) -> its 24 hourly means.

    Raises
    ------
    ValueError
        If a sensor has no weekday rows for some hour.
    """
    totals: dict[tuple[str, int], int] = defaultdict(int)
    counts: dict[tuple[str, int], int] = defaultdict(int)
    sensors: set[str] = set()
    with open(csv_path, newline="", encoding="utf-8") as fh:
        for row in csv.DictReader(fh):
            local = datetime.fromisoformat(row["date_time_local"])
            if local.weekday() >= 5 or local.year not in (2015, 2016):
                continue
            key = (row["sensor"], int(row["hour"]))
            sensors.add(key[0])
            totals[key] += int(row["count"])
            counts[key] += 1
    out: dict[str, tuple[float, ...]] = {}
    for sensor in sorted(sensors):
        means = []
        for hour in range(24):
            n = counts.get((sensor, hour), 0)
            if n == 0:
                raise ValueError(f"{csv_path}: sensor {sensor!r} has no weekday counts at {hour}h")
            means.append(round(totals[(sensor, hour)] / n, 1))
        out[sensor] = tuple(means)
    return out


def diurnal_profile(duration_s: float, *, first_hour: int = 7, last_hour: int = 23) -> RateProfile:
    """One weekday of Melbourne pedestrian demand, compressed into the episode.

    The rule: for each of the four sensors of :data:`MELBOURNE_HOURLY_MEANS`, in alphabetical
    order (patterns 0..3: Birrarung Marr, Bourke Street Mall (North), QV Market-Elizabeth St
    (West), Southern Cross Station), take the mean count of each local hour over the weekdays
    (Mon-Fri) of 2015-2016; keep the hours ``first_hour .. last_hour - 1``; each hour becomes
    one piece of length ``duration_s / (last_hour - first_hour)``; each sensor's factors are
    its hourly means divided by their mean over the kept hours, so every route keeps its
    average rate ``gamma`` over the episode, and only when it walks changes.

    Parameters
    ----------
    duration_s : float
        Episode length in seconds, ``> 0``.
    first_hour, last_hour : int, default 7 and 23
        The kept local hours, ``0 <= first_hour < last_hour <= 24``.

    Returns
    -------
    RateProfile

    Raises
    ------
    ValueError
        If an argument is out of range.

    Examples
    --------
    >>> p = diurnal_profile(4 * 3600.0)
    >>> len(p.factors), len(p.breaks_s), p.breaks_s[1]
    (4, 16, 900.0)
    >>> [round(p.mean_factor(r, 4 * 3600.0), 12) for r in range(4)]
    [1.0, 1.0, 1.0, 1.0]
    >>> p.factor(3, 1000.0) > 2.0  # Southern Cross Station at 8-9 am: the morning rush
    True
    """
    duration = _duration(duration_s)
    first = integer(first_hour, "first_hour")
    last = integer(last_hour, "last_hour")
    if not first < last <= 24:
        raise ValueError(
            f"first_hour and last_hour must satisfy 0 <= first_hour < last_hour <= 24, "
            f"got {first_hour!r} and {last_hour!r}"
        )
    n = last - first
    piece = duration / n
    rows = []
    for sensor in sorted(MELBOURNE_HOURLY_MEANS):
        kept = MELBOURNE_HOURLY_MEANS[sensor][first:last]
        mean = math.fsum(kept) / n
        rows.append(tuple(v / mean for v in kept))
    return RateProfile(
        "diurnal",
        tuple(k * piece for k in range(n)),
        tuple(rows),
        f"Weekday (Mon-Fri) mean hourly pedestrian counts of 2015-2016, hours {first}-"
        f"{last}, of four City of Melbourne sensors (City of Melbourne Pedestrian Counting "
        "System, via the R package tsibble), each normalised to mean 1.",
    )


def step_profile(duration_s: float, *, at_s: float | None = None) -> RateProfile:
    """A step change at `at_s`: demand moves from the even routes to the odd ones.

    Two patterns: even routes go from factor 1.5 to 0.5, odd routes from 0.5 to 1.5.  With
    the step at the midpoint every route keeps its average rate over the episode, and what
    changes is where the demand is, not how much of it there is.

    Parameters
    ----------
    duration_s : float
        Episode length in seconds, ``> 0``.
    at_s : float, optional
        Time of the step, ``0 < at_s < duration_s``; defaults to ``duration_s / 2``.

    Returns
    -------
    RateProfile

    Raises
    ------
    ValueError
        If an argument is out of range.

    Examples
    --------
    >>> p = step_profile(3600.0)
    >>> p.breaks_s, p.factors
    ((0.0, 1800.0), ((1.5, 0.5), (0.5, 1.5)))
    >>> p.mean_factor(0, 3600.0), p.mean_factor(1, 3600.0)
    (1.0, 1.0)
    """
    duration = _duration(duration_s)
    at = duration / 2.0 if at_s is None else _finite(at_s, "at_s")
    if not 0.0 < at < duration:
        raise ValueError(f"at_s must be in (0, duration_s = {duration}), got {at_s!r}")
    return RateProfile(
        "step",
        (0.0, at),
        ((1.5, 0.5), (0.5, 1.5)),
        f"Synthetic: at t = {at:g} s even routes step from 1.5 to 0.5 times their rate and odd "
        "routes from 0.5 to 1.5.",
    )


def profile(name: str, duration_s: float) -> RateProfile:
    """The profile called `name` (one of :data:`PROFILES`) for an episode of `duration_s`.

    Parameters
    ----------
    name : str
        ``"constant"``, ``"diurnal"`` or ``"step"`` (their builders' defaults).
    duration_s : float
        Episode length in seconds, ``> 0``.

    Returns
    -------
    RateProfile

    Raises
    ------
    ValueError
        If `name` is unknown (the message names the choices) or `duration_s` out of range.

    Examples
    --------
    >>> profile("step", 600.0).breaks_s
    (0.0, 300.0)
    >>> profile("hourly", 600.0)
    Traceback (most recent call last):
    ...
    ValueError: profile must be one of ('constant', 'diurnal', 'step'), got 'hourly'
    """
    if name == "constant":
        _duration(duration_s)
        return constant_profile()
    if name == "diurnal":
        return diurnal_profile(duration_s)
    if name == "step":
        return step_profile(duration_s)
    raise ValueError(f"profile must be one of {PROFILES}, got {name!r}")
