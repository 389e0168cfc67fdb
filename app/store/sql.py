"""The service's store: SQLAlchemy Core statements on one session's transaction.

Statistics are added in SQL (``x = x + d``), so concurrent batches all count; statements are
built once (they only take bound parameters) and run on the session's connection, which skips
the ORM's per-statement bookkeeping on the hot paths.
"""

from __future__ import annotations

import fcntl
import json
import os
import threading
from collections.abc import Callable, Hashable, Iterator, Sequence
from contextlib import contextmanager
from functools import lru_cache
from typing import Any

import numpy as np
from sqlalchemy import (
    ARRAY,
    BigInteger,
    CursorResult,
    Engine,
    Float,
    Integer,
    Select,
    String,
    any_,
    bindparam,
    case,
    delete,
    exists,
    func,
    insert,
    or_,
    select,
    update,
)
from sqlalchemy.dialects import postgresql, sqlite
from sqlalchemy.exc import DBAPIError, IntegrityError
from sqlalchemy.orm import Session

from app.db import PG_POOL_SIZE, create_db_engine, create_session_factory, writer_slots
from app.engine import Network
from app.models import (
    Assignment,
    Batch,
    ForgettingSum,
    HailCount,
    LinkStat,
    NetworkRecord,
    NodeStat,
    PlanRecord,
    ServiceState,
    Vehicle,
)
from app.store import (
    AssignmentView,
    FleetRow,
    HailRow,
    IngestView,
    NetworkCache,
    NetworkRow,
    OrderRow,
    PlanRow,
    StateRow,
    Stats,
    VehicleRow,
)
from app.store._driver import Precompiled, run_sql
from app.store.delta import Delta, join, split
from app.vocabulary import VehicleState

__all__ = ["SqlStore", "SqlStores", "forgetting_sums"]


_STATE_SELECT = select(
    ServiceState.clock,
    ServiceState.started,
    ServiceState.revision,
    ServiceState.fleet_revision,
    ServiceState.assigned_revision,
    ServiceState.assigned_horizon,
).where(ServiceState.id == 1)
_STATE = Precompiled(_STATE_SELECT)
# FOR NO KEY UPDATE, the lock the UPDATE takes anyway; a no-op on SQLite, whose writers are
# serialized.
_STATE_FOR_UPDATE = Precompiled(_STATE_SELECT.with_for_update(key_share=True))
_CURRENT_NETWORK = Precompiled(select(NetworkRecord.id).where(NetworkRecord.current))
_TOKEN_OF = select(Vehicle.token_hash).where(Vehicle.id == bindparam("b_id"))
_TOKEN_HASH = Precompiled(_TOKEN_OF)
_TOKEN_OWNER = Precompiled(
    select(Vehicle.id).where(Vehicle.token_hash == bindparam("b_hash")).limit(1)
)
_EXISTING = Precompiled(
    select(Batch.digest, Batch.n_observations, Batch.body).where(
        Batch.vehicle_id == bindparam("b_vehicle"), Batch.seq == bindparam("b_seq")
    )
)


def _advance(greatest: Any) -> Any:
    """The clock's update (:meth:`SqlStore.advance`), `greatest` the dialect's scalar maximum.

    Every right-hand side reads the row as it was before the update.  Each vehicle's latest
    event time only grows, so the two largest follow from the batch alone: the lead vehicle
    only raises the lead; another one above the lead takes it over (the old lead becomes the
    second), and below it raises the second.
    """
    state = ServiceState
    vehicle = bindparam("b_vehicle", type_=String)
    time = bindparam("b_time", type_=Float)
    leading = or_(state.clock_lead_vehicle.is_(None), state.clock_lead_vehicle == vehicle)
    second = case(
        (leading, state.clock_second),
        (time > state.clock_lead, state.clock_lead),
        (state.clock_second.is_(None), time),
        else_=greatest(state.clock_second, time),
    )
    lead = greatest(state.clock_lead, time)
    alone = ~exists().where(Vehicle.id != vehicle)
    quorum = func.coalesce(second, case((alone, lead)), state.clock)
    return (
        update(state)
        .where(state.id == 1)
        .values(
            clock=greatest(state.clock, bindparam("b_start", type_=Float), quorum),
            clock_lead_vehicle=case(
                (or_(state.clock_lead_vehicle.is_(None), time > state.clock_lead), vehicle),
                else_=state.clock_lead_vehicle,
            ),
            clock_lead=lead,
            clock_second=second,
            started=True,
            revision=state.revision + 1,
            fleet_revision=state.fleet_revision + bindparam("b_fleet"),
        )
        .returning(state.clock)
    )


def _advance_and_mark() -> Select[Any]:
    """On PostgreSQL, :func:`_advance` and, with ``b_fleet`` 1, the vehicle's
    ``changed_revision`` set to the fleet revision it made: one statement (data-modifying
    CTEs), so the state row, which the advance holds until COMMIT, waits for no round trip
    in between."""
    advanced = _advance(func.greatest).returning(ServiceState.fleet_revision).cte("advanced")
    marked = (
        update(Vehicle)
        .where(Vehicle.id == bindparam("b_vehicle", type_=String), bindparam("b_fleet") == 1)
        .values(changed_revision=select(advanced.c.fleet_revision).scalar_subquery())
        .returning(Vehicle.id)
        .cte("marked")
    )
    return select(advanced.c.clock).add_cte(marked)


