"""What a batch adds to the statistics, as storage takes it, and how big sums are stored.

:class:`Delta` is built by :mod:`app.observations.delta` and added by
:meth:`app.store.Store.add_stats`; it lives here, below both, so that storage does not import
the observation logic.
"""

from __future__ import annotations

from collections import Counter
from dataclasses import dataclass, field

from app.vocabulary import VehicleState

__all__ = ["Delta", "NodeWindow", "join", "split"]

NodeWindow = tuple[int, int, int, int]
"""A node observation: (node index, start us, end us, non-customers)."""

_LO_BITS = 32
_LO_MASK = (1 << _LO_BITS) - 1


def split(value: int) -> tuple[int, int]:
    """``value`` as ``(hi, lo)`` with ``value == hi * 2 ** 32 + lo`` and ``0 <= lo < 2 ** 32``:
    a forgetting sum (:mod:`app.observations.forgetting`) in two 64-bit columns, each of which
    only grows by addition.

    Examples
    --------
    >>> split(5 * 2**32 + 7)
    (5, 7)
    """
    return value >> _LO_BITS, value & _LO_MASK


def join(hi: int, lo: int) -> int:
    """The sum stored as `hi` and `lo` (:func:`split`'s inverse; `lo` may have grown past 32
    bits by addition).

    Examples
    --------
    >>> join(*split(5 * 2**32 + 7))
    21474836487
    """
    return (hi << _LO_BITS) + lo


@dataclass
class Delta:
    """Integer increments of the statistics, keyed by link or node index (time in us)."""

    link_pedestrians: Counter[int] = field(default_factory=Counter)
    link_window_us: Counter[int] = field(default_factory=Counter)
    node_customers: Counter[int] = field(default_factory=Counter)
    # Filled by count_node_windows from node_windows: what the windows add once clipped to
    # their nodes' watermarks, and the nodes' new watermarks (us).
    node_non_customers: Counter[int] = field(default_factory=Counter)
    node_observed_until: dict[int, int] = field(default_factory=dict)
    # ... and the time they watched that was not counted yet (us): the exposure of those
    # pedestrians, customers of pickups there included, on the node's pedestrian rate.
    node_window_us: Counter[int] = field(default_factory=Counter)
    # Every node observation as (node index, start us, end us, non-customers), in the order
    # they are applied: by time, then position in the batch.
    node_windows: list[NodeWindow] = field(default_factory=list)
    hails: Counter[tuple[int, int]] = field(default_factory=Counter)  # (node, horizon)
    # The vehicle's latest reported state: (time, order, node index, "free" | "serving", x, y).
    state: tuple[float, int, int, VehicleState, float | None, float | None] | None = None
    observations: int = 0
    # Every link count's (time, position in the batch, link index): which link a vehicle drove
    # last, to tell when it has finished its route.
    link_times: list[tuple[float, int, int]] = field(default_factory=list)
    # The latest link-count time (us) per link: how fresh each link's evidence is.
    link_last_us: dict[int, int] = field(default_factory=dict)
    # With forgetting: the fixed-point weighted increments, by (statistic, index, epoch)
    # (app.observations.forgetting).  Node windows add theirs once counted.
    decay: Counter[tuple[str, int, int]] = field(default_factory=Counter)
