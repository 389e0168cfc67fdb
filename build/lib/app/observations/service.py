"""Accepting observation batches: idempotent, validated, applied whole in one transaction."""

from __future__ import annotations

import hashlib
import json
from typing import Any

from sqlalchemy import bindparam, case, or_, select, update
from sqlalchemy.dialects import postgresql, sqlite
from sqlalchemy.orm import Session

from app.errors import Conflict, Invalid, TooLarge
from app.models import Batch, HailCount, LinkStat, NodeStat, ServiceState, Vehicle
from app.observations.delta import Delta, resolve
from app.observations.schemas import BatchAck, BatchCreate
from app.runtime import Runtime

__all__ = ["apply_delta", "digest_of", "ingest"]


def digest_of(batch: BatchCreate) -> tuple[str, str]:
    """Canonical JSON of a batch and its SHA-256: what makes a retry recognisable."""
    text = json.dumps(batch.model_dump(mode="json"), sort_keys=True, separators=(",", ":"))
    return text, hashlib.sha256(text.encode()).hexdigest()


# Statements built once (they only take bound parameters); executed on the session's
# connection in Core, which skips the ORM's per-statement bookkeeping on this hot path.
_READ_CLOCK = select(ServiceState.clock, ServiceState.started).where(ServiceState.id == 1)
_EXISTING = select(Batch.digest, Batch.n_observations).where(
    Batch.vehicle_id == bindparam("b_vehicle"), Batch.seq == bindparam("b_seq")
)
_ADVANCE = (
    update(ServiceState)
    .where(ServiceState.id == 1)
    .values(
        clock=case(
            (ServiceState.clock < bindparam("b_time"), bindparam("b_time")),
            else_=ServiceState.clock,
        ),
        started=True,
        revision=ServiceState.revision + 1,
        fleet_revision=ServiceState.fleet_revision + bindparam("b_fleet"),
    )
    .returning(ServiceState.clock)
)
_MOVE = (
    update(Vehicle)
    .where(
        Vehicle.id == bindparam("b_id"),
        or_(Vehicle.state_time.is_(None), Vehicle.state_time <= bindparam("b_time")),
    )
    .values(
        state=bindparam("b_state"),
        node_index=bindparam("b_node"),
        state_time=bindparam("b_time"),
        revision=Vehicle.revision + 1,
    )
)
_MOVE_XY = _MOVE.values(x=bindparam("b_x"), y=bindparam("b_y"))
_LINKS = (
    update(LinkStat)
    .where(LinkStat.network_id == bindparam("b_net"), LinkStat.link_index == bindparam("b_i"))
    .values(
        pedestrians=LinkStat.pedestrians + bindparam("b_p"),
        window_us=LinkStat.window_us + bindparam("b_w"),
    )
)
_NODES = (
    update(NodeStat)
    .where(NodeStat.network_id == bindparam("b_net"), NodeStat.node_index == bindparam("b_i"))
    .values(
        customers=NodeStat.customers + bindparam("b_c"),
        non_customers=NodeStat.non_customers + bindparam("b_n"),
    )
)


def _clock(session: Session) -> tuple[float, bool]:
    """The service clock and whether any batch has been accepted yet."""
    row = session.connection().execute(_READ_CLOCK).first()
    assert row is not None, "service_state is created by the first migration's seed"
    return float(row[0]), bool(row[1])


def _existing(session: Session, vehicle_id: str, seq: int) -> tuple[str, int] | None:
    row = session.connection().execute(_EXISTING, {"b_vehicle": vehicle_id, "b_seq": seq}).first()
    return None if row is None else (row[0], row[1])


_BATCH_COLUMNS = (
    "vehicle_id",
    "seq",
    "digest",
    "body",
    "network_id",
    "event_time",
    "n_observations",
)
_INSERT_BATCH = {
    # Not ``rowcount`` afterwards: with RETURNING (implicit for the key) drivers report -1.
    name: dialect.insert(Batch)
    .values({c: bindparam(f"b_{c}") for c in _BATCH_COLUMNS})
    .on_conflict_do_nothing()
    .returning(Batch.id)
    for name, dialect in (("postgresql", postgresql), ("sqlite", sqlite))
}


def _insert_ignoring_duplicate(session: Session, values: dict[str, Any]) -> bool:
    """Insert a log row; False when one with the same (vehicle, seq) is already committed."""
    stmt = _INSERT_BATCH[session.get_bind().dialect.name]
    params = {f"b_{c}": values[c] for c in _BATCH_COLUMNS}
    return session.connection().execute(stmt, params).first() is not None


