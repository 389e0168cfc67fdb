"""Accepting observation batches: idempotent, validated, applied whole in one transaction."""

from __future__ import annotations

import hashlib
from collections.abc import Callable

import numpy as np
import numpy.typing as npt

from app.engine import route_done
from app.errors import Conflict, Invalid, TooLarge
from app.observations.delta import count_node_windows, resolve
from app.observations.forgetting import forgetting_of
from app.observations.schemas import BatchAck, BatchCreate, read_logged
from app.settings import Settings
from app.store import Context, IngestView, OrderRow, Store, VehicleRow
from app.store.delta import Delta

__all__ = ["canonical_text", "fleet_changed", "ingest", "slot_vacated"]


def canonical_text(batch: BatchCreate) -> str:
    """The canonical JSON of a batch: pydantic's serialization of the validated batch (every
    field, in the model's order), equal for equal batches however the client spelled them."""
    return batch.model_dump_json()


def ingest(
    store: Store,
    ctx: Context,
    vehicle_id: str,
    batch: BatchCreate,
    *,
    text: str | None = None,
    view: IngestView | None = None,
    on_slot_vacated: Callable[[], None] | None = None,
) -> BatchAck:
    """Accept `batch` from the vehicle, or acknowledge it again if it is a retry.

    The batch is logged first (a retry finds its (vehicle, seq) taken, the one extra read is
    on that path), then validated, then applied: any error undoes the whole transaction, log
    entry included, and the caller's transaction makes the writes one unit.  Node
    observations are counted against their nodes' watermarks, each pedestrian once however
    many shuttles saw it (:mod:`app.observations.windows`).  A batch more than
    ``future_tolerance_s`` ahead of the event-time clock is refused, the first one too; an
    accepted one moves the clock by the quorum of :meth:`app.store.Store.advance`, which one
    shuttle alone cannot drag (unless it is the whole fleet).  The caller counts the
    observations of a new batch in ``ctx.metrics`` once its transaction has committed.

    Parameters
    ----------
    store, ctx
        The transaction's store and the service's settings and metrics.
    vehicle_id
        The authenticated vehicle.
    batch
        The validated batch.
    text
        The JSON text `batch` was validated from, logged as it came (read back with
        :func:`app.observations.schemas.read_logged`); by default its canonical text.  A retry
        is recognised by the digest of the text, or failing that by equal canonical texts.
    view
        :meth:`app.store.Store.ingest_view` of the vehicle, read in this transaction (by the
        caller that checked the token with it); read here if not given.
    on_slot_vacated
        Called (in the transaction) when the batch opens a waiting slot
        (:func:`slot_vacated`): the caller has the fleet reassigned once it has committed, so
        that the slot is given again without waiting for a read that needs it.
    """
    settings = ctx.settings
    if text is None:
        text = canonical_text(batch)
    digest = hashlib.sha256(text.encode()).hexdigest()
    n_items = (
        len(batch.link_counts)
        + len(batch.node_observations)
        + len(batch.pickups)
        + len(batch.dropoffs)
    )
    if view is None:
        view = store.ingest_view(vehicle_id)
    network_id = view.network_id
    net = store.network(network_id)
    if batch.node_observations:
        # Before the batch is logged: batches with node windows are then logged in the order
        # they are applied, which is the order the log replay counts them in.
        store.lock_node_windows()
    inserted = store.log_batch(
        vehicle_id=vehicle_id,
        seq=batch.seq,
        digest=digest,
        body=text,
        network_id=network_id,
        event_time=batch.event_time,
        n_observations=n_items + (batch.status is not None),
    )
    if not inserted:
        # Accepted before, or by a concurrent request that committed first.
        existing = store.batch(vehicle_id, batch.seq)
        assert existing is not None
        return _again(store, existing, digest, batch, settings.clock_start_s)
    if n_items > settings.max_batch_items:
        raise TooLarge(
            f"a batch holds at most {settings.max_batch_items} observations, got {n_items}",
            field="link_counts",
        )
    # Read before the batch was logged: a clock moved since by another vehicle's commit is
    # not seen, and the check is as strict as it was for a batch a moment earlier.
    clock = max(view.clock, settings.clock_start_s)
    if batch.event_time > clock + settings.future_tolerance_s:
        raise Invalid(_too_far_ahead(batch.event_time, clock, settings), field="event_time")
    forgetting = forgetting_of(settings.half_life_s)
    delta = resolve(batch, net, settings.horizon_s, forgetting)
    if delta.node_windows:
        # Every node the batch adds to (its pickups' too) is locked at once, in index order.
        nodes = sorted({w[0] for w in delta.node_windows} | delta.node_customers.keys())
        count_node_windows(delta, store.node_watermarks(network_id, nodes), forgetting)
    store.add_stats(network_id, delta)
    changed, vacated = _apply_state(store, vehicle_id, delta, net.link_destination)
    clock = store.advance(
        vehicle_id,
        batch.event_time,
        fleet_changed=changed,
        clock_start=settings.clock_start_s,
    )
    if vacated and on_slot_vacated is not None:
        on_slot_vacated()
    return BatchAck(seq=batch.seq, duplicate=False, observations=delta.observations, clock=clock)


