"""Loading and reading networks."""

from __future__ import annotations

import json
from typing import Any

from sqlalchemy import delete, update
from sqlalchemy.orm import Session

from app.engine import Network
from app.errors import Invalid
from app.models import Assignment, LinkStat, NetworkRecord, NodeStat, Vehicle
from app.network.schemas import NetworkCreate, NetworkPublic
from app.runtime import Runtime
from app.store.sql import SqlStore

__all__ = ["load_network", "public"]


def load_network(
    session: Session, runtime: Runtime, body: NetworkCreate | dict[str, Any]
) -> NetworkRecord:
    """Validate a network with the engine and make it the current one.

    Posteriors are kept per network: a new network starts from the prior, and every vehicle's
    order is cleared until the next plan.  Vehicle positions are node indices of the old network,
    so every vehicle is unplaced until it reports its node on the new one.
    """
    data = body.model_dump(exclude_none=True) if isinstance(body, NetworkCreate) else body
    name = str(data.get("name", "network"))
    try:
        net = Network.from_dict(data, route_links=runtime.settings.route_links)
    except ValueError as exc:
        raise Invalid(str(exc), field="network") from exc
    session.execute(update(NetworkRecord).values(current=False))
    record = NetworkRecord(
        name=name,
        data=json.dumps(net.to_dict()),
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
    SqlStore(session, runtime.networks).bump_fleet()
    session.flush()
    return record


def public(record: NetworkRecord) -> NetworkPublic:
    data = json.loads(record.data)
    return NetworkPublic(
        id=record.id,
        name=record.name,
        n_nodes=record.n_nodes,
        n_links=record.n_links,
        nodes=data["nodes"],
        links=data["links"],
    )