# SQLite's many-argument max() is the scalar one.
_ADVANCE = Precompiled({"sqlite": _advance(func.max), "postgresql": _advance_and_mark()})
# After _ADVANCE on SQLite, in its transaction (the only writer): the revision it made.
_MARK_CHANGED = Precompiled(
    update(Vehicle)
    .where(Vehicle.id == bindparam("b_vehicle", type_=String))
    .values(
        changed_revision=select(ServiceState.fleet_revision)
        .where(ServiceState.id == 1)
        .scalar_subquery()
    )
)
_ORDER_VALUES = {
    "horizon": bindparam("b_horizon", type_=BigInteger),
    "kind": bindparam("b_kind", type_=String),
    "node_index": bindparam("b_node"),
    "route": bindparam("b_route", type_=String),
    "version": bindparam("b_version"),
}
# A reassignment writes every changed order: the hot statements of assignment.
_INSERT_ORDER = Precompiled(
    insert(Assignment).values(vehicle_id=bindparam("b_vehicle", type_=String), **_ORDER_VALUES)
)
_UPDATE_ORDER = Precompiled(
    update(Assignment)
    .where(Assignment.vehicle_id == bindparam("b_vehicle", type_=String))
    .values(_ORDER_VALUES)
)
_BUMP_FLEET = (
    update(ServiceState)
    .where(ServiceState.id == 1)
    .values(fleet_revision=ServiceState.fleet_revision + 1, revision=ServiceState.revision + 1)
)
_VEHICLE = select(
    Vehicle.id, Vehicle.state, Vehicle.node_index, Vehicle.state_time, Vehicle.last_link
)
_MOVE = (
    update(Vehicle)
    .where(Vehicle.id == bindparam("b_id"))
    .values(
        state=bindparam("b_state"),
        node_index=bindparam("b_node"),
        state_time=bindparam("b_time"),
        last_link=bindparam("b_link"),
        revision=Vehicle.revision + 1,
    )
)
_MOVE_XY = _MOVE.values(x=bindparam("b_x"), y=bindparam("b_y"))
_VEHICLE_BY_ID = _VEHICLE.where(Vehicle.id == bindparam("b_id"))
# The statements of position reports and assignment reads, compiled once (see Precompiled).
_P_VEHICLE = Precompiled(_VEHICLE_BY_ID)
_P_VEHICLES = Precompiled(_VEHICLE.order_by(Vehicle.id))
_P_MOVE = Precompiled(_MOVE)
_P_MOVE_XY = Precompiled(_MOVE_XY)
_PLACED = select(func.count()).select_from(Vehicle).where(Vehicle.node_index.is_not(None))
_P_PLACED = Precompiled(_PLACED)
_P_FREE_PLACED = Precompiled(_PLACED.where(Vehicle.state == "free"))
# Statistics rows are added to with one driver ``executemany``: SQLAlchemy's per-row parameter
# processing would cost more than the statements themselves.
_LINKS = Precompiled(
    update(LinkStat)
    .where(LinkStat.network_id == bindparam("b_net"), LinkStat.link_index == bindparam("b_i"))
    .values(
        pedestrians=LinkStat.pedestrians + bindparam("b_1"),
        window_us=LinkStat.window_us + bindparam("b_2"),
        last_us=func.max(LinkStat.last_us, bindparam("b_3")),
    )
)
_NODES_SET = update(NodeStat).where(
    NodeStat.network_id == bindparam("b_net"), NodeStat.node_index == bindparam("b_i")
)
_NODES = Precompiled(
    _NODES_SET.values(
        customers=NodeStat.customers + bindparam("b_1"),
        non_customers=NodeStat.non_customers + bindparam("b_2"),
    )
)
# With node windows the watermarks move too, to the larger of theirs and the delta's (SQLite's
# two-argument max() is the scalar one).  Batches without node windows keep _NODES.
_NODES_MARKED = Precompiled(
    _NODES_SET.values(
        customers=NodeStat.customers + bindparam("b_1"),
        non_customers=NodeStat.non_customers + bindparam("b_2"),
        observed_until_us=func.max(NodeStat.observed_until_us, bindparam("b_3")),
        window_us=NodeStat.window_us + bindparam("b_4"),
    )
)
_MARKS_COLUMNS = (NodeStat.node_index, NodeStat.observed_until_us)
# SQLite: the rows of an index range (a primary-key range scan: twice as fast as a list of
# indexes for the few nodes of a batch), or, when the nodes are few in a wide range, the
# indexes as one JSON array (one statement, compiled once, whatever their number).
_SQLITE_WATERMARKS_RANGE = Precompiled(
    select(*_MARKS_COLUMNS).where(
        NodeStat.network_id == bindparam("b_net"),
        NodeStat.node_index.between(bindparam("b_lo"), bindparam("b_hi")),
    )
)
# PostgreSQL: as an array, the rows locked in index order, as _PG_NODES locks them.
_NODE_WATERMARKS = Precompiled(
    {
        "sqlite": select(*_MARKS_COLUMNS).where(
            NodeStat.network_id == bindparam("b_net"),
            NodeStat.node_index.in_(
                select(func.json_each(bindparam("b_i")).table_valued("value").c.value)
            ),
        ),
        "postgresql": select(*_MARKS_COLUMNS)
        .where(
            NodeStat.network_id == bindparam("b_net"),
            NodeStat.node_index == any_(bindparam("b_i", type_=ARRAY(BigInteger))),
        )
        .order_by(NodeStat.node_index)
        .with_for_update(key_share=True),
    }
)
# The key of the PostgreSQL advisory lock that batches with node observations take before
# they are logged (see SqlStore.lock_node_windows): any fixed 64-bit number ("hailnode").
NODE_WINDOWS_LOCK = 0x6861_696C_6E6F_6465
# A transaction's advisory lock of key ``b_key``: the node windows' and the assigners'.
_XACT_LOCK = Precompiled(
    {"postgresql": select(func.pg_advisory_xact_lock(bindparam("b_key", type_=BigInteger)))}
)


def _pg_bulk_add(
    table: Any, index: Any, first: Any, second: Any, mark: Any = None, fourth: Any = None
) -> tuple[Precompiled, Precompiled]:
    """PostgreSQL statements adding arrays of increments to a statistics table in one go: a
    lock of the rows in index order (concurrent writers then lock them in the same order, so
    they cannot deadlock), then one ``UPDATE ... FROM unnest(...)``.  psycopg's ``executemany``
    costs about 30 us of Python per row.  With `mark`, that column is also moved to the
    larger of it and the array ``b_3``; with `fourth` (and `mark`), the array ``b_4`` is
    added to it."""
    names = ("b_i", "b_1", "b_2") if mark is None else ("b_i", "b_1", "b_2", "b_3")
    if fourth is not None:
        names = (*names, "b_4")
    arrays = {name: bindparam(name, type_=ARRAY(BigInteger)) for name in names}
    lock = (
        select(index)
        .where(table.c.network_id == bindparam("b_net"), index == any_(arrays["b_i"]))
        .order_by(index)
        .with_for_update(key_share=True)
    )
    d = select(
        func.unnest(arrays["b_i"]).label("i"),
        func.unnest(arrays["b_1"]).label("a"),
        func.unnest(arrays["b_2"]).label("b"),
        *([] if mark is None else [func.unnest(arrays["b_3"]).label("w")]),
        *([] if fourth is None else [func.unnest(arrays["b_4"]).label("f")]),
    ).subquery("d")
    values = {first: first + d.c.a, second: second + d.c.b}
    if mark is not None:
        values[mark] = func.greatest(mark, d.c.w)
    if fourth is not None:
        values[fourth] = fourth + d.c.f
    add = (
        update(table).where(table.c.network_id == bindparam("b_net"), index == d.c.i).values(values)
    )
    return Precompiled({"postgresql": lock}), Precompiled({"postgresql": add})


