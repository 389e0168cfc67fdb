"""Ride-hailing planners: how many vehicles wait at each node.

The paper (Miller & How, "Ride Hailing Fleet Management") charges ``(c_n - v_n)**2`` at node
``n`` for ``v_n`` waiting vehicles and ``c_n`` arriving customers, and chooses integer
``v_n >= 0`` with ``sum v_n <= N_v``.  Two planners turn the uncertain ``c_n`` into a cost
matrix ``cost[n, v]``:

* expected value (eq. ev_objective_revised): ``(E[c_n] - v)**2``, see
  :func:`expected_value_cost`;
* node chance-constrained (eqs. cc3_objective, cc3_constraint): the smallest ``X`` with
  ``P((c_n - v)**2 <= X) >= eta``, see :func:`chance_cost_matrix`.

:func:`allocate` then solves the resulting multiple-choice knapsack exactly with CP-SAT.
"""

from __future__ import annotations

import itertools
import math
from typing import Final

import numpy as np
import numpy.typing as npt
from ortools.sat.python import cp_model

from app.engine._validation import integer, real_array

__all__ = [
    "allocate",
    "allocation_cost",
    "chance_cost_matrix",
    "expected_value_cost",
    "oracle_cost",
    "sensing_plan",
]

FloatArray = npt.NDArray[np.float64]
IntArray = npt.NDArray[np.int64]
BoolArray = npt.NDArray[np.bool_]

# Bound on (n_vehicles + 1) * sum |integer cost| over all model variables.  With the vehicle
# tie-break term the objective's coefficients then sum to less than 2**53, so every objective
# value CP-SAT can reach is an integer exactly representable as a double.
_COST_BOUND: Final = 2.0**52
_NO_OPTION: Final = np.iinfo(np.int64).max


def _cost_matrix(cost: npt.ArrayLike, n_vehicles: int) -> FloatArray:
    c = real_array(cost, "cost", ndim=2)
    if c.shape[1] != n_vehicles + 1:
        raise ValueError(
            f"cost must have n_vehicles + 1 = {n_vehicles + 1} columns, got shape {c.shape}"
        )
    return c


