"""An in-memory store: the service's tables as Python objects, for in-process simulation.

Nothing is persisted.  Transactions are serialised by one lock; every write records how to undo
itself, and a write transaction that raises is rolled back by replaying its undo log, so
"applied whole or not at all" holds here too.
"""

from __future__ import annotations

import threading
from collections import Counter
from collections.abc import Callable, Iterator, Sequence
from contextlib import contextmanager
from dataclasses import dataclass, field, fields, replace
from typing import Any

import numpy as np

from app.engine import Network
from app.store import (
    AssignmentView,
    FleetRow,
    HailRow,
    IngestView,
    NetworkRow,
    OrderRow,
    PlanRow,
    StateRow,
    Stats,
    VehicleRow,
)
from app.store.delta import Delta
from app.vocabulary import VehicleState

__all__ = ["MemoryStore", "MemoryStores"]

_SCALARS = frozenset(
    {
        "clock",
        "clock_lead_vehicle",
        "clock_lead",
        "clock_second",
        "started",
        "revision",
        "fleet_revision",
        "assigned_revision",
        "assigned_horizon",
        "next_plan_id",
        "network",
        "network_name",
        "network_id",
    }
)


@dataclass
class _Tables:
    network: Network
    network_name: str = "network"
    network_id: int = 1
    clock: float = 0.0
    clock_lead_vehicle: str | None = None
    clock_lead: float = 0.0
    clock_second: float | None = None
    started: bool = False
    revision: int = 0
    fleet_revision: int = 0
    assigned_revision: int = -1
    assigned_horizon: int = -1
    batches: dict[tuple[str, int], tuple[str, int, str]] = field(default_factory=dict)
    pedestrians: Counter[int] = field(default_factory=Counter)
    window_us: Counter[int] = field(default_factory=Counter)
    customers: Counter[int] = field(default_factory=Counter)
    non_customers: Counter[int] = field(default_factory=Counter)
    observed_until_us: dict[int, int] = field(default_factory=dict)
    node_window_us: Counter[int] = field(default_factory=Counter)
    link_last_us: dict[int, int] = field(default_factory=dict)
    decay: Counter[tuple[str, int, int]] = field(default_factory=Counter)
    hails: Counter[tuple[int, int]] = field(default_factory=Counter)
    vehicles: dict[str, VehicleRow] = field(default_factory=dict)
    changed: dict[str, int] = field(default_factory=dict)
    names: dict[str, str] = field(default_factory=dict)
    token_hashes: dict[str, str] = field(default_factory=dict)
    positions: dict[str, tuple[float, float]] = field(default_factory=dict)
    orders: dict[str, OrderRow] = field(default_factory=dict)
    plans: dict[int, PlanRow] = field(default_factory=dict)
    next_plan_id: int = 1