_PG_LINKS = _pg_bulk_add(
    LinkStat.__table__,
    LinkStat.link_index,
    LinkStat.pedestrians,
    LinkStat.window_us,
    LinkStat.last_us,
)
_PG_NODES = _pg_bulk_add(
    NodeStat.__table__, NodeStat.node_index, NodeStat.customers, NodeStat.non_customers
)
_PG_NODES_MARKED = _pg_bulk_add(
    NodeStat.__table__,
    NodeStat.node_index,
    NodeStat.customers,
    NodeStat.non_customers,
    NodeStat.observed_until_us,
    NodeStat.window_us,
)
# Forgetting sums: added to (``hi``, ``lo`` both only grow), or created by the first term.
_ADD_DECAY = Precompiled(
    {
        name: (
            lambda stmt: stmt.on_conflict_do_update(
                index_elements=["network_id", "stat", "item", "epoch"],
                set_={
                    "hi": ForgettingSum.hi + stmt.excluded.hi,
                    "lo": ForgettingSum.lo + stmt.excluded.lo,
                },
            )
        )(
            dialect.insert(ForgettingSum).values(
                network_id=bindparam("b_net"),
                stat=bindparam("b_stat"),
                item=bindparam("b_i"),
                epoch=bindparam("b_epoch"),
                hi=bindparam("b_hi"),
                lo=bindparam("b_lo"),
            )
        )
        for name, dialect in (("postgresql", postgresql), ("sqlite", sqlite))
    }
)
_BATCH_COLUMNS = (
    "vehicle_id",
    "seq",
    "digest",
    "body",
    "network_id",
    "event_time",
    "n_observations",
)
_INSERT_BATCH = Precompiled(
    {
        # Not ``rowcount`` afterwards: with RETURNING (implicit for the key) drivers report -1.
        name: dialect.insert(Batch)
        .values({c: bindparam(f"b_{c}") for c in _BATCH_COLUMNS})
        .on_conflict_do_nothing()
        .returning(Batch.id)
        for name, dialect in (("postgresql", postgresql), ("sqlite", sqlite))
    }
)
_ORDER_COLUMNS = (
    Assignment.vehicle_id,
    Assignment.horizon,
    Assignment.kind,
    Assignment.node_index,
    Assignment.route,
    Assignment.version,
)


_P_ORDER = Precompiled(select(*_ORDER_COLUMNS).where(Assignment.vehicle_id == bindparam("b_id")))
_P_ORDERS = Precompiled(select(*_ORDER_COLUMNS))
_PLAN_COLUMNS = (
    PlanRecord.id,
    PlanRecord.network_id,
    PlanRecord.horizon,
    PlanRecord.status,
    PlanRecord.planner,
    PlanRecord.eta,
    PlanRecord.vehicles,
    PlanRecord.objective,
    PlanRecord.compute_ms,
    PlanRecord.n_vehicles,
    PlanRecord.claimed_at,
    PlanRecord.claimed_by,
)
# The lock of a plan being computed (SqlStores.plan_lock): on PostgreSQL a session advisory
# lock of the two-integer kind, keyed by network and horizon (the node windows' lock is of the
# one-bigint kind: the two never meet).
_TRY_PLAN_LOCK = select(
    func.pg_try_advisory_lock(bindparam("k1", type_=Integer), bindparam("k2", type_=Integer))
)
_PLAN_UNLOCK = select(
    func.pg_advisory_unlock(bindparam("k1", type_=Integer), bindparam("k2", type_=Integer))
)
_WAIT_FOR_PLAN = select(
    func.pg_advisory_lock_shared(bindparam("k1", type_=Integer), bindparam("k2", type_=Integer))
)
_DONE_WAITING_FOR_PLAN = select(
    func.pg_advisory_unlock_shared(bindparam("k1", type_=Integer), bindparam("k2", type_=Integer))
)
_P_LINK_STATS = Precompiled(
    select(LinkStat.link_index, LinkStat.pedestrians, LinkStat.window_us, LinkStat.last_us).where(
        LinkStat.network_id == bindparam("b_net")
    )
)
_P_NODE_STATS = Precompiled(
    select(
        NodeStat.node_index,
        NodeStat.customers,
        NodeStat.non_customers,
        NodeStat.observed_until_us,
        NodeStat.window_us,
    ).where(NodeStat.network_id == bindparam("b_net"))
)
_P_PLAN = Precompiled(
    select(*_PLAN_COLUMNS).where(
        PlanRecord.network_id == bindparam("b_net"), PlanRecord.horizon == bindparam("b_horizon")
    )
)

_NET_ID = select(NetworkRecord.id).where(NetworkRecord.current).scalar_subquery()
_VIEW_PLAN = select(PlanRecord.status, PlanRecord.n_vehicles).where(
    PlanRecord.network_id == _NET_ID, PlanRecord.horizon == ServiceState.assigned_horizon
)
# Every read of a vehicle's order, in one statement (one snapshot on either database).
_P_VIEW = Precompiled(
    select(
        *_STATE_SELECT.selected_columns,
        _NET_ID,
        _TOKEN_OF.scalar_subquery(),
        _VIEW_PLAN.with_only_columns(PlanRecord.status).scalar_subquery(),
        _VIEW_PLAN.with_only_columns(PlanRecord.n_vehicles).scalar_subquery(),
        _PLACED.scalar_subquery(),
        select(Vehicle.changed_revision).where(Vehicle.id == bindparam("b_id")).scalar_subquery(),
        *_ORDER_COLUMNS,
    )
    .select_from(
        ServiceState.__table__.outerjoin(Assignment, Assignment.vehicle_id == bindparam("b_id"))
    )
    .where(ServiceState.id == 1)
)


