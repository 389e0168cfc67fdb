"""Where an explorer is on its order route, from what it reported (see :mod:`app.engine._routes`).

A vehicle reports the node it is at and the links it drove (their link counts), never a position
along its route.  The last link it drove into its current node tells the two apart when a route
passes its final node earlier, or ends where it starts; vehicles that report no link counts
fall back on the node alone.
"""

from __future__ import annotations

import numpy as np
import numpy.typing as npt

__all__ = ["route_ahead", "route_done"]


def route_done(
    route: tuple[int, ...],
    node: int | None,
    last_link: int | None,
    link_destination: npt.NDArray[np.intp],
) -> bool:
    """Whether a vehicle at `node`, having last driven `last_link`, has finished `route`.

    Parameters
    ----------
    route : tuple of int
        The route's link indices, in order.
    node : int or None
        The node the vehicle last reported.
    last_link : int or None
        The link it drove into `node`, if it reported one.
    link_destination : ndarray of int
        Each link's destination node.

    Returns
    -------
    bool
        True for an empty route; else, with `last_link`, whether it is the route's last link;
        without, whether `node` is the route's last node.

    Examples
    --------
    >>> import numpy as np
    >>> dest = np.array([1, 2, 0])           # a triangle 0 -> 1 -> 2 -> 0
    >>> route_done((0, 1, 2), 0, None, dest)  # back at the start: by the node alone, done
    True
    >>> route_done((0, 1, 2), 0, 2, dest), route_done((0, 1, 2), 1, 0, dest)
    (True, False)
    """
    if not route:
        return True
    if last_link is not None and node is not None and int(link_destination[last_link]) == node:
        return last_link == route[-1]
    return node is not None and int(link_destination[route[-1]]) == node


def route_ahead(
    route: tuple[int, ...],
    node: int,
    last_link: int | None,
    link_destination: npt.NDArray[np.intp],
) -> tuple[int, ...]:
    """The links of `route` still ahead of a vehicle at `node` that last drove `last_link`.

    Examples
    --------
    >>> import numpy as np
    >>> dest = np.array([1, 2, 0, 1])
    >>> route_ahead((0, 1, 2, 0), 1, 0, dest)    # last drove link 0 (its last occurrence)
    ()
    >>> route_ahead((0, 1, 2, 0), 2, None, dest)  # by the node: after the link into node 2
    (2, 0)
    """
    if last_link is not None and int(link_destination[last_link]) == node:
        for j in range(len(route) - 1, -1, -1):
            if route[j] == last_link:
                return route[j + 1 :]
    for j in range(len(route) - 1, -1, -1):
        if int(link_destination[route[j]]) == node:
            return route[j + 1 :]
    return route
