"""Recompute every statistic from the event log and compare it with what is stored."""

from __future__ import annotations

import json
from collections import Counter
from dataclasses import dataclass, field

from sqlalchemy import delete, select
from sqlalchemy.orm import Session

from app.engine import Network
from app.models import Batch, HailCount, LinkStat, NetworkRecord, NodeStat
from app.observations.delta import resolve
from app.observations.schemas import BatchCreate

__all__ = ["Rebuild", "rebuild"]


@dataclass
class Rebuild:
    """What the log implies, and every stored value that differs from it."""

    batches: int = 0
    differences: list[str] = field(default_factory=list)


def rebuild(session: Session, horizon_s: float, route_links: int, *, fix: bool) -> Rebuild:
    """Replay the log in order; report (and with `fix`, overwrite) differing statistics."""
    out = Rebuild()
    for record in session.scalars(select(NetworkRecord).order_by(NetworkRecord.id)):
        net = Network.from_dict(json.loads(record.data), route_links=route_links)
        ped: Counter[int] = Counter()
        win: Counter[int] = Counter()
        cus: Counter[int] = Counter()
        non: Counter[int] = Counter()
        hails: Counter[tuple[int, int]] = Counter()
        for batch in session.scalars(
            select(Batch).where(Batch.network_id == record.id).order_by(Batch.id)
        ):
            d = resolve(BatchCreate.model_validate_json(batch.body), net, horizon_s)
            ped.update(d.link_pedestrians)
            win.update(d.link_window_us)
            cus.update(d.node_customers)
            non.update(d.node_non_customers)
            hails.update(d.hails)
            out.batches += 1
        seen_links: set[int] = set()
        for row in session.scalars(select(LinkStat).where(LinkStat.network_id == record.id)):
            i = row.link_index
            if not 0 <= i < net.n_links:
                out.differences.append(f"network {record.id}: stored link index {i} is unknown")
                if fix:
                    session.delete(row)
                continue
            seen_links.add(i)
            if (row.pedestrians, row.window_us) != (ped[i], win[i]):
                out.differences.append(
                    f"network {record.id} link {net.link_ids[i]}: stored "
                    f"({row.pedestrians}, {row.window_us} us), log ({ped[i]}, {win[i]} us)"
                )
                if fix:
                    row.pedestrians, row.window_us = ped[i], win[i]
        # A missing row is a difference too: ingest's ``x = x + d`` would skip it silently.
        for i in sorted(set(range(net.n_links)) - seen_links):
            out.differences.append(
                f"network {record.id} link {net.link_ids[i]}: missing, log ({ped[i]}, {win[i]} us)"
            )
            if fix:
                session.add(
                    LinkStat(
                        network_id=record.id, link_index=i, pedestrians=ped[i], window_us=win[i]
                    )
                )
        seen_nodes: set[int] = set()
        for node in session.scalars(select(NodeStat).where(NodeStat.network_id == record.id)):
            i = node.node_index
            if not 0 <= i < net.n_nodes:
                out.differences.append(f"network {record.id}: stored node index {i} is unknown")
                if fix:
                    session.delete(node)
                continue
            seen_nodes.add(i)
            if (node.customers, node.non_customers) != (cus[i], non[i]):
                out.differences.append(
                    f"network {record.id} node {net.node_ids[i]}: stored "
                    f"({node.customers}, {node.non_customers}), log ({cus[i]}, {non[i]})"
                )
                if fix:
                    node.customers, node.non_customers = cus[i], non[i]
        for i in sorted(set(range(net.n_nodes)) - seen_nodes):
            out.differences.append(
                f"network {record.id} node {net.node_ids[i]}: missing, log ({cus[i]}, {non[i]})"
            )
            if fix:
                session.add(
                    NodeStat(
                        network_id=record.id, node_index=i, customers=cus[i], non_customers=non[i]
                    )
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