# A batch's first read: the clock, the network and the token check in one round trip.
_P_INGEST_VIEW = Precompiled(
    select(
        ServiceState.clock,
        _NET_ID,
        _TOKEN_OF.scalar_subquery(),
    ).where(ServiceState.id == 1)
)
# A position report's vehicle row, locked FOR NO KEY UPDATE (the lock the UPDATE takes anyway;
# a plain FOR UPDATE would conflict with the key-share lock that inserting a batch, its foreign
# key, holds; a no-op on SQLite, whose writers are serialized), and its order,
# and the row's revision twice: as locked, and in the statement's snapshot.  They differ when
# the statement waited for the lock: PostgreSQL then returns the locked row as it is now but the
# joined order as it was in the snapshot, which an assigner may have changed meanwhile.
_SEEN = Vehicle.__table__.alias("seen")
_P_VEHICLE_AND_ORDER = Precompiled(
    select(
        *_VEHICLE.selected_columns,
        *_ORDER_COLUMNS,
        Vehicle.revision,
        select(_SEEN.c.revision).where(_SEEN.c.id == bindparam("b_id")).scalar_subquery(),
    )
    .select_from(Vehicle.__table__.outerjoin(Assignment, Assignment.vehicle_id == Vehicle.id))
    .where(Vehicle.id == bindparam("b_id"))
    .with_for_update(key_share=True, of=Vehicle)
)


# The assigners' turn (SqlStore.lock_assignments): any fixed 64-bit number ("hailasgn").
ASSIGNMENTS_LOCK = 0x6861_696C_6173_676E
_TRY_LOCK_ASSIGNMENTS = Precompiled(
    {"postgresql": select(func.pg_try_advisory_xact_lock(bindparam("b_key", type_=BigInteger)))}
)
_WAIT_FOR_ASSIGNER = select(func.pg_advisory_lock_shared(bindparam("b_key", type_=BigInteger)))
_DONE_WAITING = select(func.pg_advisory_unlock_shared(bindparam("b_key", type_=BigInteger)))
_MARK_ASSIGNED = Precompiled(
    update(ServiceState)
    .where(ServiceState.id == 1)
    .values(
        assigned_revision=bindparam("b_fleet", type_=BigInteger),
        assigned_horizon=bindparam("b_horizon", type_=BigInteger),
        revision=ServiceState.revision + 1,
    )
)


def _columns(rows: list[Any]) -> tuple[Any, ...]:
    """The columns of statistics rows: the index as ``intp``, the rest as ``float64`` (every
    count and microsecond total is exact in it, below 2**53)."""
    table = np.array(rows, dtype=np.float64)
    return (table[:, 0].astype(np.intp), *table[:, 1:].T)


def _order(row: Any) -> OrderRow:
    return OrderRow(row[0], row[1], row[2], row[3], _route(row[4]), row[5])


@lru_cache(maxsize=4096)
def _route(text: str) -> tuple[int, ...]:
    """A stored route's links (routes are few: a network's candidates, read over and over)."""
    return tuple(json.loads(text))


def _plan(row: Any) -> PlanRow:
    return PlanRow(
        id=row[0],
        network_id=row[1],
        horizon=row[2],
        status=row[3],
        planner=row[4],
        eta=row[5],
        vehicles=tuple(json.loads(row[6])),
        objective=row[7],
        compute_ms=row[8],
        n_vehicles=row[9],
        claimed_at=row[10],
        claimed_by=row[11],
    )


def forgetting_sums(
    session: Session, network_id: int, *, from_epoch: int | None = None
) -> list[tuple[str, int, int, int]]:
    """``(statistic, index, epoch, sum)`` of a network's forgetting sums (of epochs from
    `from_epoch` on, if given): what :meth:`SqlStore.forgetting_sums` and the log replay's
    comparison read."""
    query = select(
        ForgettingSum.stat,
        ForgettingSum.item,
        ForgettingSum.epoch,
        ForgettingSum.hi,
        ForgettingSum.lo,
    ).where(ForgettingSum.network_id == network_id)
    if from_epoch is not None:
        query = query.where(ForgettingSum.epoch >= from_epoch)
    return [(st, i, e, join(hi, lo)) for st, i, e, hi, lo in session.execute(query)]


