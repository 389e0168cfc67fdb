"""Hails served per node and horizon."""

from __future__ import annotations

from app.dispatching.schemas import CounterPublic
from app.store import Store

__all__ = ["hails"]


def hails(store: Store) -> list[CounterPublic]:
    """Hails served on the current network, by horizon then node."""
    network_id, net = store.current_network()
    return [
        CounterPublic(node=net.node_ids[r.node_index], horizon=r.horizon, served=r.served)
        for r in store.hails(network_id)
    ]
