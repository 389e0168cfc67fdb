"""Storage behind the dispatcher: one protocol, a SQL and an in-memory implementation.

The services (:mod:`app.observations.service`, :mod:`app.vehicles.service`,
:mod:`app.dispatching.service`) hold all the logic and talk to storage only through
:class:`Store`, one object per transaction.  :class:`~app.store.sql.SqlStore` is the service's
(SQLite or PostgreSQL through SQLAlchemy); :class:`~app.store.memory.MemoryStore` keeps the same
tables in Python objects, for simulations that run the dispatcher in process.
"""

from __future__ import annotations

from collections.abc import Callable, Sequence
from contextlib import AbstractContextManager
from dataclasses import dataclass
from typing import Protocol

import numpy as np

from app.engine import Network
from app.observability import Metrics
from app.settings import Settings
from app.store.delta import Delta
from app.store.networks import NetworkCache, NetworkRow
from app.vocabulary import OrderKind, PlanStatus, VehicleState

__all__ = [
    "AssignmentView",
    "Context",
    "FleetRow",
    "HailRow",
    "IngestView",
    "NetworkCache",
    "NetworkRow",
    "OrderRow",
    "PlanRow",
    "StateRow",
    "Stats",
    "Store",
    "Stores",
    "TrueCounts",
    "VehicleRow",
]


@dataclass(frozen=True, slots=True)
class VehicleRow:
    """A shuttle's last reported state."""

    id: str
    state: VehicleState
    node_index: int | None
    state_time: float | None
    last_link: int | None = None


@dataclass(frozen=True, slots=True)
class FleetRow:
    """A shuttle as the fleet's reads show it: its name and last reported position too."""

    id: str
    name: str
    state: VehicleState
    node_index: int | None
    x: float | None
    y: float | None
    state_time: float | None


@dataclass(frozen=True, slots=True)
class HailRow:
    """Hails served at a node in a horizon."""

    horizon: int
    node_index: int
    served: int


@dataclass(frozen=True, slots=True)
class OrderRow:
    """A vehicle's current assignment; `version` grows with every change."""

    vehicle_id: str
    horizon: int
    kind: OrderKind
    node_index: int | None
    route: tuple[int, ...]
    version: int


@dataclass(frozen=True, slots=True)
class PlanRow:
    """The plan of one horizon (``status`` "computing" while a worker holds the claim)."""

    id: int
    network_id: int
    horizon: int
    status: PlanStatus
    planner: str
    eta: float | None
    vehicles: tuple[int, ...]
    objective: float
    compute_ms: float
    n_vehicles: int
    claimed_at: float | None = None
    claimed_by: str | None = None


@dataclass(frozen=True, slots=True)
class StateRow:
    """The service's clock and revision counters."""

    clock: float
    started: bool
    revision: int
    fleet_revision: int
    assigned_revision: int
    assigned_horizon: int


@dataclass(frozen=True, slots=True)
class AssignmentView:
    """What a vehicle's assignment read needs, read in one snapshot
    (:meth:`Store.assignment_view`).

    ``plan_status`` and ``plan_vehicles`` are those of the plan of the current network for
    ``state.assigned_horizon`` (None: no such plan); ``placed`` counts the vehicles with a
    position; ``changed_revision`` is the fleet revision of the vehicle's last change that can
    change assignments (:meth:`Store.advance`; 0 if none, or no such vehicle).
    """

    state: StateRow
    network_id: int
    token_hash: str | None
    order: OrderRow | None
    plan_status: PlanStatus | None
    plan_vehicles: int | None
    placed: int
    changed_revision: int


@dataclass(frozen=True, slots=True)
class IngestView:
    """What a vehicle's batch needs before it is logged, read in one statement
    (:meth:`Store.ingest_view`): the event-time clock, the current network's id and the
    vehicle's token digest (None: no such vehicle)."""

    clock: float
    network_id: int
    token_hash: str | None


@dataclass(frozen=True, slots=True)
class Stats:
    """Sufficient statistics of every link and node of a network (windows in seconds).

    ``link_last_s`` is the latest event time of a count on each link, ``node_last_s`` the
    latest end of a node-observation window counted at each node (NaN: none yet), and
    ``node_window_s`` the time the node's windows watched, each instant once (the exposure of
    its customers and non-customers).  Weighted by age (:mod:`app.observations.forgetting`)
    the five sums are floats; as stored they are exact counts.
    """

    pedestrians: np.ndarray
    window_s: np.ndarray
    customers: np.ndarray
    non_customers: np.ndarray
    link_last_s: np.ndarray
    node_last_s: np.ndarray
    node_window_s: np.ndarray