class SqlStore:
    """:class:`app.store.Store` on `session`, whose transaction the caller owns."""

    def __init__(self, session: Session, networks: NetworkCache) -> None:
        self.session = session
        self._networks = networks
        self._transaction: Any = None
        self._connection: Any = None

    @property
    def _conn(self) -> Any:
        # The session's connection, looked up once per transaction (``Session.connection()``
        # walks the ORM's transaction state machine on every call).
        transaction = self.session.get_transaction()
        if transaction is None or transaction is not self._transaction:
            self._connection = self.session.connection()
            self._transaction = self.session.get_transaction()
        return self._connection

    def _dialect(self) -> str:
        return self.session.get_bind().dialect.name

    # -- savepoints (group commit: one per job of a shared transaction)

    def savepoint(self) -> None:
        """Begin a savepoint (the transaction first, if none is open)."""
        run_sql(self._conn, "SAVEPOINT hailfleet_job", (), many=False)

    def release_savepoint(self) -> None:
        """Keep what was done since :meth:`savepoint`."""
        run_sql(self._conn, "RELEASE SAVEPOINT hailfleet_job", (), many=False)

    def rollback_to_savepoint(self) -> None:
        """Undo what was done since :meth:`savepoint`, and end it."""
        run_sql(self._conn, "ROLLBACK TO SAVEPOINT hailfleet_job", (), many=False)
        run_sql(self._conn, "RELEASE SAVEPOINT hailfleet_job", (), many=False)

    # -- clock and network

    def state(self, *, for_update: bool = False) -> StateRow:
        row = (_STATE_FOR_UPDATE if for_update else _STATE).execute(self._conn).first()
        assert row is not None, "service_state is created by the first migration's seed"
        return StateRow(float(row[0]), bool(row[1]), *row[2:6])

    def current_network(self) -> tuple[int, Network]:
        row, net = self._current()
        return row.id, net

    def _current(self) -> tuple[NetworkRow, Network]:
        # Records never change once written: only the current one's id is read per call.
        record_id = int(_CURRENT_NETWORK.execute(self._conn).scalar_one())
        entry = self._networks.known(record_id)
        if entry is None:
            name, data = self.session.execute(
                select(NetworkRecord.name, NetworkRecord.data).where(NetworkRecord.id == record_id)
            ).one()
            entry = self._networks.build(record_id, name, data)
        return entry

    def network(self, network_id: int) -> Network:
        entry = self._networks.known(network_id)
        if entry is None:
            found = self.session.execute(
                select(NetworkRecord.name, NetworkRecord.data).where(NetworkRecord.id == network_id)
            ).first()
            if found is None:
                raise ValueError(f"no network record {network_id}")
            entry = self._networks.build(network_id, found[0], found[1])
        return entry[1]

    def assignment_view(self, vehicle_id: str) -> AssignmentView:
        row = _P_VIEW.execute(self._conn, {"b_id": vehicle_id}).one()
        order = None if row[12] is None else _order(row[12:])
        return AssignmentView(
            state=StateRow(float(row[0]), bool(row[1]), *row[2:6]),
            network_id=int(row[6]),
            token_hash=None if row[7] is None else str(row[7]),
            order=order,
            plan_status=row[8],
            plan_vehicles=row[9],
            placed=int(row[10]),
            changed_revision=int(row[11] or 0),
        )

    def ingest_view(self, vehicle_id: str) -> IngestView:
        if "\x00" in vehicle_id:  # PostgreSQL refuses it in a parameter: no such vehicle
            return IngestView(self.state().clock, self.current_network()[0], None)
        row = _P_INGEST_VIEW.execute(self._conn, {"b_id": vehicle_id}).one()
        if row[1] is None:
            self.current_network()  # raises as it does without a current network
        token = None if row[2] is None else str(row[2])
        return IngestView(float(row[0]), int(row[1]), token)

    def network_row(self) -> NetworkRow:
        return self._current()[0]

    def has_network(self) -> bool:
        return _CURRENT_NETWORK.execute(self._conn).first() is not None

    def add_network(self, name: str, net: Network) -> NetworkRow:
        # Not cached here: the record exists once this transaction commits.
        session = self.session
        shape = net.to_dict()
        session.execute(update(NetworkRecord).values(current=False))
        record = NetworkRecord(
            name=name,
            data=json.dumps(shape),
            n_nodes=net.n_nodes,
            n_links=net.n_links,
            current=True,
        )
        session.add(record)
        session.flush()
        session.add_all(
            LinkStat(network_id=record.id, link_index=i, pedestrians=0, window_us=0)
            for i in range(net.n_links)
        )
        session.add_all(
            NodeStat(network_id=record.id, node_index=i, customers=0, non_customers=0)
            for i in range(net.n_nodes)
        )
        session.execute(delete(Assignment))
        session.execute(update(Vehicle).values(node_index=None))
        self.bump_fleet()
        session.flush()
        return NetworkRow(record.id, name, shape["nodes"], shape["links"])

    # -- the event log and statistics

    def batch(self, vehicle_id: str, seq: int) -> tuple[str, int, str] | None:
        row = _EXISTING.execute(self._conn, {"b_vehicle": vehicle_id, "b_seq": seq}).first()
        return None if row is None else (row[0], row[1], row[2])

    def log_batch(self, **values: Any) -> bool:
        params = {f"b_{c}": values[c] for c in _BATCH_COLUMNS}
        return _INSERT_BATCH.execute(self._conn, params).first() is not None

    def lock_node_windows(self) -> None:
        if self._dialect() == "postgresql":
            # Node windows are counted against the watermarks their batch finds, so their
            # result depends on the order batches are applied, and `hailfleet db rebuild`
            # replays the log by id.  Concurrent transactions could apply batches in another
            # order than their ids (each locks its node rows when it gets there), and the
            # replay would then differ.  This lock, held to the end of the transaction and
            # taken before the batch is logged, serializes the batches with node windows from
            # before their ids are drawn until they commit: their log order is the order
            # they were applied in.  Batches without node windows do not take it.
            _XACT_LOCK.execute(self._conn, {"b_key": NODE_WINDOWS_LOCK})

    def node_watermarks(self, network_id: int, nodes: Sequence[int]) -> dict[int, int]:
        if not nodes:
            return {}
        nodes = list(nodes)
        marks = dict.fromkeys(nodes, 0)
        if self._dialect() == "postgresql":
            params: dict[str, Any] = {"b_net": network_id, "b_i": nodes}
            marks.update(_NODE_WATERMARKS.execute(self._conn, params).all())
            return marks
        lo, hi = min(nodes), max(nodes)
        if hi - lo < 4 * len(nodes) + 32:
            params = {"b_net": network_id, "b_lo": lo, "b_hi": hi}
            rows = _SQLITE_WATERMARKS_RANGE.execute(self._conn, params).all()
            marks.update((i, mark) for i, mark in rows if i in marks)
        else:
            params = {"b_net": network_id, "b_i": json.dumps(nodes)}
            marks.update(_NODE_WATERMARKS.execute(self._conn, params).all())
        return marks

    def add_stats(self, network_id: int, delta: Delta) -> None:
        conn = self._conn
        postgres = self._dialect() == "postgresql"
        marks = delta.node_observed_until
        if delta.node_windows and not marks:
            raise ValueError("the node windows of the delta were not counted")
        # Nodes first, then links: a batch with node windows has locked its node rows already
        # (node_watermarks), and every writer must lock them in the same order (PostgreSQL).
        nodes = (_NODES_MARKED, _PG_NODES_MARKED) if marks else (_NODES, _PG_NODES)
        watched = delta.node_window_us if marks else None
        for (updates, bulk), first, second, third, unmarked, fourth in (
            (nodes, delta.node_customers, delta.node_non_customers, marks, 0, watched),
            ((_LINKS, _PG_LINKS), delta.link_pedestrians, delta.link_window_us, None, -1, None),
        ):
            # Rows in index order: concurrent writers lock them in the same order (PostgreSQL).
            # (Every node of the watermarks has a count, if only 0: no third key set.)
            rows = sorted(first.keys() | second.keys())
            if not rows:
                continue
            columns = {
                "b_i": rows,
                "b_1": [first[i] for i in rows],
                "b_2": [second[i] for i in rows],
            }
            if third is None:  # links: every counted link has a time
                third = delta.link_last_us
            if third:
                # The unmarked value for a node with pickups only: max() keeps its watermark
                # (never below 0).
                columns["b_3"] = [third.get(i, unmarked) for i in rows]
            if fourth is not None:  # marked nodes: the time their windows watched
                columns["b_4"] = [fourth.get(i, 0) for i in rows]
            if postgres:
                lock, add = bulk
                if len(rows) > 1:  # one row's update locks it in every order there is
                    lock.execute(conn, {"b_net": network_id, "b_i": rows})
                add.execute(conn, {"b_net": network_id, **columns})
            else:
                updates.executemany_columns(conn, columns, b_net=network_id)
        if delta.decay:
            # In key order, so that concurrent writers lock the rows in one order (PostgreSQL).
            keys = sorted(delta.decay)
            parts = [split(delta.decay[k]) for k in keys]
            _ADD_DECAY.executemany_columns(
                conn,
                {
                    "b_stat": [k[0] for k in keys],
                    "b_i": [k[1] for k in keys],
                    "b_epoch": [k[2] for k in keys],
                    "b_hi": [p[0] for p in parts],
                    "b_lo": [p[1] for p in parts],
                },
                b_net=network_id,
            )
        insert_ = postgresql.insert if postgres else sqlite.insert
        for (node, horizon), served in sorted(delta.hails.items()):
            stmt = insert_(HailCount).values(
                network_id=network_id, node_index=node, horizon=horizon, served=served
            )
            stmt = stmt.on_conflict_do_update(
                index_elements=["network_id", "node_index", "horizon"],
                set_={"served": HailCount.served + stmt.excluded.served},
            )
            conn.execute(stmt)

    def advance(
        self,
        vehicle_id: str,
        event_time: float,
        *,
        fleet_changed: bool,
        clock_start: float,
    ) -> float:
        params = {
            "b_vehicle": vehicle_id,
            "b_time": event_time,
            "b_start": clock_start,
            "b_fleet": 1 if fleet_changed else 0,
        }
        clock = float(_ADVANCE.execute(self._conn, params).scalar_one())
        if fleet_changed and self._dialect() != "postgresql":
            _MARK_CHANGED.execute(self._conn, {"b_vehicle": vehicle_id})
        return clock

    def stats(self, network_id: int, net: Network) -> Stats:
        params = {"b_net": network_id}
        ped = np.zeros(net.n_links)
        win = np.zeros(net.n_links)
        link_last = np.full(net.n_links, np.nan)
        rows = _P_LINK_STATS.execute(self._conn, params).all()
        if rows:
            i, p, w, last = _columns(rows)
            ped[i], win[i] = p, w / 1e6
            seen = last >= 0
            link_last[i[seen]] = last[seen] / 1e6
        cus = np.zeros(net.n_nodes)
        non = np.zeros(net.n_nodes)
        node_last = np.full(net.n_nodes, np.nan)
        watched = np.zeros(net.n_nodes)
        rows = _P_NODE_STATS.execute(self._conn, params).all()
        if rows:
            i, c, n, mark, us = _columns(rows)
            cus[i], non[i], watched[i] = c, n, us / 1e6
            seen = mark > 0
            node_last[i[seen]] = mark[seen] / 1e6
        return Stats(ped, win, cus, non, link_last, node_last, watched)

    def forgetting_sums(
        self, network_id: int, *, from_epoch: int
    ) -> list[tuple[str, int, int, int]]:
        return forgetting_sums(self.session, network_id, from_epoch=from_epoch)

    # -- vehicles

    def hails(self, network_id: int) -> list[HailRow]:
        rows = self.session.execute(
            select(HailCount.horizon, HailCount.node_index, HailCount.served)
            .where(HailCount.network_id == network_id)
            .order_by(HailCount.horizon, HailCount.node_index)
        )
        return [HailRow(int(h), int(n), int(c)) for h, n, c in rows]

    def hails_per_horizon(self, network_id: int, *, limit: int) -> list[tuple[int, int]]:
        total = func.sum(HailCount.served)
        rows = self.session.execute(
            select(HailCount.horizon, total)
            .where(HailCount.network_id == network_id)
            .group_by(HailCount.horizon)
            .order_by(HailCount.horizon.desc())
            .limit(limit)
        ).all()
        return [(int(h), int(n or 0)) for h, n in reversed(rows)]

    def token_owner(self, token_hash: str) -> str | None:
        owner = _TOKEN_OWNER.execute(self._conn, {"b_hash": token_hash}).scalar()
        return None if owner is None else str(owner)

    def token_hash(self, vehicle_id: str) -> str | None:
        if "\x00" in vehicle_id:  # no id holds one, and PostgreSQL refuses it in a parameter
            return None
        value = _TOKEN_HASH.execute(self._conn, {"b_id": vehicle_id}).scalar()
        return None if value is None else str(value)

    def add_vehicle(self, vehicle_id: str, name: str, token_hash: str) -> None:
        self._conn.execute(
            insert(Vehicle).values(
                id=vehicle_id, name=name, token_hash=token_hash, state="free", revision=0
            )
        )

    def bump_fleet(self) -> None:
        self._conn.execute(_BUMP_FLEET)

    def vehicle(self, vehicle_id: str) -> VehicleRow | None:
        row = _P_VEHICLE.execute(self._conn, {"b_id": vehicle_id}).first()
        return None if row is None else VehicleRow(*row)

    def vehicle_and_order(self, vehicle_id: str) -> tuple[VehicleRow, OrderRow | None] | None:
        row = _P_VEHICLE_AND_ORDER.execute(self._conn, {"b_id": vehicle_id}).first()
        if row is None:
            return None
        if row[11] != row[12]:  # it waited for the lock: the order is read again, now
            return VehicleRow(*row[:5]), self.order(vehicle_id)
        return VehicleRow(*row[:5]), None if row[5] is None else _order(row[5:11])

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
        params: dict[str, Any] = {
            "b_id": vehicle_id,
            "b_time": time,
            "b_state": state,
            "b_node": node_index,
            "b_link": last_link,
        }
        if x is not None and y is not None:
            params.update(b_x=x, b_y=y)
            _P_MOVE_XY.execute(self._conn, params)
        else:
            _P_MOVE.execute(self._conn, params)
        # ORM objects of this vehicle loaded earlier are behind the row now.
        for obj in list(self.session.identity_map.values()):
            if isinstance(obj, Vehicle) and obj.id == vehicle_id:
                self.session.expire(obj)

    def vehicles(self) -> list[VehicleRow]:
        return [VehicleRow(*row) for row in _P_VEHICLES.execute(self._conn).all()]

    def fleet(self) -> list[FleetRow]:
        rows: Any = self.session.execute(
            select(
                Vehicle.id,
                Vehicle.name,
                Vehicle.state,
                Vehicle.node_index,
                Vehicle.x,
                Vehicle.y,
                Vehicle.state_time,
            ).order_by(Vehicle.id)
        )
        return [FleetRow(*row) for row in rows]

    def free_placed_count(self) -> int:
        return int(_P_FREE_PLACED.execute(self._conn).scalar_one())

    def placed_count(self) -> int:
        return int(_P_PLACED.execute(self._conn).scalar_one())

    # -- assignments

    def order(self, vehicle_id: str) -> OrderRow | None:
        row = _P_ORDER.execute(self._conn, {"b_id": vehicle_id}).first()
        return None if row is None else _order(row)

    def orders(self) -> dict[str, OrderRow]:
        return {row[0]: _order(row) for row in _P_ORDERS.execute(self._conn).all()}

    def put_orders(self, orders: Sequence[OrderRow]) -> None:
        new: list[dict[str, Any]] = []
        changed: list[dict[str, Any]] = []
        for order in orders:
            (new if order.version == 1 else changed).append(
                {
                    "b_vehicle": order.vehicle_id,
                    "b_horizon": order.horizon,
                    "b_kind": order.kind,
                    "b_node": order.node_index,
                    "b_route": json.dumps(list(order.route)),
                    "b_version": order.version,
                }
            )
        if new:
            _INSERT_ORDER.executemany(self._conn, new)
        if changed:
            _UPDATE_ORDER.executemany(self._conn, changed)

    def lock_assignments(self, *, wait: bool = True) -> bool:
        if self._dialect() != "postgresql":
            return True
        params = {"b_key": ASSIGNMENTS_LOCK}
        if wait:
            _XACT_LOCK.execute(self._conn, params)
            return True
        return bool(_TRY_LOCK_ASSIGNMENTS.execute(self._conn, params).scalar_one())

    def mark_assigned(self, horizon: int, fleet_revision: int) -> None:
        _MARK_ASSIGNED.execute(self._conn, {"b_horizon": horizon, "b_fleet": fleet_revision})

    # -- plans

    def plan(self, network_id: int, horizon: int) -> PlanRow | None:
        row = _P_PLAN.execute(self._conn, {"b_net": network_id, "b_horizon": horizon}).first()
        return None if row is None else _plan(row)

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
        try:
            with self.session.begin_nested():
                self.session.add(
                    PlanRecord(
                        network_id=network_id,
                        horizon=horizon,
                        status="computing",
                        planner=planner,
                        eta=eta,
                        claimed_at=now,
                        claimed_by=by,
                    )
                )
        except IntegrityError:
            return False
        return True

    def take_over_plan(
        self, plan_id: int, claimed_at: float | None, *, by: str, now: float
    ) -> bool:
        claim = (
            PlanRecord.claimed_at.is_(None)
            if claimed_at is None
            else PlanRecord.claimed_at == claimed_at
        )
        result: CursorResult[Any] = self._conn.execute(
            update(PlanRecord)
            .where(PlanRecord.id == plan_id, PlanRecord.status == "computing", claim)
            .values(claimed_at=now, claimed_by=by)
        )
        return bool(result.rowcount)

    def reclaim_plan(self, plan_id: int, n_vehicles: int, *, by: str, now: float) -> bool:
        result: CursorResult[Any] = self._conn.execute(
            update(PlanRecord)
            .where(
                PlanRecord.id == plan_id,
                PlanRecord.status == "done",
                PlanRecord.n_vehicles == n_vehicles,
            )
            .values(status="computing", claimed_at=now, claimed_by=by)
        )
        return bool(result.rowcount)

    def release_plan(self, network_id: int, horizon: int) -> None:
        self._conn.execute(
            delete(PlanRecord).where(
                PlanRecord.network_id == network_id,
                PlanRecord.horizon == horizon,
                PlanRecord.status == "computing",
            )
        )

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
        self._conn.execute(
            update(PlanRecord)
            .where(PlanRecord.network_id == network_id, PlanRecord.horizon == horizon)
            .values(
                status="done",
                vehicles=json.dumps(list(vehicles)),
                objective=objective,
                expected=json.dumps(list(expected)),
                compute_ms=compute_ms,
                n_vehicles=n_vehicles,
            )
        )


