"""Read-only queries behind the dashboard's endpoints."""

from __future__ import annotations

import math

from app.dashboard.schemas import Activity, FleetVehiclePublic, HailsPublic
from app.engine import Network, route_ahead, route_done
from app.engine._validation import integer, positive_float, real_number
from app.store import OrderRow, Store
from app.vocabulary import VehicleState

__all__ = ["activity", "fleet", "hails_per_horizon", "hails_series"]


def _names(indices: tuple[int, ...], ids: tuple[str, ...]) -> list[str]:
    return [ids[i] for i in indices if 0 <= i < len(ids)]


def _node(index: int | None, net: Network) -> str | None:
    if index is None or not 0 <= index < len(net.node_ids):
        return None
    return net.node_ids[index]


def activity(
    state: VehicleState,
    node_index: int | None,
    order: OrderRow | None,
    last_link: int | None,
    net: Network,
) -> tuple[Activity, int | None, tuple[int, ...]]:
    """What a vehicle is doing now, from its last report and its stored order together.

    A wait order alone does not say a vehicle waits: it is driving to the node until it
    reports from there.  A route order alone does not say it explores: once it has driven
    the route (:func:`~app.engine.route_done`) it has nothing left to do until its next order.

    Parameters
    ----------
    state : {"free", "serving"}
        Its last reported state.
    node_index : int or None
        The node of its last report (None: it has not reported one on this network).
    order : OrderRow or None
        Its stored order.
    last_link : int or None
        The link it last reported driving into `node_index`, if any.
    net : Network
        The current network.

    Returns
    -------
    activity : {"serving", "waiting", "driving", "exploring", "idle"}
        See :class:`~app.dashboard.schemas.FleetVehiclePublic`.
    node : int or None
        The node it waits at, drives to, or whose route ends at; None otherwise.
    ahead : tuple of int
        The links of its route still ahead (``exploring``), else empty.

    Examples
    --------
    >>> from app.engine.network import grid_network
    >>> from app.store import OrderRow
    >>> net = grid_network(2, 2)
    >>> wait = OrderRow("v", 0, "wait", 3, (), 1)
    >>> activity("free", 0, wait, None, net), activity("free", 3, wait, None, net)
    (('driving', 3, ()), ('waiting', 3, ()))
    >>> activity("serving", 3, wait, None, net)
    ('serving', None, ())
    >>> activity("free", 0, None, None, net)
    ('idle', None, ())
    """
    if state == "serving":
        return "serving", None, ()
    if node_index is None or order is None:
        return "idle", None, ()
    if order.kind == "wait" and order.node_index is not None:
        doing: Activity = "waiting" if order.node_index == node_index else "driving"
        return doing, order.node_index, ()
    if order.kind == "route" and order.route:
        dest = net.link_destination
        valid = all(0 <= i < net.n_links for i in order.route)
        last = last_link if last_link is not None and 0 <= last_link < net.n_links else None
        if valid and not route_done(order.route, node_index, last, dest):
            ahead = route_ahead(order.route, node_index, last, dest)
            return "exploring", int(dest[order.route[-1]]), tuple(int(i) for i in ahead)
    return "idle", None, ()


def fleet(store: Store) -> list[FleetVehiclePublic]:
    """Every vehicle with its last reported state, its order as last stored, and its activity.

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
    last_links = {v.id: v.last_link for v in store.vehicles()}
    out: list[FleetVehiclePublic] = []
    for vehicle in store.fleet():
        order = orders.get(vehicle.id)
        doing, at, ahead = activity(
            vehicle.state, vehicle.node_index, order, last_links.get(vehicle.id), net
        )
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
                activity=doing,
                activity_node=_node(at, net),
                route_ahead=_names(ahead, net.link_ids),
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


def hails_series(
    store: Store, horizon_s: float, *, clock_start_s: float = 0.0, limit: int = 288
) -> list[HailsPublic]:
    """Hails served in every horizon from the first the service can plan to the current one.

    Unlike :func:`hails_per_horizon` the horizons without a hail are there too (``served``
    0), so that a chart of them starts where planning started: horizon
    ``floor(clock_start_s / horizon_s)`` (0 by default, where the event-time clock starts),
    or, once more than `limit` horizons have passed, the oldest of the latest `limit`.

    Parameters
    ----------
    store : Store
        A read-only transaction.
    horizon_s : float
        The planning horizon, in seconds, ``> 0``.
    clock_start_s : float, default 0.0
        Where the service's event-time clock starts (``HAILFLEET_CLOCK_START_S``).
    limit : int, default 288
        How many horizons at most (the latest ones), at least 1.

    Returns
    -------
    list of HailsPublic
        One per horizon, oldest first, up to the current horizon (or a later one with hails:
        a pickup may be reported ahead of the clock).
    """
    limit = integer(limit, "limit", low=1)
    horizon_s = positive_float(horizon_s, "horizon_s")
    clock_start_s = real_number(clock_start_s, "clock_start_s")
    if not math.isfinite(clock_start_s):
        raise ValueError(f"clock_start_s must be finite, got {clock_start_s!r}")
    network_id, _net = store.current_network()
    served = dict(store.hails_per_horizon(network_id, limit=limit))
    current = math.floor(max(store.state().clock, clock_start_s) / horizon_s)
    last = max(current, *served) if served else current
    first = math.floor(clock_start_s / horizon_s)
    if served:
        first = min(first, *served)
    first = max(first, last - limit + 1)
    return [
        HailsPublic(horizon=h, horizon_start=h * horizon_s, served=served.get(h, 0))
        for h in range(first, last + 1)
    ]
