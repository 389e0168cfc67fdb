"""One shuttle of the simulated fleet: where it is, what it is doing, what it was told.

A :class:`Vehicle` only holds state and makes its transitions; the fleet decides when they
happen (:mod:`sim_client.world._fleet`).  Between two of its events a vehicle is in one
:class:`Phase`:

* ``DRIVING`` link ``link`` since ``link_start``, to node ``heading``;
* ``WAITING`` at ``node``, free to be hailed when not ``serving``, watching since
  ``obs_start``, with a heartbeat pending;
* ``TRANSIENT`` at ``node``, handling an event (reporting, asking for an order) before it
  settles into one of the other two.

The fleet schedules a waiting vehicle's timed events (heartbeat, departure, idle status) with
the vehicle's :attr:`Vehicle.generation` at that moment; every transition that makes them
stale (leaving the node, starting to drive, a new wait) increments it, and an event whose
generation is no longer the vehicle's does nothing.
"""

from __future__ import annotations

import enum
from collections import deque
from collections.abc import Iterable
from typing import Final

from sim_client.world._pedestrians import Customer

__all__ = ["Phase", "Vehicle"]


class Phase(enum.IntEnum):
    """What a vehicle is doing between two of its events (see the module notes)."""

    TRANSIENT = 0
    WAITING = 1
    DRIVING = 2


# Module constants: looking up an enum member on its class is slow on Python 3.11, and the
# world asks a vehicle its phase in its innermost loops.
_TRANSIENT: Final = Phase.TRANSIENT
_WAITING: Final = Phase.WAITING
_DRIVING: Final = Phase.DRIVING


class Vehicle:
    """The state of one vehicle between its events.

    Parameters
    ----------
    index : int
        Position in the fleet, from 0.
    node : int
        Start node index.
    vehicle_id : str
        The dispatcher's id of the vehicle.

    Attributes
    ----------
    index, id
        As given.
    node : int
        The node the vehicle is at, or last left while driving.
    phase : Phase
        Starts ``TRANSIENT``.
    link, heading : int
        The link being driven and its end node (-1 before the first drive).
    link_start : float
        When the current link was entered.
    obs_start : float
        Since when a waiting vehicle watches its node (the start of its next window).
    serving : bool
        Whether a customer is on board (`customer`).
    path : deque of int
        Links still to drive, in order.
    wait_node : int or None
        The node the current order waits at, or ``None`` (a route, or serving).
    applied : object
        ``version`` of the last order applied (``None`` before the first and after a
        pickup, so that any order counts as new).
    needs_order : bool
        Whether the vehicle should ask the dispatcher for an order.
    seq : int
        ``seq`` of the last batch reported.
    generation : int
        Counts the transitions that cancel pending timed events (see the module notes).

    Examples
    --------
    >>> v = Vehicle(0, node=3, vehicle_id="v1")
    >>> g = v.wait(10.0)
    >>> v.hailable_at(3), v.is_current(g)
    (True, True)
    >>> v.leave()
    >>> v.is_current(g), v.phase.name
    (False, 'TRANSIENT')
    """

    __slots__ = (
        "applied",
        "customer",
        "generation",
        "heading",
        "id",
        "index",
        "link",
        "link_start",
        "needs_order",
        "node",
        "obs_start",
        "path",
        "phase",
        "seq",
        "serving",
        "wait_node",
    )

    def __init__(self, index: int, node: int, vehicle_id: str) -> None:
        self.index = index
        self.id = vehicle_id
        self.node = node
        self.link = -1
        self.heading = -1
        self.link_start = 0.0
        self.phase = _TRANSIENT
        self.serving = False
        self.customer: Customer | None = None
        self.path: deque[int] = deque()
        self.wait_node: int | None = None
        self.obs_start = 0.0
        self.generation = 0
        self.applied: object = None
        self.needs_order = True
        self.seq = 0

    # -- phases ----------------------------------------------------------------------------

    @property
    def driving(self) -> bool:
        """Whether the vehicle is on a link."""
        return self.phase is _DRIVING

    @property
    def waiting(self) -> bool:
        """Whether the vehicle waits at its node with nothing to drive."""
        return self.phase is _WAITING

    def hailable_at(self, node: int) -> bool:
        """Whether a customer arriving at `node` could board: free and waiting there."""
        return self.phase is _WAITING and self.node == node and not self.serving

    def is_current(self, generation: int) -> bool:
        """Whether an event scheduled at `generation` still applies."""
        return generation == self.generation

    def cancel_pending(self) -> int:
        """Make every pending timed event stale; the generation new events carry."""
        self.generation += 1
        return self.generation

    def drive(self, link: int, heading: int, t: float) -> None:
        """Enter `link`, which ends at node `heading`, at time `t`."""
        self.link = link
        self.heading = heading
        self.link_start = t
        self.phase = _DRIVING
        self.generation += 1

    def arrive(self) -> int:
        """Reach the end of the current link; the node arrived at."""
        self.node = self.heading
        self.phase = _TRANSIENT
        return self.node

    def wait(self, t: float) -> int:
        """Wait at the current node, watching from `t`; the generation of its heartbeat."""
        self.phase = _WAITING
        self.obs_start = t
        self.generation += 1
        return self.generation

    def leave(self) -> None:
        """Stop waiting (to report, board a customer or depart), cancelling the heartbeat."""
        self.phase = _TRANSIENT
        self.generation += 1

    def anchor(self) -> int:
        """Where a new order starts: the end of the current link, or the current node."""
        return self.heading if self.phase is _DRIVING else self.node

    # -- orders and customers --------------------------------------------------------------

    def next_link(self) -> int | None:
        """Take the next link of the path, or ``None`` when the path is driven."""
        return self.path.popleft() if self.path else None

    def follow(self, version: object, path: Iterable[int], wait_node: int | None) -> None:
        """Apply order `version`: drive `path`, then wait at `wait_node` (if any)."""
        self.applied = version
        self.needs_order = False
        self.path = deque(path)
        self.wait_node = wait_node

    def board(self, customer: Customer, path: Iterable[int]) -> None:
        """Pick up `customer`, to be driven along `path` to their destination."""
        self.serving = True
        self.customer = customer
        self.applied = None
        self.wait_node = None
        self.needs_order = False
        self.path = deque(path)

    def drop_off(self) -> Customer:
        """Let the customer out; the vehicle is free and asks for an order.

        Raises
        ------
        RuntimeError
            If no customer is on board.
        """
        customer = self.customer
        if customer is None:
            raise RuntimeError(f"vehicle {self.index}: no customer to drop off")
        self.serving = False
        self.customer = None
        self.needs_order = True
        return customer

    def next_seq(self) -> int:
        """Number the vehicle's next batch."""
        self.seq += 1
        return self.seq
