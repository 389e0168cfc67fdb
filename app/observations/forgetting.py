"""Forgetting: statistics that weigh each observation by its age, stored exactly.

With a half-life ``h`` an observation of event time ``t`` weighs ``2 ** -((c - t) / h)`` at
the service's clock ``c``, so a weighted sum is ``sum x_i 2 ** -((c - t_i) / h)``.  Stored
as a float that is rescaled as the clock moves, such a sum would depend on the order
concurrent batches are added in, and the log replay could not reproduce it.  It is stored
instead as integers that any order adds up to the same:

* time is cut into *epochs* of ``EPOCH_HALF_LIVES`` half-lives, ``e = floor(t / L)``;
* an observation adds ``x * W(t)`` to its epoch's sum, where ``W(t) = round(2 ** ((t - e L) /
  h + FRACTION_BITS))`` is its weight relative to the epoch's start in fixed point (an integer
  below ``2 ** 52``, relative error under ``2 ** -45``);
* on read, ``sum_e S_e 2 ** ((e L - c) / h - FRACTION_BITS)``.

Integer addition is associative, so the stored sums are a pure function of the log whatever
the order of commits: ``hailfleet db rebuild --check`` compares them exactly.  A database
column holds 63 bits, so each sum is kept as two, ``hi * 2 ** 32 + lo`` with ``lo`` the low
32 bits of each term (:func:`app.store.delta.split`): both only grow by addition, which the
database does atomically, and ``lo`` cannot overflow before 2 ** 31 additions to one epoch's
sum.  Sums of epochs more than ``READ_EPOCHS`` epochs before the clock's weigh under
``2 ** -120`` and are not read.
"""

from __future__ import annotations

import math
from collections import Counter
from collections.abc import Iterable
from dataclasses import dataclass

from app.engine._validation import positive_float

__all__ = [
    "EPOCH_HALF_LIVES",
    "FRACTION_BITS",
    "READ_EPOCHS",
    "STATS",
    "Forgetting",
    "add_terms",
    "forgetting_of",
]

FRACTION_BITS = 44
EPOCH_HALF_LIVES = 8
READ_EPOCHS = 16

STATS = ("pedestrians", "window_us", "customers", "non_customers", "node_window_us")
"""The statistics that forget: a link's pedestrians and window, a node's customers,
non-customers and time watched (the names of :class:`app.store.Stats`' fields, times in us)."""


@dataclass(frozen=True, slots=True)
class Forgetting:
    """Weights of observations by age, with a half-life in seconds.

    Examples
    --------
    The worked example of the setting: 8 pedestrians in 20 s observed at t = 100 s weigh 4
    pedestrians in 10 s once the clock reaches 700 s.

    >>> f = Forgetting(600.0)
    >>> sums = Counter()
    >>> e, w = f.term(100.0)
    >>> sums[e] += 8 * w
    >>> round(f.weighted(sums.items(), at=700.0), 12)
    4.0
    >>> f.weight(100.0, at=700.0)
    0.5
    """

    half_life_s: float

    def __post_init__(self) -> None:
        positive_float(self.half_life_s, "half_life_s")

    @property
    def epoch_s(self) -> float:
        """The length of an epoch, seconds."""
        return EPOCH_HALF_LIVES * self.half_life_s

    def weight(self, t: float, *, at: float) -> float:
        """The formula: ``2 ** -((at - t) / half_life_s)``."""
        return float(2.0 ** (-(at - t) / self.half_life_s))

    def _place(self, t: float) -> tuple[int, float]:
        """``(e, u)`` with ``t = e L + u h`` and ``0 <= u <= EPOCH_HALF_LIVES``.

        ``fmod`` is exact, so `u` keeps its precision however large `t` is (``t / h`` itself
        would lose it at ``t = 1e12``).
        """
        length = self.epoch_s
        rest = math.fmod(t, length)
        if rest < 0.0:
            rest += length
        epoch = round((t - rest) / length)
        return epoch, min(rest / self.half_life_s, float(EPOCH_HALF_LIVES))

    def term(self, t: float) -> tuple[int, int]:
        """``(epoch, W)``: an observation at `t` adds ``x * W`` to its epoch's sum."""
        epoch, offset = self._place(t)
        return epoch, round(2.0 ** (offset + FRACTION_BITS))

    def first_read_epoch(self, at: float) -> int:
        """The oldest epoch whose sums :meth:`weighted` needs at clock `at`."""
        return self._place(at)[0] - READ_EPOCHS

    def weighted(self, sums: Iterable[tuple[int, int]], *, at: float) -> float:
        """The weighted statistic at clock `at` from ``(epoch, stored sum)`` pairs."""
        now, offset = self._place(at)
        first = now - READ_EPOCHS
        # One unit of epoch e's sum weighs 2 ** ((e L - at) / h - FRACTION_BITS).
        return math.fsum(
            s * 2.0 ** (EPOCH_HALF_LIVES * (e - now) - offset - FRACTION_BITS)
            for e, s in sums
            if e >= first
        )


def add_terms(
    sums: Counter[tuple[str, int, int]],
    forgetting: Forgetting,
    stat: str,
    items: Iterable[tuple[int, int, float]],
) -> None:
    """Add ``(index, value, time)`` observations of `stat` to ``sums[(stat, index, epoch)]``."""
    term = forgetting.term
    for index, value, t in items:
        if value:
            epoch, w = term(t)
            sums[(stat, index, epoch)] += value * w


def forgetting_of(half_life_s: float | None) -> Forgetting | None:
    """The :class:`Forgetting` of a half-life setting (None: the paper's, never forget)."""
    return None if half_life_s is None else Forgetting(half_life_s)