class MemoryStore:
    """:class:`app.store.Store` over in-memory tables."""

    def __init__(self, tables: _Tables, undo: list[Callable[[], None]] | None = None) -> None:
        self._t = tables
        self._undo = undo if undo is not None else []

    def _keep(self, table: dict[Any, Any], key: object) -> None:
        """Record how to restore ``table[key]`` to what it is now."""
        if key in table:
            old = table[key]
            self._undo.append(lambda: table.__setitem__(key, old))
        else:
            self._undo.append(lambda: table.pop(key, None))

    def _keep_all(self, table: dict[Any, Any]) -> None:
        """Record how to restore all of `table` to what it is now."""
        saved = dict(table)

        def restore() -> None:
            table.clear()
            table.update(saved)

        self._undo.append(restore)

    def _keep_scalars(self) -> None:
        t = self._t
        saved = {f.name: getattr(t, f.name) for f in fields(t) if f.name in _SCALARS}

        def restore() -> None:
            for name, value in saved.items():
                setattr(t, name, value)

        self._undo.append(restore)

    # -- clock and network

    def state(self, *, for_update: bool = False) -> StateRow:
        t = self._t
        return StateRow(
            t.clock,
            t.started,
            t.revision,
            t.fleet_revision,
            t.assigned_revision,
            t.assigned_horizon,
        )

    def current_network(self) -> tuple[int, Network]:
        return self._t.network_id, self._t.network

    def network(self, network_id: int) -> Network:
        if network_id != self._t.network_id:
            raise ValueError(f"no network record {network_id}")
        return self._t.network

    def assignment_view(self, vehicle_id: str) -> AssignmentView:
        t = self._t
        plan = t.plans.get(t.assigned_horizon)
        return AssignmentView(
            state=self.state(),
            network_id=t.network_id,
            token_hash=t.token_hashes.get(vehicle_id),
            order=t.orders.get(vehicle_id),
            plan_status=None if plan is None else plan.status,
            plan_vehicles=None if plan is None else plan.n_vehicles,
            placed=self.placed_count(),
            changed_revision=t.changed.get(vehicle_id, 0),
        )

    def ingest_view(self, vehicle_id: str) -> IngestView:
        t = self._t
        return IngestView(t.clock, t.network_id, t.token_hashes.get(vehicle_id))

    def network_row(self) -> NetworkRow:
        t = self._t
        shape = t.network.to_dict()
        return NetworkRow(t.network_id, t.network_name, shape["nodes"], shape["links"])

    def has_network(self) -> bool:
        return True

    def add_network(self, name: str, net: Network) -> NetworkRow:
        t = self._t
        self._keep_scalars()
        for table in (
            t.pedestrians,
            t.window_us,
            t.customers,
            t.non_customers,
            t.node_window_us,
            t.decay,
            t.hails,
        ):
            self._keep_all(table)
            table.clear()
        for mapping in (t.observed_until_us, t.link_last_us, t.orders, t.plans):
            self._keep_all(mapping)
            mapping.clear()
        self._keep_all(t.vehicles)
        t.vehicles.update({k: replace(v, node_index=None) for k, v in t.vehicles.items()})
        t.network, t.network_name, t.network_id = net, name, t.network_id + 1
        self.bump_fleet()
        return self.network_row()

    # -- the event log and statistics

    def batch(self, vehicle_id: str, seq: int) -> tuple[str, int, str] | None:
        return self._t.batches.get((vehicle_id, seq))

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
        key = (vehicle_id, seq)
        if key in self._t.batches:
            return False
        self._keep(self._t.batches, key)
        self._t.batches[key] = (digest, n_observations, body)
        return True

    def lock_node_windows(self) -> None:
        """A no-op: transactions are serialised by the stores' lock."""

    def node_watermarks(self, network_id: int, nodes: Sequence[int]) -> dict[int, int]:
        marks = self._t.observed_until_us
        return {i: marks.get(i, 0) for i in nodes}

    def add_stats(self, network_id: int, delta: Delta) -> None:
        t = self._t
        if delta.node_windows and not delta.node_observed_until:
            raise ValueError("the node windows of the delta were not counted")
        for table, d in (
            (t.pedestrians, delta.link_pedestrians),
            (t.window_us, delta.link_window_us),
            (t.customers, delta.node_customers),
            (t.non_customers, delta.node_non_customers),
            (t.observed_until_us, delta.node_observed_until),
            (t.node_window_us, delta.node_window_us),
            (t.link_last_us, delta.link_last_us),
            (t.decay, delta.decay),
            (t.hails, delta.hails),
        ):
            for key in d:
                self._keep(table, key)
        t.pedestrians.update(delta.link_pedestrians)
        t.window_us.update(delta.link_window_us)
        t.customers.update(delta.node_customers)
        t.non_customers.update(delta.node_non_customers)
        t.node_window_us.update(delta.node_window_us)
        for i, mark in delta.node_observed_until.items():
            t.observed_until_us[i] = max(t.observed_until_us.get(i, 0), mark)
        for i, last in delta.link_last_us.items():
            t.link_last_us[i] = max(t.link_last_us.get(i, -1), last)
        t.decay.update(delta.decay)
        t.hails.update(delta.hails)

    def watermarks(self) -> dict[int, int]:
        """The watermark (us) of every node that has one."""
        return dict(self._t.observed_until_us)

    def advance(
        self,
        vehicle_id: str,
        event_time: float,
        *,
        fleet_changed: bool,
        clock_start: float,
    ) -> float:
        self._keep_scalars()
        t = self._t
        # As the SQL store's statement: the two largest latest event times, from the batch.
        lead, second = t.clock_lead, t.clock_second
        if t.clock_lead_vehicle not in (None, vehicle_id):
            if event_time > lead:
                second = lead
            elif second is None or event_time > second:
                second = event_time
        if t.clock_lead_vehicle is None or event_time > lead:
            t.clock_lead_vehicle = vehicle_id
        t.clock_lead = max(lead, event_time)
        t.clock_second = second
        quorum = second
        if quorum is None and t.vehicles.keys() <= {vehicle_id}:
            quorum = t.clock_lead  # a one-shuttle fleet drives the clock alone
        t.clock = max(t.clock, clock_start, t.clock if quorum is None else quorum)
        t.started = True
        t.revision += 1
        t.fleet_revision += int(fleet_changed)
        if fleet_changed:
            self._keep(t.changed, vehicle_id)
            t.changed[vehicle_id] = t.fleet_revision
        return t.clock

    def stats(self, network_id: int, net: Network) -> Stats:
        t = self._t
        ped = np.zeros(net.n_links)
        win = np.zeros(net.n_links)
        for i, p in t.pedestrians.items():
            ped[i] = p
        for i, w in t.window_us.items():
            win[i] = w / 1e6
        cus = np.zeros(net.n_nodes)
        non = np.zeros(net.n_nodes)
        for i, c in t.customers.items():
            cus[i] = c
        for i, n in t.non_customers.items():
            non[i] = n
        link_last = np.full(net.n_links, np.nan)
        for i, last in t.link_last_us.items():
            link_last[i] = last / 1e6
        node_last = np.full(net.n_nodes, np.nan)
        for i, mark in t.observed_until_us.items():
            if mark > 0:
                node_last[i] = mark / 1e6
        watched = np.zeros(net.n_nodes)
        for i, us in t.node_window_us.items():
            watched[i] = us / 1e6
        return Stats(ped, win, cus, non, link_last, node_last, watched)

    def forgetting_sums(
        self, network_id: int, *, from_epoch: int
    ) -> list[tuple[str, int, int, int]]:
        return [(st, i, e, v) for (st, i, e), v in self._t.decay.items() if e >= from_epoch]

    def hails(self, network_id: int) -> list[HailRow]:
        if network_id != self._t.network_id:
            return []
        return [
            HailRow(h, n, c) for (n, h), c in sorted(self._t.hails.items(), key=_by_horizon) if c
        ]

    def hails_per_horizon(self, network_id: int, *, limit: int) -> list[tuple[int, int]]:
        per: Counter[int] = Counter()
        for row in self.hails(network_id):
            per[row.horizon] += row.served
        return sorted(per.items())[-limit:]

    # -- vehicles

    def add_vehicle(self, vehicle_id: str, name: str, token_hash: str) -> None:
        if vehicle_id in self._t.vehicles:
            raise ValueError(f"vehicle_id: {vehicle_id!r} is already registered")
        t = self._t
        for table in (t.vehicles, t.names, t.token_hashes):
            self._keep(table, vehicle_id)
        t.vehicles[vehicle_id] = VehicleRow(vehicle_id, "free", None, None)
        t.names[vehicle_id] = name
        t.token_hashes[vehicle_id] = token_hash

    def token_hash(self, vehicle_id: str) -> str | None:
        return self._t.token_hashes.get(vehicle_id)

    def token_owner(self, token_hash: str) -> str | None:
        return next((k for k, h in self._t.token_hashes.items() if h == token_hash), None)

    def bump_fleet(self) -> None:
        self._keep_scalars()
        self._t.fleet_revision += 1
        self._t.revision += 1

    def vehicle(self, vehicle_id: str) -> VehicleRow | None:
        return self._t.vehicles.get(vehicle_id)

    def vehicle_and_order(self, vehicle_id: str) -> tuple[VehicleRow, OrderRow | None] | None:
        vehicle = self._t.vehicles.get(vehicle_id)
        return None if vehicle is None else (vehicle, self._t.orders.get(vehicle_id))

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
    ) -> None:
        self._keep(self._t.vehicles, vehicle_id)
        self._t.vehicles[vehicle_id] = VehicleRow(vehicle_id, state, node_index, time, last_link)
        if x is not None and y is not None:
            self._keep(self._t.positions, vehicle_id)
            self._t.positions[vehicle_id] = (x, y)

    def vehicles(self) -> list[VehicleRow]:
        return [self._t.vehicles[k] for k in sorted(self._t.vehicles)]

    def fleet(self) -> list[FleetRow]:
        t = self._t
        out = []
        for v in self.vehicles():
            x, y = t.positions.get(v.id, (None, None))
            out.append(FleetRow(v.id, t.names[v.id], v.state, v.node_index, x, y, v.state_time))
        return out

    def free_placed_count(self) -> int:
        return sum(
            v.node_index is not None and v.state == "free" for v in self._t.vehicles.values()
        )

    def placed_count(self) -> int:
        return sum(v.node_index is not None for v in self._t.vehicles.values())

    # -- assignments

    def order(self, vehicle_id: str) -> OrderRow | None:
        return self._t.orders.get(vehicle_id)

    def orders(self) -> dict[str, OrderRow]:
        return dict(self._t.orders)

    def put_orders(self, orders: Sequence[OrderRow]) -> None:
        for order in orders:
            self._keep(self._t.orders, order.vehicle_id)
            self._t.orders[order.vehicle_id] = order

    def lock_assignments(self, *, wait: bool = True) -> bool:
        """Always taken: transactions are serialised by the stores' lock."""
        return True

    def mark_assigned(self, horizon: int, fleet_revision: int) -> None:
        self._keep_scalars()
        t = self._t
        t.assigned_revision = fleet_revision
        t.assigned_horizon = horizon
        t.revision += 1

    # -- plans

    def plan(self, network_id: int, horizon: int) -> PlanRow | None:
        return self._t.plans.get(horizon)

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
        t = self._t
        if horizon in t.plans:
            return False
        self._keep(t.plans, horizon)
        self._keep_scalars()
        t.plans[horizon] = PlanRow(
            t.next_plan_id,
            network_id,
            horizon,
            "computing",
            planner,
            eta,
            (),
            0.0,
            0.0,
            0,
            claimed_at=now,
            claimed_by=by,
        )
        t.next_plan_id += 1
        return True

    def take_over_plan(
        self, plan_id: int, claimed_at: float | None, *, by: str, now: float
    ) -> bool:
        for h, p in self._t.plans.items():
            if p.id == plan_id and p.status == "computing" and p.claimed_at == claimed_at:
                self._keep(self._t.plans, h)
                self._t.plans[h] = replace(p, claimed_at=now, claimed_by=by)
                return True
        return False

    def reclaim_plan(self, plan_id: int, n_vehicles: int, *, by: str, now: float) -> bool:
        for h, p in self._t.plans.items():
            if p.id == plan_id and p.status == "done" and p.n_vehicles == n_vehicles:
                self._keep(self._t.plans, h)
                self._t.plans[h] = replace(p, status="computing", claimed_at=now, claimed_by=by)
                return True
        return False

    def release_plan(self, network_id: int, horizon: int) -> None:
        p = self._t.plans.get(horizon)
        if p is not None and p.status == "computing":
            self._keep(self._t.plans, horizon)
            del self._t.plans[horizon]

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
    ) -> None:
        p = self._t.plans[horizon]
        self._keep(self._t.plans, horizon)
        self._t.plans[horizon] = replace(
            p,
            status="done",
            vehicles=vehicles,
            objective=objective,
            compute_ms=compute_ms,
            n_vehicles=n_vehicles,
        )


