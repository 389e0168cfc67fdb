"""Accepting observation batches: idempotent, validated, applied whole in one transaction."""

from __future__ import annotations

import hashlib
import json
from typing import Any

from sqlalchemy import bindparam, case, select, update
from sqlalchemy.dialects import postgresql, sqlite
from sqlalchemy.exc import IntegrityError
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


def _state(session: Session) -> ServiceState:
    state = session.get(ServiceState, 1)
    assert state is not None, "service_state is created by the first migration's seed"
    return state


def ingest(session: Session, runtime: Runtime, vehicle: Vehicle, batch: BatchCreate) -> BatchAck:
    """Accept `batch` from `vehicle`, or acknowledge it again if it is a retry."""
    settings = runtime.settings
    text, digest = digest_of(batch)
    existing = session.scalars(
        select(Batch).where(Batch.vehicle_id == vehicle.id, Batch.seq == batch.seq)
    ).first()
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
    state = _state(session)
    if state.started and batch.event_time > state.clock + settings.future_tolerance_s:
        raise Invalid(
            f"event_time {batch.event_time} is more than {settings.future_tolerance_s} s ahead "
            f"of the service clock {state.clock}",
            field="event_time",
        )
    record, net = runtime.networks.current(session)
    delta = resolve(batch, net, settings.horizon_s)
    try:
        with session.begin_nested():
            session.add(
                Batch(
                    vehicle_id=vehicle.id,
                    seq=batch.seq,
                    digest=digest,
                    body=text,
                    network_id=record.id,
                    event_time=batch.event_time,
                    n_observations=delta.observations,
                )
            )
    except IntegrityError:
        # A concurrent request with the same (vehicle, seq) committed first.
        existing = session.scalars(
            select(Batch).where(Batch.vehicle_id == vehicle.id, Batch.seq == batch.seq)
        ).one()
        return _again(session, existing, digest, batch.seq)
    apply_delta(session, record.id, delta)
    runtime.metrics.observations.inc(delta.observations)
    fleet_changed = _apply_state(session, vehicle, delta)
    session.execute(
        update(ServiceState)
        .where(ServiceState.id == 1)
        .values(
            clock=case(
                (ServiceState.clock < batch.event_time, batch.event_time),
                else_=ServiceState.clock,
            ),
            started=True,
            revision=ServiceState.revision + 1,
            fleet_revision=ServiceState.fleet_revision + (1 if fleet_changed else 0),
        )
    )
    session.flush()
    session.refresh(state)
    return BatchAck(
        seq=batch.seq, duplicate=False, observations=delta.observations, clock=state.clock
    )


def _again(session: Session, existing: Batch, digest: str, seq: int) -> BatchAck:
    if existing.digest != digest:
        raise Conflict(f"batch {seq} was already accepted with a different body", field="seq")
    return BatchAck(
        seq=seq, duplicate=True, observations=existing.n_observations, clock=_state(session).clock
    )


def _apply_state(session: Session, vehicle: Vehicle, delta: Delta) -> bool:
    if delta.state is None:
        return False
    time, _order, node, new_state, x, y = delta.state
    if vehicle.state_time is not None and time < vehicle.state_time:
        return False
    vehicle.state = new_state
    vehicle.node_index = node
    vehicle.state_time = time
    if x is not None and y is not None:
        vehicle.x, vehicle.y = x, y
    vehicle.revision += 1
    return True


def apply_delta(session: Session, network_id: int, delta: Delta) -> None:
    """Add `delta` to the statistics in SQL (``x = x + d``), so concurrent batches all count."""
    conn = session.connection()
    if delta.link_pedestrians or delta.link_window_us:
        links = sorted(set(delta.link_pedestrians) | set(delta.link_window_us))
        conn.execute(
            update(LinkStat)
            .where(LinkStat.network_id == network_id, LinkStat.link_index == bindparam("b_i"))
            .values(
                pedestrians=LinkStat.pedestrians + bindparam("b_p"),
                window_us=LinkStat.window_us + bindparam("b_w"),
            ),
            [
                {"b_i": i, "b_p": delta.link_pedestrians[i], "b_w": delta.link_window_us[i]}
                for i in links
            ],
        )
    if delta.node_customers or delta.node_non_customers:
        nodes = sorted(set(delta.node_customers) | set(delta.node_non_customers))
        conn.execute(
            update(NodeStat)
            .where(NodeStat.network_id == network_id, NodeStat.node_index == bindparam("b_i"))
            .values(
                customers=NodeStat.customers + bindparam("b_c"),
                non_customers=NodeStat.non_customers + bindparam("b_n"),
            ),
            [
                {"b_i": i, "b_c": delta.node_customers[i], "b_n": delta.node_non_customers[i]}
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
    session.execute(stmt)