class Store(Protocol):
    """The tables the services read and write, inside one transaction."""

    # -- clock and network
    def state(self, *, for_update: bool = False) -> StateRow:
        """The service state; `for_update` locks its row until the transaction ends (every
        write updates it: hold it briefly; assigners take :meth:`lock_assignments`)."""
        ...

    def current_network(self) -> tuple[int, Network]:
        """The current network's record id and engine network."""
        ...

    def network(self, network_id: int) -> Network:
        """The engine network of record `network_id` (built once per process)."""
        ...

    def assignment_view(self, vehicle_id: str) -> AssignmentView:
        """The service state, the current network's id, the vehicle's token digest and order,
        the plan of the assignments' horizon and the placed count, in one snapshot: one
        statement on a database, so that the hot read of a vehicle's order is one round
        trip."""
        ...

    def ingest_view(self, vehicle_id: str) -> IngestView:
        """The clock, the current network's id and the vehicle's token digest, in one read
        (what :meth:`state`, :meth:`current_network` and :meth:`token_hash` answer)."""
        ...

    def network_row(self) -> NetworkRow:
        """The current network as it was loaded."""
        ...

    def has_network(self) -> bool:
        """Whether any network was loaded."""
        ...

    def add_network(self, name: str, net: Network) -> NetworkRow:
        """Store `net` as the current network, its statistics at zero; returns its row.

        Every vehicle's order is cleared and every vehicle unplaced (positions are node
        indices of the old network); the fleet revision moves.
        """
        ...

    # -- the event log and statistics
    def batch(self, vehicle_id: str, seq: int) -> tuple[str, int, str] | None:
        """(digest, observations, body) of an accepted batch, or None."""
        ...

    def log_batch(
        self,
        *,
        vehicle_id: str,
        seq: int,
        digest: str,
        body: str,
        network_id: int,
        event_time: float,
        n_observations: int,
    ) -> bool:
        """Append a batch to the log; False if (vehicle, seq) is already there."""
        ...

    def lock_node_windows(self) -> None:
        """Take the turn of batches with node observations, until the transaction ends.

        Called before such a batch is logged.  Node windows are counted against watermarks
        (:mod:`app.observations.windows`), so their result depends on the order batches are
        applied, and the log replay applies them in log order: the lock makes the two orders
        the same.  An advisory transaction lock on PostgreSQL; a no-op where writers are
        serial anyway (SQLite, memory).
        """
        ...

    def node_watermarks(self, network_id: int, nodes: Sequence[int]) -> dict[int, int]:
        """The watermark (``observed_until_us``) of each of `nodes` (sorted, distinct).

        The rows are locked until the transaction ends (on PostgreSQL, in index order, as
        :meth:`add_stats` locks them): pass every node the batch adds to, not only those of
        its windows, so that they are all locked at once.  A node without a row reads 0.
        """
        ...

    def add_stats(self, network_id: int, delta: Delta) -> None:
        """Add `delta` to the statistics, safely under concurrent writers.

        Node windows must have been counted (:func:`app.observations.delta.count_node_windows`):
        their clipped counts are added and the nodes' watermarks move to
        ``delta.node_observed_until``.
        """
        ...

    def advance(
        self,
        vehicle_id: str,
        event_time: float,
        *,
        fleet_changed: bool,
        clock_start: float,
    ) -> float:
        """Record a batch of the vehicle at `event_time`, move the clock, bump the revisions.

        Each vehicle's latest event time L_v is the largest `event_time` of its batches.  The
        clock becomes the largest of itself, `clock_start` and the second-largest L_v among
        the vehicles that reported (a quorum of two: one shuttle cannot drag it); while only
        one vehicle has reported, its L_v if it is the only registered vehicle.  It never
        goes back.  With `fleet_changed` the fleet revision moves on too, and the vehicle's
        ``changed_revision`` becomes the new one (its reads then need assignments made since).
        Returns the clock.
        """
        ...

    def stats(self, network_id: int, net: Network) -> Stats:
        """The network's statistics, exact counts."""
        ...

    def forgetting_sums(
        self, network_id: int, *, from_epoch: int
    ) -> list[tuple[str, int, int, int]]:
        """``(statistic, index, epoch, sum)`` of the network's forgetting sums of epochs from
        `from_epoch` on (:meth:`Stats.forgetting` weighs them)."""
        ...

    def hails(self, network_id: int) -> list[HailRow]:
        """Hails served per node and horizon on the network, by horizon then node."""
        ...

    def hails_per_horizon(self, network_id: int, *, limit: int) -> list[tuple[int, int]]:
        """``(horizon, hails served)`` of the latest `limit` horizons with hails, oldest first."""
        ...

    # -- vehicles
    def add_vehicle(self, vehicle_id: str, name: str, token_hash: str) -> None: ...
    def token_hash(self, vehicle_id: str) -> str | None:
        """The stored digest of the vehicle's token (None: no such vehicle)."""
        ...

    def token_owner(self, token_hash: str) -> str | None:
        """The id of the vehicle whose token has digest `token_hash`, if any."""
        ...

    def bump_fleet(self) -> None: ...
    def vehicle(self, vehicle_id: str) -> VehicleRow | None: ...
    def vehicle_and_order(self, vehicle_id: str) -> tuple[VehicleRow, OrderRow | None] | None:
        """The vehicle, locked for update, and its order (what :meth:`vehicle` and
        :meth:`order` answer), in one read; None: no such vehicle."""
        ...

    def move_vehicle(
        self,
        vehicle_id: str,
        *,
        state: VehicleState,
        node_index: int,
        time: float,
        x: float | None,
        y: float | None,
        last_link: int | None = None,
    ) -> None: ...
    def vehicles(self) -> list[VehicleRow]:
        """Every vehicle, ordered by id."""
        ...

    def fleet(self) -> list[FleetRow]:
        """Every vehicle with its name and position, ordered by id."""
        ...

    def free_placed_count(self) -> int:
        """Vehicles with a position that are free."""
        ...

    def placed_count(self) -> int:
        """Vehicles with a position."""
        ...

    # -- assignments
    def order(self, vehicle_id: str) -> OrderRow | None: ...
    def orders(self) -> dict[str, OrderRow]: ...
    def put_orders(self, orders: Sequence[OrderRow]) -> None:
        """Store `orders` (of distinct vehicles): version 1 is a vehicle's first order, a
        later one replaces the vehicle's order."""
        ...

    def lock_assignments(self, *, wait: bool = True) -> bool:
        """Take the assigners' turn until the transaction ends, waiting for it unless not
        `wait`; whether it was taken.  A concurrent assigner then waits (or is told no), and
        finds the assignments done.  A PostgreSQL advisory transaction lock, which leaves the
        state row (every write updates it) free meanwhile; always taken where writers are
        serial anyway (SQLite, memory)."""
        ...

    def mark_assigned(self, horizon: int, fleet_revision: int) -> None:
        """Record that assignments are current for `horizon` and `fleet_revision`, the fleet
        revision of the state read before the fleet was (changes since stay stale)."""
        ...

    # -- plans
    def plan(self, network_id: int, horizon: int) -> PlanRow | None: ...
    def claim_plan(
        self,
        network_id: int,
        horizon: int,
        planner: str,
        eta: float | None,
        *,
        by: str,
        now: float,
    ) -> bool:
        """Create the horizon's plan row as "computing", claimed by `by` at `now`; False if
        it exists."""
        ...

    def take_over_plan(
        self, plan_id: int, claimed_at: float | None, *, by: str, now: float
    ) -> bool:
        """Claim a "computing" plan, for `by` at `now`, if its claim is still the one made at
        `claimed_at`; else False."""
        ...

    def reclaim_plan(self, plan_id: int, n_vehicles: int, *, by: str, now: float) -> bool:
        """Set a done plan made with `n_vehicles` placed back to "computing", claimed by `by`
        at `now`; else False."""
        ...

    def release_plan(self, network_id: int, horizon: int) -> None: ...
    def finish_plan(
        self,
        network_id: int,
        horizon: int,
        *,
        vehicles: tuple[int, ...],
        objective: float,
        expected: tuple[float, ...],
        compute_ms: float,
        n_vehicles: int,
    ) -> None: ...