def _by_horizon(item: tuple[tuple[int, int], int]) -> tuple[int, int]:
    (node, horizon), _count = item
    return horizon, node


class MemoryStores:
    """Transactions over one set of in-memory tables, starting with `network` loaded.

    Only the current network's statistics are kept: loading another one forgets them.
    """

    def __init__(self, network: Network, *, name: str = "network") -> None:
        self._tables = _Tables(network, name)
        self._lock = threading.RLock()
        self._plan_lock = threading.Lock()

    @contextmanager
    def write(self) -> Iterator[MemoryStore]:
        with self._lock:
            undo: list[Callable[[], None]] = []
            try:
                yield MemoryStore(self._tables, undo)
            except BaseException:
                for step in reversed(undo):
                    step()
                raise

    @contextmanager
    def read(self) -> Iterator[MemoryStore]:
        with self._lock:
            yield MemoryStore(self._tables)

    def wait_for_assigner(self) -> None:
        """:meth:`app.store.Stores.wait_for_assigner`: nothing to wait for (transactions are
        serialised by the stores' lock)."""

    @contextmanager
    def plan_lock(self, network_id: int, horizon: int) -> Iterator[bool]:
        """:meth:`app.store.Stores.plan_lock`: one lock for every plan (the tables, and so
        every claim, live and die with this process)."""
        held = self._plan_lock.acquire(blocking=False)
        try:
            yield held
        finally:
            if held:
                self._plan_lock.release()

    def wait_for_plan_lock(self, network_id: int, horizon: int) -> None:
        """:meth:`app.store.Stores.wait_for_plan_lock`: the one plan lock, taken and given
        back."""
        with self._plan_lock:
            pass
