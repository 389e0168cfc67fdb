"""Exploration planner: routes that most reduce the uncertainty of pedestrian link rates.

Each link's pedestrian arrival rate has a Gamma posterior with shape ``alpha`` and rate
``beta`` (``beta`` in seconds, the rate in 1/s), so its variance is ``alpha / beta**2``.
Driving a link for ``t`` seconds is expected to leave the variance at
``alpha / (beta (beta + t))``, and ``x`` traversals at ``alpha / (beta (beta + t x))``.  The
planner maximises the paper's objective (section Exploration to Reduce Uncertainty, eq.
objective), the total reduction

    sum_l alpha_l / beta_l**2 - alpha_l / (beta_l (beta_l + t_l x_l)),

with the paper's online approach: vehicles pick, one after another, the precomputed candidate
route from their node (see :class:`~app.engine.network.Network`) that adds the most reduction
given the visits of the vehicles before them.
"""

from __future__ import annotations

from collections.abc import Sequence
from typing import Final

import numpy as np
import numpy.typing as npt

from app.engine._validation import broadcast, index_array, real_array
from app.engine.network import Network

__all__ = ["plan_exploration", "route_gains", "variance_reduction"]

FloatArray = npt.NDArray[np.float64]

# Gains within this relative distance of the best one are ties (resolved by lowest route index),
# so that rounding in the order of summation cannot decide between equally good routes.
_TIE_RTOL: Final = 1e-12


def _visit_counts(values: npt.ArrayLike | None, name: str, n_links: int) -> FloatArray:
    if values is None:
        return np.zeros(n_links)
    return real_array(values, name, shape=(n_links,), coerce=True, nonnegative=True)


def _check_posterior(
    network: Network, alpha: npt.ArrayLike, beta: npt.ArrayLike
) -> tuple[FloatArray, FloatArray]:
    shape = (network.n_links,)
    return (
        real_array(alpha, "alpha", shape=shape, coerce=True, positive=True),
        real_array(beta, "beta", shape=shape, coerce=True, positive=True),
    )


def variance_reduction(
    alpha: npt.ArrayLike, beta: npt.ArrayLike, link_time: npt.ArrayLike, visits: npt.ArrayLike
) -> FloatArray:
    """Expected reduction of each link's rate variance after a number of traversals.

    ``alpha / beta**2 - alpha / (beta (beta + t x))``, evaluated as the equal, cancellation-free
    ``alpha t x / (beta**2 (beta + t x))``.

    Parameters
    ----------
    alpha, beta : array_like
        Shape and rate (seconds) of the rate posteriors, ``> 0``.
    link_time : array_like
        Seconds per traversal, ``>= 0``.
    visits : array_like
        Number of traversals ``x``, ``>= 0``.

    Returns
    -------
    ndarray of float64
        Broadcast shape of the arguments.

    Raises
    ------
    ValueError
        If an argument is not finite or is out of range, or the arguments do not broadcast;
        the message names the argument.

    Examples
    --------
    >>> variance_reduction(2.0, 1.0, 1.0, [0, 1, 3]).tolist()
    [0.0, 1.0, 1.5]
    """
    arrays = {
        "alpha": real_array(alpha, "alpha", ndim=None, coerce=True, positive=True),
        "beta": real_array(beta, "beta", ndim=None, coerce=True, positive=True),
        "link_time": real_array(link_time, "link_time", ndim=None, coerce=True, nonnegative=True),
        "visits": real_array(visits, "visits", ndim=None, coerce=True, nonnegative=True),
    }
    a, b, t, x = broadcast(arrays)
    tx = t * x
    out: FloatArray = a * tx / (b * b * (b + tx))
    return out


