"""Experiment 3 of the paper (section Planner Comparison): expected value vs chance-constrained.

Every node of a ``n_nodes``-node network receives negative-binomial customer arrivals over one
planning horizon, with mean ``rate_per_min * horizon_min`` (1 ped/min over 5 minutes: 5
customers) and a standard deviation from a grid that starts at the Poisson value ``sqrt(mean)``
and grows.  The negative binomial is itself the planners' predictive distribution: its CDF is
the chance-constrained planner's input and its mean the expected-value planner's.  The fleet is
large enough never to bind (``n_nodes * K`` vehicles, ``K`` the largest count the CDF covers),
so each plan is the per-node optimum, computed with the engine's own
:func:`~app.engine.planning.allocate`.  Both plans are then scored on the same ``n_samples``
sampled arrival vectors with the paper's node cost ``C_n = (c_n - v_n)**2``: the mean over
nodes and the maximum over nodes of each sample, summarised by their mean and standard
deviation over samples.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from typing import Any, Final

import numpy as np
import numpy.typing as npt
from scipy import stats

from app.engine import allocate, allocation_cost, chance_cost_matrix, expected_value_cost
from app.engine._validation import integer

__all__ = ["DEFAULT_STDS", "nb_cdf", "planner_comparison", "sample_arrivals"]

FloatArray = npt.NDArray[np.float64]
IntArray = npt.NDArray[np.int64]

# Standard deviation of one node's 5-minute count: the Poisson value sqrt(5) ~ 2.24, then whole
# customers up to 10, i.e. variance from 1x to 20x the mean.
DEFAULT_STDS: Final[tuple[float, ...]] = (math.sqrt(5.0), 3.0, 4.0, 5.0, 6.0, 7.0, 8.0, 9.0, 10.0)

# The CDF is built out to the count where it reaches this mass.
_CDF_MASS: Final = 1.0 - 1e-12
# A variance within this relative margin of the mean is the Poisson limit.
_POISSON_RTOL: Final = 1e-9


def _distribution(mean: float, std: float) -> Any:
    """The scipy count distribution with this mean and standard deviation."""
    var = std * std
    if var <= mean * (1.0 + _POISSON_RTOL):
        return stats.poisson(mean)
    p = mean / var
    r = mean * mean / (var - mean)
    return stats.nbinom(r, p)


def _check(mean: float, std: float) -> None:
    if not (math.isfinite(mean) and mean > 0.0):
        raise ValueError(f"mean must be a positive finite number, got {mean!r}")
    if not (math.isfinite(std) and std * std >= mean * (1.0 - _POISSON_RTOL)):
        raise ValueError(
            f"std must be finite and at least sqrt(mean) = {math.sqrt(mean):.6g} (a negative "
            f"binomial is never less dispersed than a Poisson), got {std!r}"
        )


def nb_cdf(mean: float, std: float, *, n_nodes: int) -> FloatArray:
    """CDF matrix of negative-binomial counts, identical for every node.

    Parameters
    ----------
    mean : float
        Mean count per node, ``> 0``.
    std : float
        Standard deviation, ``>= sqrt(mean)``; at ``sqrt(mean)`` the counts are Poisson.
    n_nodes : int
        Number of rows, ``>= 1``.

    Returns
    -------
    ndarray
        ``F[n, k] = P(c_n <= k)`` for ``k = 0..K``, shape ``(n_nodes, K + 1)``, with ``K``
        the smallest count where ``F`` reaches ``1 - 1e-12``.

    Raises
    ------
    ValueError
        If `mean`, `std` or `n_nodes` is out of range.

    Examples
    --------
    >>> F = nb_cdf(5.0, 5.0 ** 0.5, n_nodes=2)
    >>> F.shape[0], bool(F[0, -1] >= 1 - 1e-12)
    (2, True)
    """
    _check(mean, std)
    integer(n_nodes, "n_nodes", low=1, allow_numpy=False)
    dist = _distribution(mean, std)
    last = int(dist.ppf(_CDF_MASS))
    row = np.minimum(np.asarray(dist.cdf(np.arange(last + 1)), dtype=np.float64), 1.0)
    row = np.maximum.accumulate(row)
    while row[-1] < _CDF_MASS:
        last += 1
        row = np.append(row, max(float(row[-1]), min(float(dist.cdf(last)), 1.0)))
    return np.repeat(row[None, :], n_nodes, axis=0)


def sample_arrivals(
    mean: float, std: float, *, n_nodes: int, n_samples: int, rng: np.random.Generator
) -> IntArray:
    """Sampled arrival vectors, shape ``(n_samples, n_nodes)``.

    Parameters
    ----------
    mean, std : float
        As :func:`nb_cdf`.
    n_nodes, n_samples : int
        Output shape, each ``>= 1``.
    rng : numpy.random.Generator
        Source of randomness.

    Returns
    -------
    ndarray of int64

    Raises
    ------
    ValueError
        If an argument is out of range.

    Examples
    --------
    >>> c = sample_arrivals(5.0, 3.0, n_nodes=4, n_samples=2, rng=np.random.default_rng(0))
    >>> c.shape
    (2, 4)
    """
    _check(mean, std)
    for name, value in (("n_nodes", n_nodes), ("n_samples", n_samples)):
        integer(value, name, low=1, allow_numpy=False)
    if not isinstance(rng, np.random.Generator):
        raise ValueError(f"rng must be a numpy.random.Generator, got {type(rng).__name__}")
    var = std * std
    size = (n_samples, n_nodes)
    if var <= mean * (1.0 + _POISSON_RTOL):
        return rng.poisson(mean, size=size).astype(np.int64)
    p = mean / var
    r = mean * mean / (var - mean)
    return rng.negative_binomial(r, p, size=size).astype(np.int64)


def _score(vehicles: IntArray, counts: IntArray, var: float, mean: float) -> dict[str, Any]:
    cost = (counts - vehicles[None, :]).astype(np.float64) ** 2
    mean_cost = cost.mean(axis=1)
    max_cost = cost.max(axis=1)
    v = float(vehicles[0]) if vehicles.size else 0.0
    return {
        "vehicles_per_node": int(vehicles[0]),
        "mean_cost": float(mean_cost.mean()),
        "mean_cost_std": float(mean_cost.std()),
        "max_cost": float(max_cost.mean()),
        "max_cost_std": float(max_cost.std()),
        "expected_node_cost": var + (mean - v) ** 2,
    }


def planner_comparison(
    *,
    rng: np.random.Generator,
    stds: Sequence[float] = DEFAULT_STDS,
    rate_per_min: float = 1.0,
    horizon_min: float = 5.0,
    n_nodes: int = 33,
    eta: float = 0.99,
    n_samples: int = 1000,
) -> dict[str, Any]:
    """Run the planner comparison over a grid of standard deviations.

    Parameters
    ----------
    rng : numpy.random.Generator
        Source of the sampled arrivals (one stream, consumed in grid order; both planners are
        scored on the same samples).
    stds : sequence of float, default DEFAULT_STDS
        Standard deviations of one node's horizon count, each ``>= sqrt(mean)``.
    rate_per_min : float, default 1.0
        Mean arrivals per node per minute.
    horizon_min : float, default 5.0
        Horizon length in minutes; the mean count is ``rate_per_min * horizon_min``.
    n_nodes : int, default 33
        Number of nodes.
    eta : float, default 0.99
        Chance-constrained risk threshold, in (0, 1).
    n_samples : int, default 1000
        Sampled arrival vectors per standard deviation.

    Returns
    -------
    dict
        JSON-ready: ``std`` (the grid), ``mean``, ``eta``, ``n_nodes``, ``n_samples``, and for
        ``expected_value`` and ``chance_constrained`` the lists ``mean_cost``,
        ``mean_cost_std``, ``max_cost``, ``max_cost_std`` (mean and standard deviation over
        samples of the per-sample mean and maximum node cost), ``vehicles_per_node``,
        ``vehicles`` (fleet used), ``objective`` (the planner's own cost of its plan) and
        ``expected_node_cost`` (exact ``E[C_n] = var + (mean - v)**2``).

    Raises
    ------
    ValueError
        If an argument is out of range (the message names it).

    Examples
    --------
    >>> out = planner_comparison(rng=np.random.default_rng(0), stds=[5.0], n_samples=50)
    >>> out["expected_value"]["vehicles_per_node"], out["chance_constrained"]["vehicles_per_node"]
    ([5], [11])
    """
    if not isinstance(rng, np.random.Generator):
        raise ValueError(f"rng must be a numpy.random.Generator, got {type(rng).__name__}")
    grid = [float(s) for s in stds]
    if not grid:
        raise ValueError("stds must hold at least one standard deviation")
    for name, value in (("rate_per_min", rate_per_min), ("horizon_min", horizon_min)):
        if not (isinstance(value, (int, float)) and math.isfinite(value) and value > 0):
            raise ValueError(f"{name} must be a positive finite number, got {value!r}")
    if not (isinstance(eta, (int, float)) and 0.0 < eta < 1.0):
        raise ValueError(f"eta must be in the open interval (0, 1), got {eta!r}")
    mean = float(rate_per_min) * float(horizon_min)
    for s in grid:
        if not (math.isfinite(s) and s * s >= mean * (1.0 - _POISSON_RTOL)):
            raise ValueError(
                f"stds must each be finite and >= sqrt(mean) = {math.sqrt(mean):.6g}, got {s!r}"
            )

    keys = ("mean_cost", "mean_cost_std", "max_cost", "max_cost_std", "vehicles_per_node")
    planners = ("expected_value", "chance_constrained")
    out: dict[str, Any] = {p: {k: [] for k in (*keys, "vehicles", "objective")} for p in planners}
    for p in planners:
        out[p]["expected_node_cost"] = []
    for std in grid:
        cdf = nb_cdf(mean, std, n_nodes=n_nodes)
        counts = sample_arrivals(mean, std, n_nodes=n_nodes, n_samples=n_samples, rng=rng)
        # Each node needs at most K vehicles, so n_nodes * K never binds.
        n_vehicles = n_nodes * (cdf.shape[1] - 1)
        wide = np.concatenate(
            [cdf, np.repeat(cdf[:, -1:], n_vehicles + 1 - cdf.shape[1], axis=1)], axis=1
        )
        costs = {
            "expected_value": expected_value_cost(np.full(n_nodes, mean), n_vehicles),
            "chance_constrained": chance_cost_matrix(wide, eta),
        }
        for p in planners:
            vehicles = allocate(costs[p], n_vehicles)
            if int(vehicles.sum()) >= n_vehicles:
                raise RuntimeError("the fleet bound the planner comparison; widen the CDF")
            scored = _score(vehicles, counts, std * std, mean)
            for k, value in scored.items():
                out[p][k].append(value)
            out[p]["vehicles"].append(int(vehicles.sum()))
            out[p]["objective"].append(allocation_cost(costs[p], vehicles))
    return {
        "std": grid,
        "mean": mean,
        "eta": float(eta),
        "n_nodes": n_nodes,
        "n_samples": n_samples,
        **out,
    }
