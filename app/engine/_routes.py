"""Candidate exploration routes of a network: which walks they are, and how they are enumerated.

Vocabulary.  In the engine, "route" on its own means a *candidate route*; the other four
senses are always qualified:

candidate route
    A candidate exploration route: a non-backtracking walk of exactly ``T = route_links``
    links, one row of ``Network.routes`` (link indices, shape ``(R, T)``).  The exploration
    planner (:mod:`app.engine.exploration`) chooses among them.  A candidate route may revisit
    nodes and links.
route index
    The row of a candidate route in ``Network.routes``; it identifies the route.  An
    ``Assignment.route`` entry is a route index, or -1 for a vehicle that is not given one.
routes starting at a node
    The candidate routes whose first link leaves node ``n``: the contiguous rows
    ``route_offsets[n]:route_offsets[n + 1]`` of ``Network.routes``, at most
    ``max_routes_per_node`` of them.
a vehicle's order route
    The links of an order of kind ``"route"`` (:mod:`app.dispatching`): a copy of the
    candidate route the vehicle was given, kept by link, not by route index, while the vehicle
    drives it, across horizons.  The engine sees it only as ``needs_route=False`` and as the
    committed link visits of :func:`~app.engine.assignment.assign_vehicles`; where the vehicle
    is on it is :func:`~app.engine.route_done` and :func:`~app.engine.route_ahead`.
fastest route
    ``Network.route(origin, destination)``: the links of a minimum-travel-time path between two
    nodes, of any number of links (a trip to a waiting slot or with a customer).  It is not a
    candidate route and has no route index.

The rule that picks the candidate routes is documented on :class:`~app.engine.network.Network`
(Notes); :func:`candidate_routes` computes them without materialising the walks it drops.
"""

from __future__ import annotations

from typing import Final

import numpy as np
import numpy.typing as npt

__all__ = ["candidate_routes"]

IndexArray = npt.NDArray[np.intp]
CountArray = npt.NDArray[np.int64]

# Walk counts are kept exactly in int64; this bound leaves headroom for one more multiplication
# by a small factor and for the products formed when picking evenly spaced walks.
_MAX_WALKS: Final = 1 << 62


def _successors(
    out_ptr: IndexArray, out_idx: IndexArray, destination: IndexArray, reverse: IndexArray
) -> tuple[IndexArray, IndexArray]:
    """CSR (pointer, links) of the links a walk may take right after each link.

    These are the outgoing links of the link's destination in link-index order, minus the
    reverse link unless it is the only one.
    """
    n_links = destination.size
    out_deg = np.diff(out_ptr)
    count = out_deg[destination]
    prev = np.repeat(np.arange(n_links), count)
    first = np.cumsum(count) - count
    within = np.arange(prev.size) - np.repeat(first, count)
    candidate = out_idx[np.repeat(out_ptr[destination], count) + within]
    keep = (candidate != reverse[prev]) | (count[prev] == 1)
    succ_idx = candidate[keep]
    succ_ptr = np.concatenate([[0], np.cumsum(np.bincount(prev[keep], minlength=n_links))])
    return succ_ptr.astype(np.intp), succ_idx.astype(np.intp)


def _descend(
    ptr: IndexArray,
    idx: IndexArray,
    subtree: CountArray,
    parent: IndexArray,
    rank: CountArray,
) -> tuple[IndexArray, CountArray]:
    """One unranking step: for each (parent, rank), the child whose subtree holds the rank.

    Children of ``p`` are ``idx[ptr[p]:ptr[p+1]]`` with subtree sizes ``subtree[child]``
    (all ``>= 1``); returns each chosen child and the rank left within its subtree.
    """
    inclusive = np.cumsum(subtree[idx])
    exclusive = np.concatenate([[0], inclusive])
    target = exclusive[ptr[parent]] + rank
    pos = np.searchsorted(inclusive, target, side="right")
    return idx[pos], target - exclusive[pos]