class SqlStores:
    """The service's database: its engines, its transactions and its network cache.

    ``write()`` transactions begin with the database's write lock on SQLite, ``read()`` ones
    neither wait for nor block writers (see :func:`app.db.create_db_engine`).

    Parameters
    ----------
    engine : Engine
        The writer engine.
    reader : Engine
        The engine of read-only transactions (may be `engine`).
    route_links : int
        Links per candidate exploration route of the networks read.
    """

    def __init__(self, engine: Engine, reader: Engine, *, route_links: int) -> None:
        self.engine = engine
        self.reader = reader
        self.session_factory = create_session_factory(engine)
        self.read_factory = create_session_factory(reader)
        self.networks = NetworkCache(route_links)
        self._plan_lock_path = _plan_lock_path(engine)
        self._local_plan_lock = threading.Lock()
        self._waits = _SharedWaits()

    @classmethod
    def connect(cls, url: str, *, route_links: int, write_slots: int = PG_POOL_SIZE) -> SqlStores:
        """The database at `url` (:func:`app.db.create_db_engine`: a writer engine of
        `write_slots` connections on PostgreSQL, and a reader engine)."""
        return cls(
            create_db_engine(url, pool_size=write_slots),
            create_db_engine(url, writer=False),
            route_links=route_links,
        )

    @property
    def dialect(self) -> str:
        """The database's dialect name (``"sqlite"``, ``"postgresql"``)."""
        return self.engine.dialect.name

    @property
    def writer_slots(self) -> int:
        """Write transactions that can hold a connection at once (:func:`app.db.writer_slots`)."""
        return writer_slots(self.engine)

    def on(self, session: Session) -> SqlStore:
        """A store on `session`, whose transaction the caller owns."""
        return SqlStore(session, self.networks)

    @contextmanager
    def write(self) -> Iterator[SqlStore]:
        """A write transaction: committed when the block ends, rolled back if it raises."""
        with self.session_factory.begin() as session:
            yield SqlStore(session, self.networks)

    @contextmanager
    def read(self) -> Iterator[SqlStore]:
        """A read-only transaction (never committed)."""
        with self.read_factory() as session:
            yield SqlStore(session, self.networks)

    def wait_for_assigner(self) -> None:
        """:meth:`app.store.Stores.wait_for_assigner`: on PostgreSQL the shared kind of the
        assigners' advisory lock, taken on a reader connection (it waits for the assigner's
        transaction to end) and given back at once; one thread of the process waits so, the
        others who come meanwhile wait for it."""
        if self.dialect != "postgresql":
            return
        params = {"b_key": ASSIGNMENTS_LOCK}
        self._waits.wait(
            "assigner", lambda: self._wait_shared(_WAIT_FOR_ASSIGNER, _DONE_WAITING, params)
        )

    def wait_for_plan_lock(self, network_id: int, horizon: int) -> None:
        """:meth:`app.store.Stores.wait_for_plan_lock`: the lock of :meth:`plan_lock` in its
        shared kind (a ``flock`` on SQLite), taken, waiting for the holder, and given back at
        once; one thread of the process waits so, the others who come meanwhile wait for it."""
        if self.dialect == "postgresql":
            keys = _plan_lock_keys(network_id, horizon)
            self._waits.wait(
                ("plan", network_id, horizon),
                lambda: self._wait_shared(_WAIT_FOR_PLAN, _DONE_WAITING_FOR_PLAN, keys),
            )
        elif self._plan_lock_path is not None:
            path = self._plan_lock_path
            self._waits.wait("plan", lambda: _wait_for_file_lock(path))
        else:
            with self._local_plan_lock:
                pass

    def _wait_shared(self, lock: Select[Any], unlock: Select[Any], params: dict[str, int]) -> None:
        """Take a shared advisory lock on a reader connection, waiting, and give it back."""
        with self.reader.connect() as conn:
            conn.execute(lock, params)
            try:
                conn.execute(unlock, params)
            except DBAPIError:
                # Closing the session gives the lock back as surely (not to the pool with it).
                conn.invalidate()

    @contextmanager
    def plan_lock(self, network_id: int, horizon: int) -> Iterator[bool]:
        """:meth:`app.store.Stores.plan_lock`.

        On PostgreSQL a session advisory lock keyed by (`network_id`, `horizon`), on a
        connection of the reader pool held for the block (the writer pool's are counted for
        the write gate); the server releases it when the session ends, however it ends.  On
        SQLite, whose workers share one machine, an exclusive ``flock`` of the file
        ``<database>-plan.lock`` for every plan (SQLite computes one at a time anyway), which
        the kernel releases when the process dies; on an in-memory database, private to its
        process, a lock of the process.
        """
        if self.dialect == "postgresql":
            with self._advisory_plan_lock(network_id, horizon) as held:
                yield held
        elif self._plan_lock_path is not None:
            with _file_lock(self._plan_lock_path) as held:
                yield held
        else:
            held = self._local_plan_lock.acquire(blocking=False)
            try:
                yield held
            finally:
                if held:
                    self._local_plan_lock.release()

    @contextmanager
    def _advisory_plan_lock(self, network_id: int, horizon: int) -> Iterator[bool]:
        keys = _plan_lock_keys(network_id, horizon)
        with self.reader.connect() as conn:
            held = bool(conn.execute(_TRY_PLAN_LOCK, keys).scalar_one())
            conn.commit()  # the lock is the session's: it outlives the transaction
            try:
                yield held
            finally:
                if held:
                    try:
                        conn.execute(_PLAN_UNLOCK, keys)
                        conn.commit()
                    except DBAPIError:
                        # Closing the session gives the lock back as surely.
                        conn.invalidate()

    def dispose(self) -> None:
        """Close every pooled connection."""
        self.engine.dispose()
        self.reader.dispose()