class Stores(Protocol):
    """Opens transactions: ``with stores.write() as store: ...`` commits or rolls back."""

    def write(self) -> AbstractContextManager[Store]: ...
    def read(self) -> AbstractContextManager[Store]: ...
    def wait_for_assigner(self) -> None:
        """Wait until no transaction holds the assigners' turn
        (:meth:`Store.lock_assignments`), outside any transaction and without a turn at the
        write gate.  It returns at once where writers are serial (SQLite, memory)."""
        ...

    def plan_lock(self, network_id: int, horizon: int) -> AbstractContextManager[bool]:
        """Try to take the lock of the horizon's plan, without waiting; held for the block.

        Yields whether it was taken (False: another worker holds it).  A worker holds it from
        before it claims a plan until the plan is finished or given up, and it dies with its
        holder (with the session on PostgreSQL, the process on SQLite), so a plan "computing"
        whose lock is free was claimed by a worker that is gone.  It is no transaction: take
        it outside them.  It may be shared with other horizons (a false "held" only makes the
        asker wait for another plan).
        """
        ...

    def wait_for_plan_lock(self, network_id: int, horizon: int) -> None:
        """Wait until no worker holds the lock of the horizon's plan (:meth:`plan_lock`), and
        return at once if none does; outside any transaction, without a turn at the write
        gate, and without reading the database while it waits.

        A worker computing a plan holds the lock until the plan (and the assignments made with
        it) is committed or given up, or until it dies: then ask again.
        """
        ...


class Context(Protocol):
    """What the services need from the process that runs them."""

    @property
    def settings(self) -> Settings: ...
    @property
    def metrics(self) -> Metrics: ...
    @property
    def stores(self) -> Stores: ...


TrueCounts = Callable[[int], dict[str, int]]
