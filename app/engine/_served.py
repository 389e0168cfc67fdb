"""Served-hails planning: how many customers a waiting fleet can expect to serve.

The paper's planners score a plan by the squared error between customers and vehicles at each
node.  What an operator counts is hails served.  This module scores ``v`` vehicles waiting at
a node by the customers they are expected to serve over the horizon, less what the same
vehicles would serve exploring, under a stated model of the street:

* customers arrive at node ``n`` as a Poisson process of rate ``mu_n = f_n * lambda_n`` (the
  paper's customer fraction times pedestrian rate), unknown and distributed as the posterior;
* a waiting vehicle serves the first customer to arrive and leaves with them; its slot is
  refilled by a free vehicle after ``refill_s`` on average (the paper: "any unassigned
  vehicles in the system will be assigned to take its place");
* a customer who finds every slot at the node empty is lost (conservative: the paper's
  customers wait ``t_wait`` and a refill arriving within it would still serve them).

With ``v`` slots this is an Erlang loss system: a slot is a server whose "service" is the
refill, so the share of customers lost is Erlang's B formula ``B(v, mu * refill_s)``, which
holds for any refill-time distribution with that mean.  Given ``mu``, ``v`` slots serve
``mu * T * (1 - B(v, mu * refill_s))`` customers in a horizon of ``T`` seconds in steady
state.  The expectation over the posterior of ``mu`` is taken on a grid of its size-biased
law (:func:`posterior_grid`, :class:`RateGrid`), which keeps ``E[mu]`` exact.

An exploring vehicle is not idle: it passes a node every ``pass_s`` seconds and serves a
customer there who arrived in the last ``t_wait`` seconds.  Its expected catch per horizon,
:func:`explorer_value`, is the price of every vehicle kept waiting.  The model leaves out what
either kind of vehicle learns (waiting watches one node closely, exploring many links
briefly); the pooled prior (:func:`~app.engine.pooled_prior`) is what keeps unwatched places
from looking empty.  What a vehicle watching a node sees of that node's pedestrian rate (an
empty window included) reaches the posterior only when the caller gives
:func:`~app.engine.forecast` its node evidence (:func:`~app.engine.watched_node_rates`);
without it a vehicle waiting where nobody arrives changes no belief, and the plan that sent
it there repeats every horizon.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
import numpy.typing as npt
from scipy import special

from app.engine._validation import integer, real_array, real_number
from app.engine.network import Network

__all__ = [
    "HailModel",
    "RateGrid",
    "explorer_value",
    "hail_model",
    "posterior_grid",
    "served_cost",
]

FloatArray = npt.NDArray[np.float64]

# A node's mean Erlang B below this has converged: served is within 1e-9 of its limit.
_B_DONE = 1e-9
_MIN_PASS_S = 1e-3
# Half-width of the tanh-sinh rule in t: its outermost levels are about 1e-12 from 0 and 1
# (closer, scipy's betaincinv returns NaN for small shapes).
_T_MAX = 2.85


@dataclass(frozen=True)
class HailModel:
    """The street as the served-hails planner models it (seconds).

    Parameters
    ----------
    wait_s : float
        ``t_wait``: how long a customer waits at their node for a vehicle (the paper: 30 s),
        ``>= 0``.
    refill_s : float
        Mean time for a free vehicle to reach a vacated slot, ``>= 0``.
    pass_s : float
        Mean time between two node arrivals of an exploring vehicle, ``> 0``.

    Raises
    ------
    ValueError
        If a field is out of range; the message names it.

    Examples
    --------
    >>> HailModel(wait_s=30.0, refill_s=72.0, pass_s=25.0).refill_s
    72.0
    """

    wait_s: float
    refill_s: float
    pass_s: float

    def __post_init__(self) -> None:
        for name, strict in (("wait_s", False), ("refill_s", False), ("pass_s", True)):
            value = real_number(getattr(self, name), name)
            if not math.isfinite(value) or value < 0 or (strict and value == 0):
                raise ValueError(f"{name} must be finite and {'> 0' if strict else '>= 0'}")
            object.__setattr__(self, name, value)


def hail_model(network: Network, *, wait_s: float = 30.0) -> HailModel:
    """The :class:`HailModel` of a network, by stated rules from its geometry.

    * ``refill_s``: the mean fastest vehicle trip between two distinct nodes that are
      connected (a refill comes from wherever the free vehicle happens to be); 0 for a
      network without such a pair.
    * ``pass_s``: the mean vehicle travel time of a link (an explorer reaches a node at the
      end of every link), at least 1 ms (a network may have links of length zero); 1 s for a
      network without links, where nobody explores.

    Parameters
    ----------
    network : Network
        The network.
    wait_s : float, default 30.0
        The customers' ``t_wait`` (the paper's 30 s).

    Returns
    -------
    HailModel

    Raises
    ------
    ValueError
        If `wait_s` is negative or not finite.

    Examples
    --------
    >>> from app.engine.network import grid_network
    >>> m = hail_model(grid_network(1, 3))
    >>> round(m.refill_s, 3), round(m.pass_s, 3)
    (12.121, 9.091)
    """
    times = network.travel_time
    pairs = times[~np.eye(times.shape[0], dtype=bool) & np.isfinite(times)]
    refill = float(pairs.mean()) if pairs.size else 0.0
    links = network.link_time
    return HailModel(
        wait_s=wait_s,
        refill_s=refill,
        pass_s=max(float(links.mean()), _MIN_PASS_S) if links.size else 1.0,
    )


@dataclass(frozen=True, eq=False)
class RateGrid:
    """Customer rates of every node, as the served-hails planner integrates over them.

    Every expectation the planner needs has the form ``E[mu g(mu)]`` with ``g`` bounded (the
    share of customers served, or a hit probability per unit rate).  It equals
    ``E[mu] * E*[g(mu)]``, with ``E*`` under the size-biased law of ``mu`` (density
    proportional to ``mu`` times the posterior's).  For ``mu = f * lambda`` with independent
    ``lambda ~ Gamma(alpha, beta)`` and ``f ~ Beta(a, b)`` the size-biased law is the product
    of ``Gamma(alpha + 1, beta)`` and ``Beta(a + 1, b)``: no longer concentrated at zero when
    ``alpha`` or ``a`` is small, as weak priors make them.

    Attributes
    ----------
    mean : ndarray, shape (N,)
        ``E[mu]`` per node, customers per second.
    biased : ndarray, shape (N, G)
        Points of the size-biased law of each node's ``mu``.
    weights : ndarray, shape (G,)
        Their quadrature weights, the same for every node, summing to 1.
    """

    mean: FloatArray
    biased: FloatArray
    weights: FloatArray

    @classmethod
    def known(cls, mu: npt.ArrayLike) -> RateGrid:
        """Known rates: every law is a point mass, size-biased or not.

        Parameters
        ----------
        mu : array_like, shape (N,)
            Customer rates per second, finite and ``>= 0``.

        Returns
        -------
        RateGrid

        Raises
        ------
        ValueError
            If `mu` is not a 1-D array of finite non-negative rates.
        """
        rates = real_array(mu, "mu", nonnegative=True)
        return cls(mean=rates, biased=rates[:, None].copy(), weights=np.ones(1))

    def expect(self, values: npt.ArrayLike) -> FloatArray:
        """``E*[g]`` per node from ``g`` at the points, shape (N, G) -> (N,)."""
        out: FloatArray = np.asarray(values, dtype=np.float64) @ self.weights
        return out


def _tanh_sinh(points: int) -> tuple[FloatArray, FloatArray, FloatArray]:
    """Probability levels ``u``, their complements ``1 - u`` and weights of a tanh-sinh rule on
    (0, 1) with `points` nodes: dense at both ends, where quantile functions are singular."""
    if points == 1:
        return np.array([0.5]), np.array([0.5]), np.ones(1)
    t = np.linspace(-_T_MAX, _T_MAX, points)
    s = 0.5 * np.pi * np.sinh(t)
    lower = 1.0 / (1.0 + np.exp(-2.0 * s))
    upper = 1.0 / (1.0 + np.exp(2.0 * s))
    w = np.cosh(t) / np.cosh(s) ** 2
    return lower, upper, w / w.sum()


def posterior_grid(
    alpha: npt.ArrayLike,
    beta: npt.ArrayLike,
    a: npt.ArrayLike,
    b: npt.ArrayLike,
    *,
    points: int = 16,
) -> RateGrid:
    """The posterior of ``mu = f * lambda`` on a quadrature grid of its size-biased law.

    The size-biased factors ``Gamma(alpha + 1, beta)`` and ``Beta(a + 1, b)`` are each
    integrated by a tanh-sinh rule on their probability scale: `points` quantiles at levels
    that crowd double-exponentially towards 0 and 1 (upper levels taken through the
    complementary inverses, so that they keep their precision), where the integrands of
    saturated nodes change fastest.  The grid is their product, ``points**2`` points per node
    (see :class:`RateGrid` for why size-biased).  ``E[mu]`` is exact.

    Parameters
    ----------
    alpha, beta : array_like, shape (N,)
        Gamma shape and rate (per second) of each node's pedestrian rate, ``> 0``.
    a, b : array_like, shape (N,)
        Beta parameters of each node's customer fraction, ``> 0``.
    points : int, default 16
        Quantiles per factor, ``>= 1``.

    Returns
    -------
    RateGrid

    Raises
    ------
    ValueError
        If a parameter is not finite and positive, the shapes differ, or `points` is not a
        positive integer.

    Examples
    --------
    >>> g = posterior_grid([2.0], [60.0], [1.0], [3.0], points=8)
    >>> g.biased.shape, float(g.mean[0] * 60), round(float(g.weights.sum()), 12)
    ((1, 64), 0.5, 1.0)
    """
    q = integer(points, "points", low=1)
    al = real_array(alpha, "alpha", positive=True)
    be = real_array(beta, "beta", shape=al.shape, positive=True)
    aa = real_array(a, "a", shape=al.shape, positive=True)
    bb = real_array(b, "b", shape=al.shape, positive=True)
    lower, upper, w = _tanh_sinh(q)
    # Levels up to 1/2 through the inverses, the others through the complementary inverses.
    k = int(np.count_nonzero(lower <= 0.5))
    shape_l, shape_f, second = al[:, None] + 1.0, aa[:, None] + 1.0, bb[:, None]
    lam = (
        np.concatenate(
            [special.gammaincinv(shape_l, lower[:k]), special.gammainccinv(shape_l, upper[k:])],
            axis=1,
        )
        / be[:, None]
    )
    frac = np.concatenate(
        [
            special.betaincinv(shape_f, second, lower[:k]),
            special.betainccinv(shape_f, second, upper[k:]),
        ],
        axis=1,
    )
    n = al.shape[0]
    biased: FloatArray = (frac[:, :, None] * lam[:, None, :]).reshape(n, q * q)
    weights: FloatArray = (w[:, None] * w[None, :]).reshape(q * q)
    return RateGrid(mean=aa / (aa + bb) * al / be, biased=biased, weights=weights)


def _check_grid(grid: object) -> RateGrid:
    if not isinstance(grid, RateGrid):
        raise ValueError(f"grid must be a RateGrid, got {type(grid).__name__}")
    return grid


def _check_horizon(horizon: float) -> None:
    if not (isinstance(horizon, (int, float)) and math.isfinite(horizon) and horizon > 0):
        raise ValueError(f"horizon must be a positive finite number of seconds, got {horizon!r}")


def explorer_value(grid: RateGrid, *, horizon: float, model: HailModel) -> float:
    """Customers one exploring vehicle is expected to serve in a horizon.

    The explorer reaches a node every ``pass_s`` seconds, a node drawn uniformly, and serves a
    customer there who arrived in the last ``wait_s`` seconds: it finds one at rate
    ``h = mean_n E[1 - exp(-mu_n wait_s)] / pass_s``.  Each customer takes it away for a trip
    (``refill_s``, the mean trip between two nodes) before it explores again, so it serves
    ``horizon * h / (1 + h refill_s)`` (an alternating renewal process).

    Parameters
    ----------
    grid : RateGrid
        Every node's customer rate (:func:`posterior_grid`, or :meth:`RateGrid.known`).
    horizon : float
        Horizon in seconds, ``> 0``.
    model : HailModel
        The street.

    Returns
    -------
    float

    Raises
    ------
    ValueError
        If `grid` is not a ``RateGrid`` or `horizon` is not positive.

    Examples
    --------
    >>> m = HailModel(wait_s=30.0, refill_s=60.0, pass_s=30.0)
    >>> round(explorer_value(RateGrid.known([0.0, 1.0]), horizon=300.0, model=m), 6)
    2.5
    """
    g = _check_grid(grid)
    _check_horizon(horizon)
    if g.mean.size == 0:
        return 0.0
    t = model.wait_s
    x = g.biased * t
    # E[1 - exp(-mu t)] = E[mu] E*[(1 - exp(-mu t)) / mu], the ratio t at mu = 0.
    with np.errstate(divide="ignore", invalid="ignore"):
        per_rate = np.where(x > 0.0, -np.expm1(-x) / np.where(x > 0.0, g.biased, 1.0), t)
    hit = float(np.mean(g.mean * g.expect(per_rate))) / model.pass_s
    return horizon * hit / (1.0 + hit * model.refill_s)


def served_cost(
    grid: RateGrid,
    n_vehicles: int,
    *,
    horizon: float,
    model: HailModel,
) -> FloatArray:
    """Cost matrix of the served-hails planner: explorer value forgone less customers served.

    ``cost[n, v] = v * x - S_n(v)`` with ``S_n(v) = E[mu_n T (1 - B(v, mu_n refill_s))]``
    the customers ``v`` slots at node ``n`` serve in the horizon (Erlang B ``B``, see the
    module notes) and ``x`` = :func:`explorer_value`.  :func:`~app.engine.planning.allocate`
    on it maximises expected customers served by the whole fleet, waiting or exploring.

    Parameters
    ----------
    grid : RateGrid
        Every node's customer rate (:func:`posterior_grid`, or :meth:`RateGrid.known`).
    n_vehicles : int
        Fleet size ``>= 0``; columns ``v = 0..n_vehicles``.
    horizon : float
        Horizon ``T`` in seconds, ``> 0``.
    model : HailModel
        The street.

    Returns
    -------
    ndarray, shape (N, n_vehicles + 1)

    Raises
    ------
    ValueError
        If `grid` is not a ``RateGrid``, `horizon` is not positive, or `n_vehicles` is not a
        non-negative integer.

    Notes
    -----
    ``S_n(v) = E[mu_n] T E*[1 - B(v, mu_n refill_s)]`` under the size-biased law
    (:class:`RateGrid`).  ``B`` follows the recursion ``B(0) = 1``,
    ``B(v) = r B(v-1) / (v + r B(v-1))`` with ``r = mu refill_s``, stable for every
    ``r >= 0``.  ``S_n`` is concave in ``v`` (Erlang B is convex in the number of servers),
    so every row of the cost is convex, and the recursion stops early at a node, its later
    columns continuing with slope ``x`` (served held at its last value) instead of the true
    one:

    * once a vehicle adds less than ``x`` there (``S_n(v) - S_n(v-1) < x``): every later one
      adds less still, so the true row rises from ``v`` on and no optimal plan puts more
      vehicles there; the held row rises faster, and is an upper bound of the true one, so
      :func:`~app.engine.planning.allocate` finds the same optimum and the same objective;
    * or once ``E*[B] < 1e-9``: ``S_n`` is then within ``1e-9 E[mu_n] T`` of its limit.

    Without it a city of 2,000 busy nodes costs 200 steps of its whole grid.

    Examples
    --------
    >>> m = HailModel(wait_s=30.0, refill_s=60.0, pass_s=30.0)
    >>> served_cost(RateGrid.known([1 / 60]), 2, horizon=300.0, model=m).round(3).tolist()
    [[0.0, -0.298, 0.404]]

    One vehicle waiting serves 2.5 of the 5 customers, more than an explorer's ``x = 2.2``;
    a second one adds 1.5, less than ``x``.
    """
    g = _check_grid(grid)
    budget = integer(n_vehicles, "n_vehicles")
    _check_horizon(horizon)
    x = explorer_value(g, horizon=horizon, model=model)
    total = g.mean * horizon
    served = np.empty((total.shape[0], budget + 1))
    served[:, 0] = 0.0
    served[:, 1:] = total[:, None]
    load = g.biased * model.refill_s
    active = np.flatnonzero(np.any(load > 0.0, axis=1))
    erlang = np.ones((active.size, load.shape[1]))
    sub_load = load[active]
    for v in range(1, budget + 1):
        if active.size == 0:
            break
        erlang = sub_load * erlang / (v + sub_load * erlang)
        lost = erlang @ g.weights
        served[active, v] = total[active] * (1.0 - lost)
        done = (lost < _B_DONE) | (served[active, v] - served[active, v - 1] < x)
        if np.any(done):
            # Saturated nodes hold this column's value from here on: see Notes.
            stop = active[done]
            served[stop, v + 1 :] = served[stop, v, None]
            keep = ~done
            active, erlang, sub_load = active[keep], erlang[keep], sub_load[keep]
    cost: FloatArray = x * np.arange(budget + 1, dtype=np.float64)[None, :] - served
    return cost