def allocate(cost: npt.ArrayLike, n_vehicles: int) -> IntArray:
    """Optimal number of vehicles at each node under a fleet budget.

    Solves ``min sum_n cost[n, v_n]`` over integers ``v_n >= 0`` with
    ``sum_n v_n <= n_vehicles`` (eqs. rh_objective and vehicle_constraint, i.e.
    ev_objective_revised or cc4_objective with their cost matrices).  Rows may be any
    function of ``v``, convex or not.  Among optimal allocations one using the fewest vehicles
    is returned, and the result is a pure function of the arguments.

    Parameters
    ----------
    cost : array_like
        Shape ``(n_nodes, n_vehicles + 1)``; ``cost[n, v]`` is the cost of ``v`` vehicles at
        node ``n``.  Finite reals.
    n_vehicles : int
        Fleet size ``N_v >= 0``.

    Returns
    -------
    ndarray of int64
        ``v_n`` for each node, shape ``(n_nodes,)``, summing to at most `n_vehicles`.

    Raises
    ------
    ValueError
        If `cost` is not a finite 2-D real array with ``n_vehicles + 1`` columns (or its
        row differences overflow), or `n_vehicles` is not a non-negative integer.
    RuntimeError
        If CP-SAT does not prove optimality (not expected: the model is always feasible).

    Notes
    -----
    Exact reductions come first; each keeps every optimal allocation that uses the fewest
    vehicles.

    1. Option ``v`` of node ``n`` survives only if ``cost[n, v] < min(cost[n, :v])``;
       otherwise a smaller option costs no more and uses fewer vehicles.
    2. If the rows' cheapest options (smallest ``v`` attaining each row minimum) fit in the
       budget together, they attain the lower bound ``sum_n min_v cost[n, v]`` and are
       returned without the solver.
    3. Lagrangian reduced-cost fixing.  For any ``lam >= 0``,
       ``L(lam) = sum_n min_v (cost[n, v] + lam v) - lam N_v`` is a lower bound on every
       feasible allocation, and ``L(lam) + r[n, v]``, with ``r[n, v] >= 0`` the reduced cost
       of option ``v`` at ``lam``, a lower bound on those with ``v_n = v``.  ``lam`` is
       bisected towards the maximiser of ``L`` (the LP optimum of this multiple-choice
       knapsack), and a feasible allocation (the relaxation's, then greedy upgrades by cost
       per vehicle) gives an upper bound ``U``.  Options with ``L + r > U`` (beyond a float
       tolerance of ``1e-9`` times the cost scale) cannot be optimal and are dropped; an
       optimal allocation never is.  Nodes left with one option, typically ``v = 0``, are
       fixed and leave the model.  If every node is fixed, the bounds have proved the
       allocation optimal and the solver is not needed.

    The remaining nodes form a CP-SAT model with one Boolean per surviving option
    ``v >= 1``, an at-most-one constraint per node (none selected means ``v = 0``;
    exactly-one if ``v = 0`` was dropped), the budget, and the lexicographic objective
    ``(n_vehicles + 1) * sum_n q[n, v_n] + sum_n v_n`` (cost first, then vehicles, as the
    vehicle term never exceeds ``n_vehicles``).  It is solved by one worker without presolve
    (deterministic); status must be OPTIMAL.  CP-SAT needs integer coefficients ``q``; they
    are kept small enough that every objective value it can reach is an integer below
    ``2**53``, exact in a double:

    * if every ``cost[n, v] - cost[n, 0]`` in the model is an integer (chance-constrained
      costs are integer squares, the oracle's are squares of integer differences) and
      ``(n_vehicles + 1) * sum |q| <= 2**52`` over the model, ``q`` is that integer: the
      model is the problem and the optimum is exact;
    * otherwise ``q = round((cost[n, v] - cost[n, 0]) * 2**k)`` with ``k`` as large as
      possible while that bound holds.  The result is then optimal for the costs rounded
      to multiples of ``2**-k``, and its true cost exceeds the optimum by at most
      ``n_model * 2**-k`` (``n_model`` nodes in the model), since the optimum survives the
      reductions above.  With the small models left after reduction ``2**-k`` is typically
      1e-9 or finer, far below the accuracy of the predicted means themselves.

    Examples
    --------
    >>> allocate([[4.0, 1.0, 0.0, 1.0], [9.0, 4.0, 1.0, 0.0]], 3).tolist()
    [1, 2]
    >>> allocate([[1.0, 0.0, 1.0, 4.0], [0.0, 1.0, 4.0, 9.0]], 3).tolist()  # no solver needed
    [1, 0]
    """
    budget = integer(n_vehicles, "n_vehicles")
    return _allocate(_cost_matrix(cost, budget), budget)[0]


def _relax(
    lam: float,
    rel: FloatArray,
    opt_v: IntArray,
    seg: IntArray,
    starts: IntArray,
) -> tuple[FloatArray, FloatArray, IntArray]:
    """Lagrangian relaxation at ``lam``: option values, node minima (with ``v = 0``), argmin.

    The argmin is the smallest ``v`` attaining each node's minimum.
    """
    val = rel + lam * opt_v
    low = np.minimum.reduceat(val, starts)
    first = np.minimum.reduceat(np.where(val == low[seg], opt_v, _NO_OPTION), starts)
    return val, np.minimum(low, 0.0), np.where(low < 0.0, first, 0)


def _bound_filter(
    rel: FloatArray,
    opt_v: IntArray,
    seg: IntArray,
    starts: IntArray,
    budget: int,
) -> tuple[BoolArray, BoolArray]:
    """Options ``v >= 1`` and ``v = 0`` that Lagrangian reduced-cost fixing cannot exclude."""
    lo, hi = 0.0, float(np.max(-rel / opt_v)) * (1.0 + 1e-9)
    for _ in range(64):
        mid = 0.5 * (lo + hi)
        used = int(_relax(mid, rel, opt_v, seg, starts)[2].sum())
        if used == budget:
            # A zero subgradient: `mid` maximises the bound, and lies inside the interval of
            # maximisers, where reduced costs are strictly positive rather than tied.
            lo = hi = mid
            break
        if used > budget:
            lo = mid
        else:
            hi = mid
        if hi - lo <= 1e-10 * hi:
            break
    bound = -math.inf
    lam = 0.0
    val = m = rel
    for trial in (lo, hi):
        t_val, t_m, _ = _relax(trial, rel, opt_v, seg, starts)
        t_bound = float(t_m.sum()) - trial * budget
        if t_bound > bound:
            bound, lam, val, m = t_bound, trial, t_val, t_m

    # Feasible allocation: the relaxation's at `hi`, then greedy upgrades by cost per vehicle.
    x = _relax(hi, rel, opt_v, seg, starts)[2]
    current = np.zeros(starts.size)
    chosen = opt_v == x[seg]
    current[seg[chosen]] = rel[chosen]
    left = budget - int(x.sum())
    while left > 0:
        extra = opt_v - x[seg]
        gain = rel - current[seg]
        ok = (extra > 0) & (extra <= left) & (gain < 0.0)
        if not np.any(ok):
            break
        j = int(np.argmin(np.where(ok, gain / np.maximum(extra, 1), np.inf)))
        left -= int(extra[j])
        x[seg[j]] = opt_v[j]
        current[seg[j]] = rel[j]
    upper = float(current.sum())

    scale = 1.0 + float(-np.minimum.reduceat(rel, starts).sum()) + lam * budget
    limit = upper - bound + 1e-9 * scale
    keep_opt = (val - m[seg] <= limit) | (opt_v == x[seg])
    keep_zero = (-m <= limit) | (x == 0)
    return keep_opt, keep_zero