def _plan_lock_path(engine: Engine) -> str | None:
    """The lock file of a SQLite database's plans, beside it; None for other databases and
    in-memory ones."""
    url = engine.url
    database = (url.database or "").removeprefix("file:")
    if engine.dialect.name != "sqlite" or database in ("", ":memory:"):
        return None
    if url.query.get("mode") == "memory":
        return None
    return os.path.abspath(database) + "-plan.lock"


def _plan_lock_keys(network_id: int, horizon: int) -> dict[str, int]:
    """The plan lock's two 32-bit keys.  Horizons beyond 32 bits wrap around: a collision
    only makes a waiter wait."""
    return {"k1": network_id, "k2": (horizon + 2**31) % 2**32 - 2**31}


class _SharedWaits:
    """Waits for a lock that threads of one process share: the first thread to wait for a
    key does the waiting (a database connection, a file); the threads that come while it
    waits wait for it to finish, and then return with it.

    A thread that rides along may return just after another worker took the lock again;
    its caller finds that when it asks again, and waits again.
    """

    def __init__(self) -> None:
        self._lock = threading.Lock()
        self._waiting: dict[Hashable, threading.Event] = {}

    def wait(self, key: Hashable, wait: Callable[[], None]) -> None:
        """Run `wait` unless a thread is running it for `key`; then wait for that thread."""
        with self._lock:
            done = self._waiting.get(key)
            if done is None:
                done = self._waiting[key] = threading.Event()
                leads = True
            else:
                leads = False
        if not leads:
            done.wait()
            return
        try:
            wait()
        finally:
            with self._lock:
                del self._waiting[key]
            done.set()


def _wait_for_file_lock(path: str) -> None:
    """Wait until no open file holds an exclusive ``flock`` of `path` (:func:`_file_lock`):
    take a shared one on a file of its own, waiting, and give it back."""
    fd = os.open(path, os.O_RDONLY | os.O_CREAT, 0o644)
    try:
        fcntl.flock(fd, fcntl.LOCK_SH)
    finally:
        os.close(fd)  # closing the file gives the lock back


@contextmanager
def _file_lock(path: str) -> Iterator[bool]:
    """Try to take an exclusive ``flock`` of `path` (created if missing), without waiting;
    yields whether it was taken, and gives it back when the block ends.

    Each call opens the file anew: ``flock`` locks belong to the open file, so two threads of
    one process exclude each other too.
    """
    fd = os.open(path, os.O_RDONLY | os.O_CREAT, 0o644)
    try:
        try:
            fcntl.flock(fd, fcntl.LOCK_EX | fcntl.LOCK_NB)
        except BlockingIOError:
            held = False
        else:
            held = True
        yield held
    finally:
        os.close(fd)  # closing the file gives the lock back
