"""One planning step of the paper's online approach, end to end.

At the start of each planning horizon: node posteriors from the link and fraction beliefs
(Welch-Satterthwaite), the predictive distribution of customer arrivals over the horizon, the
chosen ride-hailing planner's vehicles-per-node plan, and the vehicle assignment (waiting slots
filled greedily by travel time, exploration routes for the rest).  Within a horizon the plan is
kept and only :func:`~app.engine.assignment.assign_vehicles` is called again as vehicles leave
to serve customers.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Literal, get_args

import numpy as np
import numpy.typing as npt

from app.engine._arrivals import arrival_cdf
from app.engine._pooling import pooled_prior
from app.engine._served import HailModel, RateGrid, hail_model, posterior_grid, served_cost
from app.engine._validation import integer, real_array
from app.engine.assignment import Assignment, assign_vehicles
from app.engine.network import Network
from app.engine.planning import allocate, chance_cost_matrix, expected_value_cost, sensing_plan
from app.engine.posterior import Beliefs, Prior, watched_node_rates

__all__ = [
    "PAPER_PLANNERS",
    "PLANNERS",
    "POOLED_PLANNERS",
    "Forecast",
    "Plan",
    "Planner",
    "StepResult",
    "forecast",
    "plan_allocation",
    "plan_step",
    "planning_prior",
]

FloatArray = npt.NDArray[np.float64]
IntArray = npt.NDArray[np.int64]
Planner = Literal[
    "chance_constrained",
    "expected_value",
    "sensing",
    "oracle",
    "served",
    "pooled_expected_value",
    "pooled_served",
    "thompson",
]
PLANNERS: tuple[Planner, ...] = get_args(Planner)
PAPER_PLANNERS: frozenset[Planner] = frozenset(
    {"chance_constrained", "expected_value", "sensing", "oracle"}
)
"""The paper's planners, on the paper's posteriors; the others are beyond the paper."""
POOLED_PLANNERS: frozenset[Planner] = frozenset(
    {"pooled_expected_value", "pooled_served", "thompson"}
)
"""Planners that plan on :func:`~app.engine.pooled_prior` beliefs (see :func:`planning_prior`)."""
_SERVED_PLANNERS: frozenset[Planner] = frozenset({"served", "pooled_served", "thompson"})

# The forecast's count range grows (doubling) until every node's CDF reaches this mass.
_CDF_MASS = 1.0 - 1e-9
_MAX_COUNT_CAP = 1 << 14


@dataclass(frozen=True, eq=False)
class Forecast:
    """Predicted customer arrivals at every node over one horizon.

    Attributes
    ----------
    alpha, beta : ndarray, shape (N,)
        Node pedestrian-rate Gamma posterior (shape, rate in seconds), the Welch-Satterthwaite
        moment match of the node's outgoing links.
    a, b : ndarray, shape (N,)
        Node customer-fraction Beta posterior.
    horizon : float
        Horizon length in seconds.
    mean : ndarray, shape (N,)
        Expected customers over the horizon, ``a/(a+b) * alpha/beta * horizon``.
    cdf : ndarray, shape (N, K+1)
        ``P(c_n <= k)`` for ``k = 0..K``; ``K`` is large enough that every row reaches the
        forecast's `mass` (default ``1 - 1e-9``; or ``K = 2**14``); no columns when made with
        ``with_cdf=False``.
    """

    alpha: FloatArray
    beta: FloatArray
    a: FloatArray
    b: FloatArray
    horizon: float
    mean: FloatArray
    cdf: FloatArray


@dataclass(frozen=True, eq=False)
class Plan:
    """Vehicles per node for one horizon and the cost matrix it minimised.

    Attributes
    ----------
    planner : str
        ``"chance_constrained"``, ``"expected_value"``, ``"sensing"`` or ``"oracle"``.
    eta : float or None
        Risk threshold of the chance-constrained planner.
    vehicles : ndarray of int, shape (N,)
        Vehicles to keep waiting at each node.
    cost : ndarray, shape (N, V+1)
        ``cost[n, v]``: the planner's cost of ``v`` vehicles at node ``n`` (zeros for sensing).
    objective : float
        ``sum_n cost[n, vehicles[n]]``.
    """

    planner: Planner
    eta: float | None
    vehicles: IntArray
    cost: FloatArray
    objective: float


@dataclass(frozen=True, eq=False)
class StepResult:
    """Everything one planning step decided: forecast, plan and per-vehicle assignment."""

    forecast: Forecast
    plan: Plan
    assignment: Assignment


def forecast(
    network: Network,
    beliefs: Beliefs,
    *,
    horizon: float,
    min_count: int = 0,
    with_cdf: bool = True,
    mass: float = _CDF_MASS,
    node_arrivals: npt.ArrayLike | None = None,
    node_window_s: npt.ArrayLike | None = None,
) -> Forecast:
    """Predict customer arrivals at every node over a horizon.

    Parameters
    ----------
    network : Network
        The network the beliefs belong to.
    beliefs : Beliefs
        Link-rate and customer-fraction posteriors.
    horizon : float
        Horizon length in seconds, ``> 0``.
    min_count : int, default 0
        Smallest ``K`` of the returned CDF (the chance-constrained cost matrix needs at least
        the fleet size).
    with_cdf : bool, default True
        Compute the CDF.  Without it ``cdf`` has no columns: enough for the planners that use
        only the mean (expected value, sensing, oracle), and much cheaper for weak posteriors,
        whose heavy tails need long count ranges.
    mass : float, default ``1 - 1e-9``
        The count range grows until every row's CDF reaches `mass`, in (0, 1).  The
        chance-constrained costs of ``v <= V`` vehicles at risk threshold ``eta`` are exact
        with ``mass=eta`` and ``min_count >= 2 V``: the interval ``[0, max(2v, q_eta)]``
        always satisfies the constraint, so the minimal one never reaches past the range.
    node_arrivals, node_window_s : array_like, shape (N,), optional
        Customers plus non-customers seen at each node and the total length of the node
        windows they were seen in (seconds), given together.  Each node's pedestrian rate is
        then its links' Welch-Satterthwaite belief updated with them
        (:func:`~app.engine.watched_node_rates`: what a vehicle watching a node learns about
        its rate, an empty window included).  Without them: the links' belief alone, the
        paper's.

    Returns
    -------
    Forecast

    Raises
    ------
    ValueError
        If `horizon` is not positive and finite, `min_count` is negative, the beliefs do not
        match the network's link and node counts, or only one of `node_arrivals` and
        `node_window_s` is given.

    Examples
    --------
    >>> from app.engine.network import grid_network
    >>> from app.engine.posterior import Beliefs
    >>> net = grid_network(2, 2)
    >>> f = forecast(net, Beliefs.initial(net.n_links, net.n_nodes), horizon=300.0)
    >>> f.cdf.shape[0], bool(np.all(f.cdf[:, -1] >= 1 - 1e-9))
    (4, True)
    """
    if not (isinstance(horizon, (int, float)) and math.isfinite(horizon) and horizon > 0):
        raise ValueError(f"horizon must be a positive finite number of seconds, got {horizon!r}")
    integer(min_count, "min_count", allow_numpy=False)
    if not (isinstance(mass, float) and 0.0 < mass < 1.0):
        raise ValueError(f"mass must be a float in (0, 1), got {mass!r}")
    if beliefs.n_links != network.n_links or beliefs.n_nodes != network.n_nodes:
        raise ValueError(
            f"beliefs has {beliefs.n_links} links and {beliefs.n_nodes} nodes, the network "
            f"{network.n_links} and {network.n_nodes}"
        )
    if (node_arrivals is None) != (node_window_s is None):
        raise ValueError("node_arrivals and node_window_s must be given together")
    alpha, beta = beliefs.node_rates(network.link_origin)
    if node_arrivals is not None and node_window_s is not None:
        alpha, beta = watched_node_rates(alpha, beta, node_arrivals, node_window_s)
    a, b = np.asarray(beliefs.node_a), np.asarray(beliefs.node_b)
    mean = a / (a + b) * alpha / beta * horizon
    if not with_cdf:
        return Forecast(
            alpha=alpha,
            beta=beta,
            a=a,
            b=b,
            horizon=float(horizon),
            mean=mean,
            cdf=np.empty((mean.shape[0], 0)),
        )
    # Start from a count range that covers the mean by a wide margin; double where short.
    k = min(
        _MAX_COUNT_CAP,
        max(min_count, 8, int(np.ceil(np.max(mean) * 2 + 10 * np.sqrt(np.max(mean))))),
    )
    cdf = arrival_cdf(alpha, beta, a, b, horizon, k)
    while k < _MAX_COUNT_CAP and np.any(cdf[:, -1] < mass):
        k = min(2 * k, _MAX_COUNT_CAP)
        short = cdf[:, -1] < mass
        wider = np.empty((cdf.shape[0], k + 1))
        wider[~short] = np.concatenate(
            [cdf[~short], np.repeat(cdf[~short, -1:], k + 1 - cdf.shape[1], axis=1)], axis=1
        )
        wider[short] = arrival_cdf(alpha[short], beta[short], a[short], b[short], horizon, k)
        cdf = wider
    return Forecast(alpha=alpha, beta=beta, a=a, b=b, horizon=float(horizon), mean=mean, cdf=cdf)


def planning_prior(
    planner: Planner,
    prior: Prior,
    *,
    pedestrians: npt.ArrayLike,
    window_s: npt.ArrayLike,
    customers: npt.ArrayLike,
    non_customers: npt.ArrayLike,
) -> Prior:
    """The prior a planner plans with: `prior`, or for :data:`POOLED_PLANNERS` its pooled form.

    Parameters
    ----------
    planner : str
        One of :data:`PLANNERS`.
    prior : Prior
        The configured prior.
    pedestrians, window_s, customers, non_customers : array_like
        Every link's and node's statistics, as :func:`~app.engine.pooled_prior` takes them.

    Returns
    -------
    Prior

    Raises
    ------
    ValueError
        If `planner` is unknown, or as :func:`~app.engine.pooled_prior` raises.

    Examples
    --------
    >>> p = Prior(0.01, 60.0, 1.0, 1.0)
    >>> stats = dict(pedestrians=[6], window_s=[60.0], customers=[0], non_customers=[0])
    >>> planning_prior("expected_value", p, **stats) == p
    True
    >>> round(planning_prior("pooled_served", p, **stats).link_alpha, 3)
    3.005
    """
    if planner not in PLANNERS:
        raise ValueError(f"planner must be one of {PLANNERS}, got {planner!r}")
    stats = {
        "pedestrians": pedestrians,
        "window_s": window_s,
        "customers": customers,
        "non_customers": non_customers,
    }
    pooled = pooled_prior(prior, **stats)
    return pooled if planner in POOLED_PLANNERS else prior


def plan_allocation(
    fc: Forecast,
    *,
    planner: Planner,
    n_vehicles: int,
    eta: float = 0.9,
    true_counts: npt.ArrayLike | None = None,
    hail: HailModel | None = None,
    rng: np.random.Generator | None = None,
    points: int = 16,
) -> Plan:
    """Decide how many vehicles wait at each node for one horizon.

    Parameters
    ----------
    fc : Forecast
        The horizon's forecast.  The pooled planners (:data:`POOLED_PLANNERS`) expect it made
        from beliefs under :func:`planning_prior`; the planner itself cannot tell.
    planner : str
        One of :data:`PLANNERS`.  The paper's:

        * ``"chance_constrained"``: eq. cc4_objective with the node costs of eq.
          cc3_objective at risk threshold `eta`;
        * ``"expected_value"``: eq. ev_objective_revised;
        * ``"sensing"``: no vehicle waits;
        * ``"oracle"``: expected value with `true_counts` in place of the mean.

        Beyond the paper:

        * ``"served"``: maximise the customers the fleet is expected to serve, waiting or
          exploring (:func:`~app.engine.served_cost` on the posterior grid of
          :func:`~app.engine.posterior_grid` with `points` quantiles per factor);
        * ``"pooled_expected_value"``: expected value, on pooled beliefs;
        * ``"pooled_served"``: served, on pooled beliefs;
        * ``"thompson"``: served on one draw of every node's rate and fraction from its
          (pooled) posterior, as if the draw were the truth: exploration by posterior
          sampling.
    n_vehicles : int
        Vehicles available to wait, ``>= 0``.
    eta : float, default 0.9
        Risk threshold of the chance-constrained planner, in (0, 1).
    true_counts : array_like of int, shape (N,), optional
        The horizon's actual customer arrivals; required by, and only used by, the oracle.
    hail : HailModel, optional
        The street model of the served planners (required by them;
        :func:`~app.engine.hail_model`).
    rng : numpy.random.Generator, optional
        The draws of the Thompson planner (required by it, unused by the others).
    points : int, default 16
        Quantiles per factor of the served planners' posterior grid.

    Returns
    -------
    Plan

    Raises
    ------
    ValueError
        If `planner` is unknown, `n_vehicles` is negative, `eta` is outside (0, 1), or a
        planner's required argument (`true_counts`, `hail`, `rng`) is missing or malformed.

    Examples
    --------
    >>> from app.engine.network import grid_network
    >>> from app.engine.posterior import Beliefs
    >>> net = grid_network(2, 2)
    >>> f = forecast(net, Beliefs.initial(net.n_links, net.n_nodes), horizon=300.0)
    >>> plan_allocation(f, planner="sensing", n_vehicles=3).vehicles.tolist()
    [0, 0, 0, 0]
    >>> from app.engine import hail_model
    >>> p = plan_allocation(f, planner="served", n_vehicles=3, hail=hail_model(net))
    >>> int(p.vehicles.sum()) <= 3
    True
    """
    if planner not in PLANNERS:
        raise ValueError(f"planner must be one of {PLANNERS}, got {planner!r}")
    integer(n_vehicles, "n_vehicles", allow_numpy=False)
    n_nodes = fc.mean.shape[0]
    if planner == "sensing":
        vehicles = np.asarray(sensing_plan(n_nodes), dtype=np.int64)
        cost = np.zeros((n_nodes, n_vehicles + 1))
        return Plan(planner, None, vehicles, cost, 0.0)
    if planner in _SERVED_PLANNERS:
        if not isinstance(hail, HailModel):
            raise ValueError(f"the {planner} planner needs hail, a HailModel")
        if planner == "thompson":
            if not isinstance(rng, np.random.Generator):
                raise ValueError("the thompson planner needs rng, a numpy.random.Generator")
            grid = RateGrid.known(rng.beta(fc.a, fc.b) * rng.gamma(fc.alpha, 1.0 / fc.beta))
        else:
            grid = posterior_grid(fc.alpha, fc.beta, fc.a, fc.b, points=points)
        cost = served_cost(grid, n_vehicles, horizon=fc.horizon, model=hail)
    elif planner == "chance_constrained":
        if not (0.0 < eta < 1.0):
            raise ValueError(f"eta must be in (0, 1), got {eta!r}")
        if fc.cdf.shape[1] == 0:
            raise ValueError("the chance-constrained planner needs a forecast with_cdf=True")
        cdf = fc.cdf
        if cdf.shape[1] < n_vehicles + 1:
            cdf = np.concatenate(
                [cdf, np.repeat(cdf[:, -1:], n_vehicles + 1 - cdf.shape[1], axis=1)], axis=1
            )
        cost = np.asarray(chance_cost_matrix(cdf, eta), dtype=np.float64)[:, : n_vehicles + 1]
    elif planner in ("expected_value", "pooled_expected_value"):
        cost = np.asarray(expected_value_cost(fc.mean, n_vehicles), dtype=np.float64)
    else:
        if true_counts is None:
            raise ValueError("true_counts is required by the oracle planner")
        counts = real_array(
            true_counts, "true_counts", shape=(n_nodes,), coerce=True, nonnegative=True
        )
        cost = np.asarray(expected_value_cost(counts, n_vehicles), dtype=np.float64)
    vehicles = np.asarray(allocate(cost, n_vehicles), dtype=np.int64)
    objective = float(cost[np.arange(n_nodes), vehicles].sum())
    return Plan(
        planner, eta if planner == "chance_constrained" else None, vehicles, cost, objective
    )


def plan_step(
    network: Network,
    beliefs: Beliefs,
    vehicle_node: npt.ArrayLike,
    vehicle_free: npt.ArrayLike,
    vehicle_slot: npt.ArrayLike,
    *,
    planner: Planner = "chance_constrained",
    eta: float = 0.9,
    horizon: float = 300.0,
    true_counts: npt.ArrayLike | None = None,
    hail: HailModel | None = None,
    rng: np.random.Generator | None = None,
    node_arrivals: npt.ArrayLike | None = None,
    node_window_s: npt.ArrayLike | None = None,
) -> StepResult:
    """Plan one horizon: posteriors, forecast, allocation, assignment and exploration.

    Parameters
    ----------
    network : Network
        The network.
    beliefs : Beliefs
        Current link-rate and customer-fraction posteriors.
    vehicle_node, vehicle_free, vehicle_slot : array_like, shape (V,)
        Fleet state as :func:`~app.engine.assignment.assign_vehicles` takes it: the node each
        vehicle is at (or reaches next), whether it is free, and the slot it holds (or -1).
    planner : str, default "chance_constrained"
        See :func:`plan_allocation`.
    eta : float, default 0.9
        Chance-constrained risk threshold.
    horizon : float, default 300.0
        Horizon length in seconds.
    true_counts : array_like, optional
        Actual arrivals over the horizon, for the oracle planner only.
    hail : HailModel, optional
        The served planners' street model; default :func:`~app.engine.hail_model` of
        `network`.
    rng : numpy.random.Generator, optional
        The Thompson planner's draws (required by it).
    node_arrivals, node_window_s : array_like, optional
        What vehicles saw at the nodes themselves, as :func:`forecast` takes it.

    The pooled planners expect `beliefs` made under :func:`planning_prior`.

    Returns
    -------
    StepResult

    Raises
    ------
    ValueError
        As :func:`forecast`, :func:`plan_allocation` and
        :func:`~app.engine.assignment.assign_vehicles` do.

    Examples
    --------
    >>> from app.engine.network import grid_network
    >>> from app.engine.posterior import Beliefs
    >>> net = grid_network(3, 3)
    >>> bel = Beliefs.initial(net.n_links, net.n_nodes)
    >>> step = plan_step(net, bel, [0, 4, 8], [True, True, True], [-1, -1, -1])
    >>> len(step.assignment.kind)
    3
    """
    free = np.asarray(vehicle_free, dtype=bool).reshape(-1)
    n_free = int(free.sum())
    chance = planner == "chance_constrained"
    fc = forecast(
        network,
        beliefs,
        horizon=horizon,
        min_count=n_free,
        with_cdf=chance,
        node_arrivals=node_arrivals,
        node_window_s=node_window_s,
    )
    if hail is None and planner in _SERVED_PLANNERS:
        hail = hail_model(network)
    plan = plan_allocation(
        fc,
        planner=planner,
        n_vehicles=n_free,
        eta=eta,
        true_counts=true_counts,
        hail=hail,
        rng=rng,
    )
    assignment = assign_vehicles(
        network,
        plan.vehicles,
        vehicle_node,
        free,
        vehicle_slot,
        beliefs.link_alpha,
        beliefs.link_beta,
    )
    return StepResult(forecast=fc, plan=plan, assignment=assignment)