def _allocate(c: FloatArray, budget: int, *, reduce: bool = True) -> tuple[IntArray, str]:
    """:func:`allocate` on a validated matrix; also says which step settled it.

    The step is ``"unconstrained"`` (row minima fit), ``"bound"`` (Lagrangian fixing left
    nothing to decide) or ``"cp-sat"``.  ``reduce=False`` skips the Lagrangian step.
    """
    n_nodes = c.shape[0]
    best = np.argmin(c, axis=1).astype(np.int64) if n_nodes else np.zeros(0, np.int64)
    if int(best.sum()) <= budget:
        return best, "unconstrained"

    prefix_min = np.minimum.accumulate(c, axis=1)
    rows, cols = np.nonzero(c[:, 1:] < prefix_min[:, :-1])
    opt_v = cols.astype(np.int64) + 1
    with np.errstate(over="ignore"):
        rel = c[rows, opt_v] - c[rows, 0]
    if not np.all(np.isfinite(rel)):
        raise ValueError("cost differences within a row must be finite (values too large)")
    nodes, starts, counts = np.unique(rows, return_index=True, return_counts=True)
    seg = np.repeat(np.arange(nodes.size), counts)
    if reduce:
        keep_opt, keep_zero = _bound_filter(rel, opt_v, seg, starts, budget)
    else:
        keep_opt = np.ones(rows.size, dtype=bool)
        keep_zero = np.ones(nodes.size, dtype=bool)

    n_opt = np.bincount(seg[keep_opt], minlength=nodes.size)
    free = n_opt + keep_zero > 1
    out = np.zeros(n_nodes, dtype=np.int64)
    fixed = keep_opt & ~free[seg]
    out[nodes[seg[fixed]]] = opt_v[fixed]
    in_model = keep_opt & free[seg]
    if not np.any(in_model):
        return out, "bound"

    m_seg, m_v, m_rel = seg[in_model], opt_v[in_model], rel[in_model]
    weight = budget + 1
    spread = weight * float(np.abs(m_rel).sum())
    if spread <= _COST_BOUND and np.all(m_rel == np.rint(m_rel)):
        q = np.rint(m_rel)
    else:
        # log2 of each side separately: the quotient overflows when spread is subnormal.
        k = math.floor(math.log2(_COST_BOUND) - math.log2(spread))
        q = np.rint(m_rel * math.ldexp(1.0, max(min(k, 1000), -1000)))
    coef = q.astype(np.int64) * weight + m_v

    model = cp_model.CpModel()
    x = [model.new_bool_var("") for _ in range(m_seg.size)]
    bounds = [*np.flatnonzero(np.diff(m_seg, prepend=-1)).tolist(), m_seg.size]
    for lo, hi in itertools.pairwise(bounds):
        if not keep_zero[m_seg[lo]]:
            model.add_exactly_one(x[lo:hi])
        elif hi - lo > 1:
            model.add_at_most_one(x[lo:hi])
    model.add(cp_model.LinearExpr.weighted_sum(x, m_v.tolist()) <= budget - int(out.sum()))
    model.minimize(cp_model.LinearExpr.weighted_sum(x, coef.tolist()))

    solver = cp_model.CpSolver()
    solver.parameters.num_workers = 1
    solver.parameters.random_seed = 0
    solver.parameters.cp_model_presolve = False
    status = solver.solve(model)
    if status != cp_model.OPTIMAL:
        raise RuntimeError(f"CP-SAT did not prove optimality: {solver.status_name(status)}")
    picked = np.fromiter((solver.boolean_value(xi) for xi in x), dtype=bool, count=m_seg.size)
    out[nodes[m_seg[picked]]] = m_v[picked]
    return out, "cp-sat"