def candidate_routes(
    out_ptr: IndexArray,
    out_idx: IndexArray,
    destination: IndexArray,
    reverse: IndexArray,
    route_links: int,
    max_routes_per_node: int,
) -> tuple[IndexArray, IndexArray]:
    """The candidate routes of a network and the offsets of the routes starting at each node.

    Walks are never materialised beyond the kept ones: the number of walks below every link is
    counted level by level, the kept positions in the depth-first order are chosen from the
    counts, and each kept walk is rebuilt from its position (lexicographic unranking), all as
    array operations.

    Parameters
    ----------
    out_ptr, out_idx : ndarray of intp, shapes (N + 1,) and (L,)
        CSR of the links leaving each node, in link-index order: the links out of node ``n``
        are ``out_idx[out_ptr[n]:out_ptr[n + 1]]``.  Every node has at least one.
    destination : ndarray of intp, shape (L,)
        Destination node of each link.
    reverse : ndarray of intp, shape (L,)
        The link going the opposite way of each link, or -1.
    route_links : int
        Links ``T`` of every candidate route, ``>= 1``.
    max_routes_per_node : int
        Most candidate routes kept per start node ``K``, ``>= 1``.

    Returns
    -------
    routes : ndarray of intp, shape (R, T)
        The candidate routes as link indices, by start node, each node's in depth-first order.
    offsets : ndarray of intp, shape (N + 1,)
        The routes starting at node ``n`` are ``routes[offsets[n]:offsets[n + 1]]``.

    Raises
    ------
    ValueError
        If `route_links` is so large that the walks per node cannot be counted in 64 bits.

    Examples
    --------
    Two nodes joined both ways (link 0 from node 0 to node 1, link 1 back):

    >>> import numpy as np
    >>> ptr, idx, to = np.array([0, 1, 2]), np.array([0, 1]), np.array([1, 0])
    >>> routes, offsets = candidate_routes(ptr, idx, to, np.array([1, 0]), 3, 256)
    >>> routes.tolist(), offsets.tolist()
    ([[0, 1, 0], [1, 0, 1]], [0, 1, 2])
    """
    n_nodes = out_ptr.size - 1
    succ_ptr, succ_idx = _successors(out_ptr, out_idx, destination, reverse)
    # below[j][l]: walks of j further links after taking link l.
    below = [np.ones(destination.size, dtype=np.int64)]
    widest = int(np.diff(succ_ptr).max())
    for _ in range(route_links - 1):
        if int(below[-1].max()) * widest > _MAX_WALKS:
            raise ValueError(
                f"route_links={route_links} gives too many walks per node to enumerate"
            )
        below.append(np.add.reduceat(below[-1][succ_idx], succ_ptr[:-1]))
    if int(below[-1].max()) * int(np.diff(out_ptr).max()) > _MAX_WALKS:
        raise ValueError(f"route_links={route_links} gives too many walks per node to enumerate")
    walks = np.add.reduceat(below[-1][out_idx], out_ptr[:-1])

    keep = np.minimum(walks, max_routes_per_node)
    offsets = np.concatenate([[0], np.cumsum(keep)]).astype(np.intp)
    node = np.repeat(np.arange(n_nodes), keep)
    j = np.arange(node.size, dtype=np.int64) - offsets[:-1][node]
    total = walks[node]
    # floor(j * total / K) without forming j * total.
    q, r = np.divmod(total, max_routes_per_node)
    rank = np.where(total > max_routes_per_node, j * q + (j * r) // max_routes_per_node, j)

    routes = np.empty((node.size, route_links), dtype=np.intp)
    link, rank = _descend(out_ptr, out_idx, below[-1], node, rank)
    routes[:, 0] = link
    for step in range(1, route_links):
        link, rank = _descend(succ_ptr, succ_idx, below[route_links - 1 - step], link, rank)
        routes[:, step] = link
    return routes, offsets
