"""Read-only queries behind the dashboard's endpoints."""

from __future__ import annotations

from app.dashboard.schemas import FleetVehiclePublic, HailsPublic
from app.engine import Network
from app.engine._validation import integer
from app.store import Store

__all__ = ["fleet", "hails_per_horizon"]


def _names(indices: tuple[int, ...], ids: tuple[str, ...]) -> list[str]:
    return [ids[i] for i in indices if 0 <= i < len(ids)]


def _node(index: int | None, net: Network) -> str | None:
    if index is None or not 0 <= index < len(net.node_ids):
        return None
    return net.node_ids[index]


def fleet(store: Store) -> list[FleetVehiclePublic]:
    """Every vehicle with its last reported state and its order as last stored.

    Parameters
    ----------
    store : Store
        A read-only transaction.

    Returns
    -------
    list of FleetVehiclePublic
        Ordered by vehicle id; a vehicle with no stored order is ``idle``.
    """
    _network_id, net = store.current_network()
    orders = store.orders()
    out: list[FleetVehiclePublic] = []
    for vehicle in store.fleet():
        order = orders.get(vehicle.id)
        out.append(
            FleetVehiclePublic(
                id=vehicle.id,
                name=vehicle.name,
                state=vehicle.state,
                node=_node(vehicle.node_index, net),
                x=vehicle.x,
                y=vehicle.y,
                state_time=vehicle.state_time,
                kind=order.kind if order is not None else "idle",
                target=_node(order.node_index, net) if order is not None else None,
                route=_names(order.route, net.link_ids) if order is not None else [],
                horizon=order.horizon if order is not None else None,
                version=order.version if order is not None else 0,
            )
        )
    return out


def hails_per_horizon(store: Store, horizon_s: float, *, limit: int = 288) -> list[HailsPublic]:
    """Hails served per planning horizon on the current network, the latest `limit` horizons.

    Parameters
    ----------
    store : Store
        A read-only transaction.
    horizon_s : float
        The planning horizon, in seconds.
    limit : int, optional
        How many horizons at most (the latest ones), at least 1.

    Returns
    -------
    list of HailsPublic
        The horizons with hails recorded, oldest first.
    """
    limit = integer(limit, "limit", low=1)
    network_id, _net = store.current_network()
    return [
        HailsPublic(horizon=h, horizon_start=h * horizon_s, served=n)
        for h, n in store.hails_per_horizon(network_id, limit=limit)
    ]