def allocation_cost(cost: npt.ArrayLike, allocation: npt.ArrayLike) -> float:
    """Total cost ``sum_n cost[n, allocation[n]]`` of an allocation, in the true float costs.

    Parameters
    ----------
    cost : array_like
        Shape ``(n_nodes, K + 1)``, finite reals.
    allocation : array_like of int
        Vehicles per node, shape ``(n_nodes,)``, each in ``[0, K]``.

    Returns
    -------
    float

    Raises
    ------
    ValueError
        If `cost` is not a finite 2-D real array, or `allocation` has the wrong length or
        holds non-integers or values outside ``[0, K]``.

    Examples
    --------
    >>> allocation_cost([[4.0, 1.0, 0.0], [9.0, 4.0, 1.0]], [1, 1])
    5.0
    """
    c = real_array(cost, "cost", ndim=2)
    v = real_array(allocation, "allocation", shape=(c.shape[0],), integral=True)
    if np.any(v < 0) or np.any(v >= c.shape[1]):
        raise ValueError(f"allocation must lie in [0, {c.shape[1] - 1}]")
    return float(c[np.arange(c.shape[0]), v.astype(np.int64)].sum())


def expected_value_cost(mean: npt.ArrayLike, n_vehicles: int) -> FloatArray:
    """Expected-value planner cost ``(E[c_n] - v)**2`` (eq. ev_objective_revised).

    The same formula with the realised counts in place of ``E[c_n]`` is the oracle cost,
    :func:`oracle_cost`.

    Parameters
    ----------
    mean : array_like
        Expected customer arrivals ``E[c_n]`` of each node over the horizon, shape
        ``(n_nodes,)``, finite and ``>= 0``.
    n_vehicles : int
        Fleet size ``>= 0``; columns are ``v = 0..n_vehicles``.

    Returns
    -------
    ndarray
        Shape ``(n_nodes, n_vehicles + 1)``.

    Raises
    ------
    ValueError
        If `mean` is not a finite, non-negative 1-D array or `n_vehicles` is not a
        non-negative integer.

    Examples
    --------
    >>> expected_value_cost([1.5], 2).tolist()
    [[2.25, 0.25, 0.25]]
    """
    budget = integer(n_vehicles, "n_vehicles")
    m = real_array(mean, "mean", nonnegative=True)
    d = m[:, None] - np.arange(budget + 1, dtype=np.float64)[None, :]
    out: FloatArray = d * d
    return out


def oracle_cost(true_counts: npt.ArrayLike, n_vehicles: int) -> FloatArray:
    """Oracle cost ``(c_n - v)**2`` with the realised customer counts (eq. rh_objective).

    Parameters
    ----------
    true_counts : array_like of int
        Customers that actually arrived at each node, shape ``(n_nodes,)``, ``>= 0``.
    n_vehicles : int
        Fleet size ``>= 0``.

    Returns
    -------
    ndarray
        Shape ``(n_nodes, n_vehicles + 1)``; integer-valued.

    Raises
    ------
    ValueError
        If `true_counts` is not a 1-D array of non-negative integers or `n_vehicles` is not
        a non-negative integer.

    Examples
    --------
    >>> oracle_cost([2], 3).tolist()
    [[4.0, 1.0, 0.0, 1.0]]
    """
    counts = real_array(true_counts, "true_counts", integral=True, nonnegative=True)
    budget = integer(n_vehicles, "n_vehicles")
    return expected_value_cost(counts, budget)