def _too_far_ahead(event_time: float, clock: float, settings: Settings) -> str:
    """Why a batch `event_time` is refused, and what to do about it."""
    ahead = (
        f"event_time {event_time} is more than {settings.future_tolerance_s} s ahead of the "
        f"service clock {clock}"
    )
    if clock <= settings.clock_start_s:
        return (
            f"{ahead}, which has not started (it starts at HAILFLEET_CLOCK_START_S): if the "
            "shuttles' clocks do not count from there (Unix time, say), set "
            "HAILFLEET_CLOCK_START_S to about their current time"
        )
    return (
        f"{ahead} (the second-latest event time the vehicles reported, a lone shuttle's "
        "latest): check this vehicle's clock; if the whole fleet is this far ahead (after an "
        "outage), raise HAILFLEET_CLOCK_START_S"
    )


def _again(
    store: Store,
    existing: tuple[str, int, str],
    digest: str,
    batch: BatchCreate,
    clock_start: float,
) -> BatchAck:
    logged_digest, observations, logged_body = existing
    if logged_digest != digest and not _same(logged_body, batch):
        raise Conflict(f"batch {batch.seq} was already accepted with a different body", field="seq")
    clock = max(store.state().clock, clock_start)
    return BatchAck(seq=batch.seq, duplicate=True, observations=observations, clock=clock)


def _same(logged_body: str, batch: BatchCreate) -> bool:
    """Whether a logged body is `batch` spelled differently (or logged by an older version)."""
    try:
        return canonical_text(read_logged(logged_body)) == canonical_text(batch)
    except ValueError:  # json.JSONDecodeError and pydantic's ValidationError
        return False


def fleet_changed(
    old: VehicleRow,
    new: VehicleRow,
    order: OrderRow | None,
    link_destination: npt.NDArray[np.intp],
) -> bool:
    """Whether moving a vehicle from `old` to `new` can change any assignment.

    Assignments depend on which vehicles are free, where the unplaced ones appear, and which
    explorers have finished their routes; an explorer still on its route, a vehicle driving to
    (or waiting at) its slot, or one carrying a customer keeps its order wherever it reports
    from.
    """
    if old.state != new.state or old.node_index is None:
        return True
    if new.state != "free" or old.node_index == new.node_index:
        return False
    if order is None or order.kind not in ("route", "wait"):
        return True
    if order.kind == "route":
        return route_done(order.route, new.node_index, new.last_link, link_destination)
    return False


def _last_link(
    delta: Delta, node: int, old: VehicleRow, link_destination: npt.NDArray[np.intp]
) -> int | None:
    """The link the vehicle drove into `node`: its latest link count ending there, else the
    one it had if it has not moved, else unknown."""
    into = [(t, i, link) for t, i, link in delta.link_times if int(link_destination[link]) == node]
    if into:
        return max(into)[2]
    return old.last_link if old.node_index == node else None


def _apply_state(
    store: Store, vehicle_id: str, delta: Delta, link_destination: npt.NDArray[np.intp]
) -> tuple[bool, bool]:
    """Move the vehicle to its latest reported state, unless it already has a later one.

    Returns whether the fleet changed in a way that can change assignments, and whether the
    change opened a waiting slot (:func:`slot_vacated`).  The row is read for update, so
    concurrent batches of one vehicle can neither lose a revision nor move it back to an
    older state.
    """
    if delta.state is None:
        return False, False
    time, _order, node, new_state, x, y = delta.state
    found = store.vehicle_and_order(vehicle_id)
    assert found is not None, "the vehicle was authenticated"
    old, order = found
    if old.state_time is not None and old.state_time > time:
        return False, False
    new = VehicleRow(
        vehicle_id, new_state, node, time, _last_link(delta, node, old, link_destination)
    )
    store.move_vehicle(
        vehicle_id, state=new_state, node_index=node, time=time, x=x, y=y, last_link=new.last_link
    )
    return fleet_changed(old, new, order, link_destination), slot_vacated(new, order)


def slot_vacated(new: VehicleRow, order: OrderRow | None) -> bool:
    """Whether a vehicle that held a waiting slot (its order) has left the free fleet: the
    slot is open, and another vehicle's order can change without any change of its own.

    The fleet is then reassigned in the background (:func:`app.deps.reassign_soon`); the
    fleet's other changes (a vehicle placed, freed, done with its route) change that vehicle's
    own order, which its next read makes.
    """
    return order is not None and order.kind == "wait" and new.state != "free"
