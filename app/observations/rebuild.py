"""Recompute every statistic from the event log and compare it with what is stored.

The log is replayed in its order (batch id), which is the order ingest applied the batches
in: node windows are counted against the watermarks the batches before them left, so the
node watermarks are compared too.
"""

from __future__ import annotations

import json
from collections import Counter
from dataclasses import dataclass, field

from sqlalchemy import delete, select
from sqlalchemy.orm import Session

from app.engine import Network
from app.models import Batch, HailCount, LinkStat, NetworkRecord, NodeStat
from app.observations.delta import count_node_windows, resolve
from app.observations.schemas import read_logged

__all__ = ["Rebuild", "rebuild"]


@dataclass
class Rebuild:
    """What the log implies, and every stored value that differs from it."""

    batches: int = 0
    differences: list[str] = field(default_factory=list)


def _reconcile(
    session: Session,
    out: Rebuild,
    network_id: int,
    model: type[LinkStat] | type[NodeStat],
    kind: str,
    ids: tuple[str, ...],
    columns: tuple[str, ...],
    expected: dict[int, tuple[int, ...]],
    *,
    fix: bool,
) -> None:
    """Compare one table's rows of a network with what the log implies (and repair them).

    A missing row is a difference too: ingest's ``x = x + d`` would skip it silently.
    """
    index_column = f"{kind}_index"
    seen: set[int] = set()
    rows = session.scalars(select(model).where(model.network_id == network_id))
    for row in rows:
        i = getattr(row, index_column)
        if i not in expected:
            out.differences.append(f"network {network_id}: stored {kind} index {i} is unknown")
            if fix:
                session.delete(row)
            continue
        seen.add(i)
        stored = tuple(getattr(row, c) for c in columns)
        if stored != expected[i]:
            out.differences.append(
                f"network {network_id} {kind} {ids[i]}: stored {stored}, log {expected[i]}"
            )
            if fix:
                for c, v in zip(columns, expected[i], strict=True):
                    setattr(row, c, v)
    for i in sorted(set(expected) - seen):
        out.differences.append(f"network {network_id} {kind} {ids[i]}: missing, log {expected[i]}")
        if fix:
            session.add(
                model(
                    network_id=network_id,
                    **{index_column: i},
                    **dict(zip(columns, expected[i], strict=True)),
                )
            )


def rebuild(session: Session, horizon_s: float, route_links: int, *, fix: bool) -> Rebuild:
    """Replay the log in order; report (and with `fix`, overwrite) differing statistics."""
    out = Rebuild()
    for record in session.scalars(select(NetworkRecord).order_by(NetworkRecord.id)):
        net = Network.from_dict(json.loads(record.data), route_links=route_links)
        ped: Counter[int] = Counter()
        win: Counter[int] = Counter()
        cus: Counter[int] = Counter()
        non: Counter[int] = Counter()
        marks: dict[int, int] = {}  # the node watermarks as the log implies them so far
        hails: Counter[tuple[int, int]] = Counter()
        # In log order: the order ingest applied them in (node windows are counted against
        # the watermarks of the batches before; see SqlStore.lock_node_windows).
        for batch in session.scalars(
            select(Batch).where(Batch.network_id == record.id).order_by(Batch.id)
        ):
            d = resolve(read_logged(batch.body), net, horizon_s)
            if d.node_windows:
                count_node_windows(d, marks)
                marks.update(d.node_observed_until)
            ped.update(d.link_pedestrians)
            win.update(d.link_window_us)
            cus.update(d.node_customers)
            non.update(d.node_non_customers)
            hails.update(d.hails)
            out.batches += 1
        _reconcile(
            session,
            out,
            record.id,
            LinkStat,
            "link",
            net.link_ids,
            ("pedestrians", "window_us"),
            {i: (ped[i], win[i]) for i in range(net.n_links)},
            fix=fix,
        )
        _reconcile(
            session,
            out,
            record.id,
            NodeStat,
            "node",
            net.node_ids,
            ("customers", "non_customers", "observed_until_us"),
            {i: (cus[i], non[i], marks.get(i, 0)) for i in range(net.n_nodes)},
            fix=fix,
        )
        stored = {
            (h.node_index, h.horizon): h.served
            for h in session.scalars(select(HailCount).where(HailCount.network_id == record.id))
        }
        if stored != dict(hails):
            out.differences.append(f"network {record.id}: hail counters differ from the log")
            if fix:
                session.execute(delete(HailCount).where(HailCount.network_id == record.id))
                session.add_all(
                    HailCount(network_id=record.id, node_index=n, horizon=h, served=c)
                    for (n, h), c in hails.items()
                )
    session.flush()
    return out
