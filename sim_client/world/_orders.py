"""The dispatcher's orders read as a vehicle drives them, on the fastest vehicle routes.

An order is an ``AssignmentPublic`` body.  Its ``kind`` says what to do from the order's
*anchor*, the node where the vehicle will next be free to act (the end of the link it is on,
or the node it is at):

* ``wait``: drive the fastest route to ``node`` and wait there;
* ``route``: drive the links of ``route`` in order, first driving to the start of any link
  that does not begin where the vehicle is; a route whose first link is the one being driven
  counts that link as driven;
* ``serve``, ``idle``: stay at the anchor.
"""

from __future__ import annotations

from typing import Any, Final, NamedTuple, cast, get_args

from app.engine import Network
from app.vocabulary import OrderKind

__all__ = ["ORDER_KINDS", "Itinerary", "Navigator"]

ORDER_KINDS: Final[frozenset[str]] = frozenset(get_args(OrderKind))
"""The order kinds a vehicle understands: the API's (:data:`app.vocabulary.OrderKind`)."""


class Itinerary(NamedTuple):
    """What a vehicle does with an order.

    Attributes
    ----------
    kind : app.vocabulary.OrderKind
        The order's kind.
    path : list of int
        Link indices to drive, in order (empty: stay).
    wait_node : int or None
        The node to wait at once `path` is driven; ``None`` for a route.
    """

    kind: OrderKind
    path: list[int]
    wait_node: int | None


class Navigator:
    """Fastest vehicle routes of a network, cached, and orders turned into itineraries.

    Parameters
    ----------
    network : app.engine.Network

    Examples
    --------
    >>> from app.engine import grid_network
    >>> net = grid_network(2, 2)
    >>> nav = Navigator(net)
    >>> plan = nav.itinerary({"kind": "wait", "node": "r1c1"}, anchor=0, on_link=None, vehicle="v")
    >>> [net.link_ids[i] for i in plan.path], net.node_ids[plan.wait_node]
    (['r0c0->r1c0', 'r1c0->r1c1'], 'r1c1')
    >>> plan = nav.itinerary({"kind": "route", "route": ["r1c0->r1c1"]}, anchor=0, on_link=None,
    ...                      vehicle="v")
    >>> [net.link_ids[i] for i in plan.path], plan.wait_node
    (['r0c0->r1c0', 'r1c0->r1c1'], None)
    """

    def __init__(self, network: Network) -> None:
        self.network = network
        self._origin: list[int] = network.link_origin.tolist()
        self._dest: list[int] = network.link_destination.tolist()
        self._routes: dict[tuple[int, int], tuple[int, ...]] = {}

    def route(self, origin: int, destination: int) -> tuple[int, ...]:
        """Links of the fastest vehicle route between two node indices (empty if equal)."""
        key = (origin, destination)
        route = self._routes.get(key)
        if route is None:
            route = tuple(int(x) for x in self.network.route(origin, destination))
            self._routes[key] = route
        return route

    def itinerary(
        self, order: dict[str, Any], *, anchor: int, on_link: int | None, vehicle: str
    ) -> Itinerary:
        """How a vehicle drives `order` (see the module notes).

        Parameters
        ----------
        order : dict
            An ``AssignmentPublic`` body.
        anchor : int
            The node index the order starts from.
        on_link : int or None
            The link the vehicle is driving, if any (it ends at `anchor`).
        vehicle : str
            The vehicle's id, for messages.

        Returns
        -------
        Itinerary

        Raises
        ------
        ValueError
            If the order's kind is unknown, a ``wait`` order has no node, or a node or link
            is not the network's; the message names the field.
        """
        kind = order.get("kind")
        if kind not in ORDER_KINDS:
            raise ValueError(f"assignment.kind: unknown kind {kind!r} for vehicle {vehicle!r}")
        net = self.network
        path: list[int] = []
        wait_node: int | None = anchor
        if kind == "wait":
            node = order.get("node")
            if node is None:
                raise ValueError(f"assignment.node: a wait order of {vehicle!r} has no node")
            wait_node = net.node_index(str(node))
            path.extend(self.route(anchor, wait_node))
        elif kind == "route":
            links = [net.link_index(str(x)) for x in order.get("route") or []]
            if on_link is not None and links and links[0] == on_link:
                links = links[1:]
            here = anchor
            for link in links:
                if self._origin[link] != here:
                    path.extend(self.route(here, self._origin[link]))
                path.append(link)
                here = self._dest[link]
            wait_node = None
        return Itinerary(cast(OrderKind, kind), path, wait_node)
