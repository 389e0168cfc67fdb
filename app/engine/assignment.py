"""Online vehicle assignment: fill the plan's waiting slots, send the rest exploring.

The ride-hailing planner (section Ride Hailing Fleet Management, Online Approach) decides how
many vehicles should wait at each node.  This module turns that plan into per-vehicle orders,
greedily and incrementally: it is called again whenever the fleet state changes, e.g. when a
waiting vehicle leaves to serve a customer, and any unassigned vehicle then takes the free slot.
Vehicles left over are given exploration routes (:func:`~app.engine.exploration.plan_exploration`).
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Literal

import numpy as np
import numpy.typing as npt

from app.engine._validation import index_array, real_array
from app.engine.exploration import _check_posterior, _visit_counts, plan_exploration
from app.engine.network import Network

__all__ = ["Assignment", "VehicleKind", "assign_vehicles"]

IndexArray = npt.NDArray[np.intp]
VehicleKind = Literal["wait", "explore", "continue", "serve"]
_KINDS: tuple[VehicleKind, ...] = ("wait", "explore", "continue", "serve")


@dataclass(frozen=True, eq=False)
class Assignment:
    """What every vehicle should do next.

    Parameters
    ----------
    slot : array_like of int, shape (V,)
        Node index of the waiting slot each vehicle holds, or -1.
    route : array_like of int, shape (V,)
        Row of ``network.routes`` each exploring vehicle should drive, or -1.
    kind : sequence of {"wait", "explore", "continue", "serve"}, length V
        ``"wait"``: drive to (or stay at) `slot` and wait there; ``"explore"``: drive `route`;
        ``"continue"``: keep driving the exploration route it has; ``"serve"``: carrying a
        customer, no orders.

    Raises
    ------
    ValueError
        If the fields differ in length, a kind is unknown, or a slot or route is inconsistent
        with the kind; the message names the field.

    Examples
    --------
    >>> a = Assignment(slot=[2, -1], route=[-1, 7], kind=("wait", "explore"))
    >>> a.slot.tolist(), a.kind[1]
    ([2, -1], 'explore')
    """

    slot: IndexArray
    route: IndexArray
    kind: tuple[VehicleKind, ...]

    def __post_init__(self) -> None:
        slot = np.array(self.slot, dtype=np.intp).reshape(-1)
        route = np.array(self.route, dtype=np.intp).reshape(-1)
        kind = tuple(self.kind)
        if not (slot.size == route.size == len(kind)):
            raise ValueError(
                f"slot, route and kind must have the same length, got "
                f"{slot.size}, {route.size} and {len(kind)}"
            )
        n = len(kind)
        known = np.fromiter((k in _KINDS for k in kind), dtype=np.bool_, count=n)
        waits = np.fromiter((k == "wait" for k in kind), dtype=np.bool_, count=n)
        explores = np.fromiter((k == "explore" for k in kind), dtype=np.bool_, count=n)
        wrong = ~known | ((slot >= 0) != waits) | ((route >= 0) != explores)
        if wrong.any():
            i = int(np.argmax(wrong))  # the first vehicle at fault, its first fault
            k = kind[i]
            if not known[i]:
                raise ValueError(f"kind[{i}] = {k!r} is not one of {_KINDS}")
            if (slot[i] >= 0) != waits[i]:
                raise ValueError(f"slot[{i}] = {slot[i]} does not fit kind {k!r}")
            raise ValueError(f"route[{i}] = {route[i]} does not fit kind {k!r}")
        slot.setflags(write=False)
        route.setflags(write=False)
        object.__setattr__(self, "slot", slot)
        object.__setattr__(self, "route", route)
        object.__setattr__(self, "kind", kind)


def _plan(plan: npt.ArrayLike, n_nodes: int) -> IndexArray:
    values = real_array(plan, "plan", shape=(n_nodes,), integral=True, nonnegative=True)
    return values.astype(np.intp)


def _flags(
    values: npt.ArrayLike, n_vehicles: int, name: str = "vehicle_free"
) -> npt.NDArray[np.bool_]:
    arr = np.asarray(values)
    if arr.shape != (n_vehicles,):
        raise ValueError(f"{name} must have shape ({n_vehicles},), got {arr.shape}")
    if arr.dtype == np.bool_:
        return arr.copy()
    if arr.size and not (np.issubdtype(arr.dtype, np.integer) and np.all((arr == 0) | (arr == 1))):
        raise ValueError(f"{name} must hold booleans")
    return arr.astype(np.bool_)


def _rank_within_groups(groups: IndexArray) -> IndexArray:
    """Position of each element within its run of equal values (``groups`` is sorted)."""
    first = np.searchsorted(groups, groups, side="left")
    rank: IndexArray = np.arange(groups.size, dtype=np.intp) - first
    return rank


def assign_vehicles(
    network: Network,
    plan: npt.ArrayLike,
    vehicle_node: npt.ArrayLike,
    vehicle_free: npt.ArrayLike,
    vehicle_slot: npt.ArrayLike,
    alpha: npt.ArrayLike,
    beta: npt.ArrayLike,
    *,
    busy_visits: npt.ArrayLike | None = None,
    needs_route: npt.ArrayLike | None = None,
) -> Assignment:
    """Assign waiting slots and exploration routes to the fleet.

    1. Vehicles that are not free serve their customer and lose any slot.
    2. A free vehicle holding a slot at a node the plan still wants keeps it.  If more
       vehicles hold a node than the plan wants there, those with the lowest travel time to it
       (then lowest vehicle index) keep it.
    3. Open slots are filled greedily: repeatedly, the free vehicle without a slot and the
       node with an open slot with the smallest vehicle-to-node travel time are paired (ties:
       lower vehicle index, then lower node index).
    4. Every free vehicle still without a slot gets an exploration route from its node, planned
       in vehicle-index order by :func:`~app.engine.exploration.plan_exploration` — except
       those `needs_route` marks False (explorers still driving a route): their kind is
       ``"continue"``, as the paper's greedy online approach gives a new route only when one
       is completed.

    Parameters
    ----------
    network : Network
        The network.
    plan : array_like of int, shape (N,)
        Vehicles wanted waiting at each node, ``>= 0``, summing to at most the fleet size.
    vehicle_node : array_like of int, shape (V,)
        Node each vehicle is at, or will reach next.
    vehicle_free : array_like of bool, shape (V,)
        True if the vehicle is not carrying a customer.
    vehicle_slot : array_like of int, shape (V,)
        Node whose waiting slot each vehicle holds, or -1.
    alpha, beta : array_like, shape (L,)
        Shape and rate (seconds) of each link's pedestrian-rate posterior, finite and ``> 0``.
    busy_visits : array_like, shape (L,), optional
        Link visits already committed by routes still being driven, ``>= 0``.
    needs_route : array_like of bool, shape (V,), optional
        False for a vehicle that keeps the route it is driving if it explores; all True by
        default.

    Returns
    -------
    Assignment

    Raises
    ------
    ValueError
        If an argument has the wrong length, a plan entry is negative or not whole, the plan
        asks for more vehicles than the fleet has, or a node index is out of range; the
        message names the argument.

    Examples
    --------
    >>> import numpy as np
    >>> from app.engine.network import grid_network
    >>> net = grid_network(1, 3, route_links=2)
    >>> ones = np.ones(net.n_links)
    >>> out = assign_vehicles(net, [0, 0, 1], [0, 1, 2], [True, True, False], [-1, -1, 2],
    ...                       ones, ones)
    >>> out.kind, out.slot.tolist()
    (('explore', 'wait', 'serve'), [-1, 2, -1])
    """
    n = network.n_nodes
    want = _plan(plan, n)
    node = index_array(vehicle_node, "vehicle_node", high=n)
    n_vehicles = node.size
    free = _flags(vehicle_free, n_vehicles)
    held = np.asarray(vehicle_slot)
    if held.shape != (n_vehicles,):
        raise ValueError(f"vehicle_slot must have shape ({n_vehicles},), got {held.shape}")
    held = index_array(held, "vehicle_slot", low=-1, high=n)
    if int(want.sum()) > n_vehicles:
        raise ValueError(
            f"plan asks for {int(want.sum())} waiting vehicles but the fleet has {n_vehicles}"
        )
    a, b = _check_posterior(network, alpha, beta)
    visits = _visit_counts(busy_visits, "busy_visits", network.n_links)
    time = network.travel_time

    slot = np.full(n_vehicles, -1, dtype=np.intp)
    holders = np.nonzero(free & (held >= 0))[0]
    holders = holders[want[held[holders]] > 0]
    if holders.size:
        order = np.lexsort((holders, time[node[holders], held[holders]], held[holders]))
        ordered = holders[order]
        at = held[ordered]
        kept = ordered[_rank_within_groups(at) < want[at]]
        slot[kept] = held[kept]

    open_count = want - np.bincount(slot[slot >= 0], minlength=n)
    waiting = np.nonzero(free & (slot < 0))[0]
    open_nodes = np.nonzero(open_count > 0)[0]
    if waiting.size and open_nodes.size:
        pair_vehicle = np.repeat(waiting, open_nodes.size)
        pair_node = np.tile(open_nodes, waiting.size)
        order = np.lexsort((pair_node, pair_vehicle, time[node[pair_vehicle], pair_node]))
        vehicles_left = waiting.size
        slots_left = int(open_count[open_nodes].sum())
        remaining = open_count.tolist()
        taken = slot.tolist()
        for v, s in zip(pair_vehicle[order].tolist(), pair_node[order].tolist(), strict=True):
            if taken[v] >= 0 or remaining[s] == 0:
                continue
            taken[v] = s
            remaining[s] -= 1
            vehicles_left -= 1
            slots_left -= 1
            if vehicles_left == 0 or slots_left == 0:
                break
        slot = np.array(taken, dtype=np.intp)

    route = np.full(n_vehicles, -1, dtype=np.intp)
    wants = (
        np.ones(n_vehicles, dtype=bool)
        if needs_route is None
        else _flags(needs_route, n_vehicles, "needs_route")
    )
    explorers = np.nonzero(free & (slot < 0) & wants)[0]
    if explorers.size:
        route[explorers] = plan_exploration(network, a, b, node[explorers], visits=visits)
    kind: tuple[VehicleKind, ...] = tuple(
        "serve" if not f else ("wait" if s >= 0 else ("explore" if w else "continue"))
        for f, s, w in zip(free.tolist(), slot.tolist(), wants.tolist(), strict=True)
    )
    return Assignment(slot=slot, route=route, kind=kind)