def chance_cost_matrix(cdf: npt.ArrayLike, eta: npt.ArrayLike) -> FloatArray:
    """Node chance-constrained cost matrix ``K`` (eqs. cc3_objective, cc3_constraint).

    ``K[n, v]`` is the smallest ``k**2`` (integer ``k >= 0``) such that
    ``P(|c_n - v| <= k) = F(v + k) - F(v - k - 1) >= eta``, with ``F(j) = 0`` for ``j < 0``
    and ``F(j) = F(K)`` for ``j > K``: mass beyond the last count is treated as missing, so
    the cost is never understated.  Counts are integers, so ``P((c - v)**2 <= X)`` only
    changes at perfect squares ``X = k**2`` and the minimum is attained there.

    Parameters
    ----------
    cdf : array_like
        ``F(j) = P(c_n <= j)`` for counts ``j = 0..K``, shape ``(n_nodes, K + 1)``: finite,
        in ``[0, 1]``, non-decreasing along each row, with ``F(K) >= eta``.
    eta : float or array_like
        Risk tolerance ``eta`` (one for all nodes) or ``eta_n`` (shape ``(n_nodes,)``), each
        in the open interval ``(0, 1)``.

    Returns
    -------
    ndarray
        Shape ``(n_nodes, K + 1)``, column ``v = 0..K``; integer-valued perfect squares.
        Pass ``K[:, :n_vehicles + 1]`` to :func:`allocate` (needs ``K >= n_vehicles``).

    Raises
    ------
    ValueError
        If `eta` is outside ``(0, 1)`` or of the wrong shape, or `cdf` is malformed or does
        not reach `eta` by its last count (no ``k`` would satisfy the constraint).

    Examples
    --------
    >>> pmf = [0.5, 0.3, 0.2]
    >>> chance_cost_matrix([list(np.cumsum(pmf))], 0.75).tolist()
    [[1.0, 1.0, 4.0]]
    """
    F = real_array(cdf, "cdf", ndim=2)
    n_nodes, width = F.shape
    if width == 0:
        raise ValueError("cdf must have at least one count (shape (n_nodes, K + 1))")
    if np.any(F < 0.0) or np.any(F > 1.0):
        raise ValueError("cdf must lie in [0, 1]")
    if np.any(np.diff(F, axis=1) < 0.0):
        raise ValueError("cdf must be non-decreasing along each row")
    e = real_array(eta, "eta", ndim=None)
    if e.ndim > 1 or (e.ndim == 1 and e.shape[0] != n_nodes):
        raise ValueError(f"eta must be a scalar or have shape ({n_nodes},), got {e.shape}")
    eta_n = np.broadcast_to(e.astype(np.float64), (n_nodes,))
    if not np.all((eta_n > 0.0) & (eta_n < 1.0)):
        raise ValueError("eta must lie in the open interval (0, 1)")
    short = F[:, -1] < eta_n
    if np.any(short):
        bad = np.nonzero(short)[0]
        raise ValueError(
            f"cdf must reach eta by its last count: F(K) < eta for node(s) {bad[:10].tolist()}"
            f" (F(K) = {float(F[bad[0], -1]):.6g}); extend the counts"
        )
    last = width - 1
    v = np.arange(width)
    target = eta_n[:, None]
    upper_cdf = F.ravel()
    upper_row = (np.arange(n_nodes) * width)[:, None]
    # F(j) for j = -1..K, at column j + 1 of each padded row.
    lower_cdf = np.concatenate([np.zeros((n_nodes, 1)), F], axis=1).ravel()
    lower_row = (np.arange(n_nodes) * (width + 1))[:, None]
    # P(|c - v| <= k) is non-decreasing in k and equals F(K) >= eta at k = max(v, K - v), so
    # bisect for the first k that meets eta; `hi` always meets it, so settled entries stay put.
    lo = np.zeros((n_nodes, width), dtype=np.int64)
    hi = np.broadcast_to(np.maximum(v, last - v), (n_nodes, width)).astype(np.int64)
    while np.any(lo < hi):
        mid = (lo + hi) // 2
        prob = upper_cdf[upper_row + np.minimum(v + mid, last)]
        prob -= lower_cdf[lower_row + np.maximum(v - mid, 0)]
        ok = prob >= target
        hi = np.where(ok, mid, hi)
        lo = np.where(ok, lo, mid + 1)
    k = lo.astype(np.float64)
    out: FloatArray = k * k
    return out


def sensing_plan(n_nodes: int) -> IntArray:
    """Baseline plan: no vehicle waits anywhere, the whole fleet explores.

    Parameters
    ----------
    n_nodes : int
        Number of nodes, ``>= 0``.

    Returns
    -------
    ndarray of int64
        Zeros, shape ``(n_nodes,)``.

    Raises
    ------
    ValueError
        If `n_nodes` is not a non-negative integer.

    Examples
    --------
    >>> sensing_plan(3).tolist()
    [0, 0, 0]
    """
    return np.zeros(integer(n_nodes, "n_nodes"), dtype=np.int64)