def route_gains(
    network: Network,
    alpha: npt.ArrayLike,
    beta: npt.ArrayLike,
    routes: npt.ArrayLike,
    *,
    visits: npt.ArrayLike | None = None,
) -> FloatArray:
    """Marginal variance reduction of driving each of some routes, given visits so far.

    A route that uses a link ``c`` times adds ``c`` visits to it.

    Parameters
    ----------
    network : Network
        The network.
    alpha, beta : array_like, shape (L,)
        Shape and rate (seconds) of each link's rate posterior, finite and ``> 0``.
    routes : array_like of int, shape (R, T)
        Routes as link indices, e.g. rows of ``network.routes``.
    visits : array_like, shape (L,), optional
        Visits already planned per link, ``>= 0``; zero by default.

    Returns
    -------
    ndarray of float64, shape (R,)
        Increase of the objective if each route is driven (on its own) on top of `visits`.

    Raises
    ------
    ValueError
        If an argument has the wrong shape or is out of range; the message names it.

    Examples
    --------
    >>> from app.engine.network import grid_network
    >>> net = grid_network(1, 2, route_links=2)
    >>> route_gains(net, [1.0, 1.0], [1.0, 1.0], net.routes).round(4).tolist()
    [1.8018, 1.8018]
    """
    a, b = _check_posterior(network, alpha, beta)
    x = _visit_counts(visits, "visits", network.n_links)
    r = index_array(routes, "routes", high=network.n_links, ndim=2)
    return _gains(a, b, network.link_time, x, r)


def _gains(
    alpha: FloatArray,
    beta: FloatArray,
    link_time: FloatArray,
    visits: FloatArray,
    routes: npt.NDArray[np.intp],
) -> FloatArray:
    # Sorted rows make routes over the same multiset of links sum identically.
    links = np.sort(routes, axis=1)
    mult = (links[:, :, None] == links[:, None, :]).sum(axis=2)
    a, b, t, x = alpha[links], beta[links], link_time[links], visits[links]
    # Each of the c occurrences of a link in a route carries 1/c of the gain
    # f(x + c) - f(x) = a t c / (b (b + t x) (b + t (x + c))).
    per_visit = a * t / (b * (b + t * x) * (b + t * (x + mult)))
    out: FloatArray = per_visit.sum(axis=1)
    return out


def plan_exploration(
    network: Network,
    alpha: npt.ArrayLike,
    beta: npt.ArrayLike,
    start_nodes: Sequence[int] | npt.NDArray[np.integer],
    *,
    visits: npt.ArrayLike | None = None,
) -> list[int]:
    """Choose an exploration route for each vehicle, one vehicle after another.

    Vehicle ``i`` takes, among the candidate routes starting at ``start_nodes[i]``, the one
    that most increases the objective given the visits of vehicles ``0..i-1`` and `visits`.
    Gains within a relative ``1e-12`` of the best are ties, resolved by lowest route index.

    Parameters
    ----------
    network : Network
        The network and its candidate routes.
    alpha, beta : array_like, shape (L,)
        Shape and rate (seconds) of each link's pedestrian-rate posterior, finite and ``> 0``.
    start_nodes : sequence of int
        Node index each vehicle starts its route from, in planning order.
    visits : array_like, shape (L,), optional
        Visits already committed per link (e.g. routes other vehicles are still driving),
        ``>= 0``; zero by default.

    Returns
    -------
    list of int
        Per vehicle, the row of ``network.routes`` it should drive.

    Raises
    ------
    ValueError
        If an argument has the wrong shape, is not finite or is out of range, or a start node
        is not a node index; the message names the argument.

    Examples
    --------
    >>> from app.engine.network import grid_network
    >>> net = grid_network(2, 2, route_links=2)
    >>> alpha = [1.0] * net.n_links
    >>> beta = [1.0, 5.0, 1.5, 5.0, 1.5, 5.0, 1.0, 5.0]
    >>> choice = plan_exploration(net, alpha, beta, [0, 0])
    >>> [[net.link_ids[i] for i in net.routes[r]] for r in choice]
    [['r0c0->r0c1', 'r0c1->r1c1'], ['r0c0->r1c0', 'r1c0->r1c1']]
    """
    a, b = _check_posterior(network, alpha, beta)
    x = _visit_counts(visits, "visits", network.n_links).copy()
    nodes = index_array(start_nodes, "start_nodes", high=network.n_nodes)
    routes, offsets = network.routes, network.route_offsets
    t = network.link_time
    chosen: list[int] = []
    for node in nodes.tolist():
        lo, hi = int(offsets[node]), int(offsets[node + 1])
        gains = _gains(a, b, t, x, routes[lo:hi])
        best = float(gains.max())
        pick = lo + int(np.argmax(gains >= best - _TIE_RTOL * abs(best)))
        np.add.at(x, routes[pick], 1.0)
        chosen.append(pick)
    return chosen