def ingest(session: Session, runtime: Runtime, vehicle: Vehicle, batch: BatchCreate) -> BatchAck:
    """Accept `batch` from `vehicle`, or acknowledge it again if it is a retry."""
    settings = runtime.settings
    text, digest = digest_of(batch)
    existing = _existing(session, vehicle.id, batch.seq)
    if existing is not None:
        return _again(session, existing, digest, batch.seq)
    n_items = (
        len(batch.link_counts)
        + len(batch.node_observations)
        + len(batch.pickups)
        + len(batch.dropoffs)
    )
    if n_items > settings.max_batch_items:
        raise TooLarge(
            f"a batch holds at most {settings.max_batch_items} observations, got {n_items}",
            field="link_counts",
        )
    clock, started = _clock(session)
    if started and batch.event_time > clock + settings.future_tolerance_s:
        raise Invalid(
            f"event_time {batch.event_time} is more than {settings.future_tolerance_s} s ahead "
            f"of the service clock {clock}",
            field="event_time",
        )
    record, net = runtime.networks.current(session)
    delta = resolve(batch, net, settings.horizon_s)
    inserted = _insert_ignoring_duplicate(
        session,
        {
            "vehicle_id": vehicle.id,
            "seq": batch.seq,
            "digest": digest,
            "body": text,
            "network_id": record.id,
            "event_time": batch.event_time,
            "n_observations": delta.observations,
        },
    )
    if not inserted:
        # A concurrent request with the same (vehicle, seq) committed first.
        existing = _existing(session, vehicle.id, batch.seq)
        assert existing is not None
        return _again(session, existing, digest, batch.seq)
    apply_delta(session, record.id, delta)
    fleet_changed = _apply_state(session, vehicle, delta)
    clock = (
        session.connection()
        .execute(_ADVANCE, {"b_time": batch.event_time, "b_fleet": 1 if fleet_changed else 0})
        .scalar_one()
    )
    runtime.metrics.observations.inc(delta.observations)
    return BatchAck(seq=batch.seq, duplicate=False, observations=delta.observations, clock=clock)


def _again(session: Session, existing: tuple[str, int], digest: str, seq: int) -> BatchAck:
    if existing[0] != digest:
        raise Conflict(f"batch {seq} was already accepted with a different body", field="seq")
    return BatchAck(seq=seq, duplicate=True, observations=existing[1], clock=_clock(session)[0])


def _apply_state(session: Session, vehicle: Vehicle, delta: Delta) -> bool:
    """Move the vehicle to its latest reported state, unless it already has a later one.

    One conditional ``UPDATE`` (not read-modify-write in Python), so that concurrent batches of
    one vehicle can neither lose a revision nor move it back to an older state.
    """
    if delta.state is None:
        return False
    time, _order, node, new_state, x, y = delta.state
    params = {"b_id": vehicle.id, "b_time": time, "b_state": new_state, "b_node": node}
    if x is not None and y is not None:
        params.update(b_x=x, b_y=y)
        result = session.connection().execute(_MOVE_XY, params)
    else:
        result = session.connection().execute(_MOVE, params)
    if not result.rowcount:
        return False
    if vehicle in session:
        session.expire(vehicle)  # the loaded object is behind the row now; reload if read again
    return True


def apply_delta(session: Session, network_id: int, delta: Delta) -> None:
    """Add `delta` to the statistics in SQL (``x = x + d``), so concurrent batches all count."""
    conn = session.connection()
    if delta.link_pedestrians or delta.link_window_us:
        links = sorted(set(delta.link_pedestrians) | set(delta.link_window_us))
        conn.execute(
            _LINKS,
            [
                {
                    "b_net": network_id,
                    "b_i": i,
                    "b_p": delta.link_pedestrians[i],
                    "b_w": delta.link_window_us[i],
                }
                for i in links
            ],
        )
    if delta.node_customers or delta.node_non_customers:
        nodes = sorted(set(delta.node_customers) | set(delta.node_non_customers))
        conn.execute(
            _NODES,
            [
                {
                    "b_net": network_id,
                    "b_i": i,
                    "b_c": delta.node_customers[i],
                    "b_n": delta.node_non_customers[i],
                }
                for i in nodes
            ],
        )
    for (node, horizon), served in sorted(delta.hails.items()):
        _upsert_hails(session, network_id, node, horizon, served)


def _upsert_hails(session: Session, network_id: int, node: int, horizon: int, served: int) -> None:
    values: dict[str, Any] = {
        "network_id": network_id,
        "node_index": node,
        "horizon": horizon,
        "served": served,
    }
    dialect = session.get_bind().dialect.name
    insert = postgresql.insert if dialect == "postgresql" else sqlite.insert
    stmt = insert(HailCount).values(**values)
    stmt = stmt.on_conflict_do_update(
        index_elements=["network_id", "node_index", "horizon"],
        set_={"served": HailCount.served + stmt.excluded.served},
    )
    session.connection().execute(stmt)
