"""Predictive distribution of customer arrivals at a node.

The number of customers ``c`` arriving at a node over a horizon ``t`` is Poisson with rate
``p * lam * t``, where the pedestrian rate ``lam ~ Gamma(alpha, beta)`` (rate parametrisation)
and the customer fraction ``p ~ Beta(a, b)``.  Marginalising both gives the paper's closed form
(eq. customer_probability)::

    P(c) = G(alpha+c)/(c! G(alpha)) * (a)_c/(a+b)_c * z**c * 2F1(a+c, alpha+c; a+b+c; -z),

with ``z = t / beta``.  Evaluating the 2F1 directly is hopeless for ``z > 1`` (catastrophic
cancellation in every standard implementation), so this module never does.  It evaluates the
equivalent one-dimensional integral over the customer fraction instead::

    P(c) = integral_0^1 Beta(p; a, b) * NegBin(c; alpha, theta = p z) dp,

in logit coordinates ``x = log(p / (1 - p))``, where the integrand of every count is smooth
(analytic in the strip ``|Im x| < pi``), unimodal, and has a peak whose location is the root of
a quadratic (see :func:`_peak`).  The integral is a trapezoid sum on a ``sinh``-mapped grid
``x = x0 + s * sinh(u)`` centred on a peak ``x0`` and scaled by the peak width ``s``.  The
trapezoid rule converges exponentially for such integrands; the sinh map makes the slowly
decaying tails (small ``a`` or ``b``) decay double-exponentially.  All terms are positive, so
there is no cancellation anywhere.

Two paths share that kernel:

* per node: one grid, centred on the peak of a reference count, serves every count through the
  negative-binomial recurrence ``NB(c+1)/NB(c) = (alpha+c)/(c+1) * theta/(1+theta)``, which is a
  product of positive factors and therefore exact to rounding.  Costs O(J) transcendentals per
  node and O(J) multiply-adds per count.
* per count: where the node grid would under-resolve a count's integrand (its peak is narrower
  than the grid spacing there), that count gets a grid of its own, centred on its own peak.
"""

from __future__ import annotations

import functools
import math
from typing import Final

import numpy as np
import numpy.typing as npt
from scipy import special

from app.engine._validation import broadcast, integer, real_array

__all__ = ["arrival_cdf", "arrival_pmf"]

FloatArray = npt.NDArray[np.float64]


class _Grid:
    """A trapezoid grid ``u_k = k h`` (``k = -n..n``, ``n`` even) in the sinh-mapped variable.

    Its even points form the grid of twice the step, so one pass gives both the estimate and
    the coarser one it is checked against.
    """

    __slots__ = ("log_weight", "sinh", "step")

    def __init__(self, half_range: float, step: float) -> None:
        n = 2 * math.ceil(half_range / step / 2)
        u = step * np.arange(-n, n + 1)
        self.step = step
        self.sinh = np.sinh(u)
        self.log_weight = np.log(np.cosh(u) * step)


# Half-ranges U and steps h the grids are drawn from.  The step is chosen a priori from the
# distance of the integrand's nearest singularity to the real axis of the u-plane (the
# trapezoid error is about exp(-2 pi d / h)), the half-range from the slowest tail decay, and
# the result is accepted a posteriori when halving the step changes it by at most _TOL (the
# error then is about _TOL**2), the outermost terms are negligible and the grid spacing at the
# count's own peak resolves that peak.  Counts that fail get grids of their own, finer each
# time, up to the last entries of these tables.
_HALF_RANGES: Final = (3.5, 4.5, 5.5, 6.5, 8.0, 10.0, 13.0)
_STEPS: Final = (0.25, 0.125, 0.0625, 0.03125, 0.015625)
_DECAY: Final = 34.0  # exp(-34) ~ 1.7e-15: the target of both the step and the half-range
_TOL: Final = 1e-8
_TAIL_TOL: Final = 1e-18
_RESOLVE: Final = 0.5
_NEGLIGIBLE: Final = np.log(1e-30)
_NODE_MIN_STEP_LEVEL: Final = 2
_NODE_RESCALE: Final = 8  # counts between restarts of the node path's terms from log space
_NODE_BLOCK: Final = 1 << 15  # nodes x grid points per block of the node path
_CHUNK: Final = 1 << 21
# The recurrence serves nodes with z up to this (beyond, its start needs too many steps), and is
# trusted where its error bound is below _RECURRENCE_TOL; each step adds a relative error of
# about _EPS_STEP.
_RECURRENCE_MAX_Z: Final = 8.0
_RECURRENCE_TOL: Final = 1e-11
_RECURRENCE_MIN_EXTRA: Final = 16
_START_ERROR: Final = 10.0
_EPS_STEP: Final = 8.0 * float(np.finfo(np.float64).eps)  # elements x grid points per block


@functools.cache
def _grid(u_level: int, h_level: int) -> _Grid:
    return _Grid(_HALF_RANGES[u_level], _STEPS[h_level])


def _levels(
    x0: FloatArray, s0: FloatArray, z: FloatArray, rate_left: FloatArray, rate_right: FloatArray
) -> tuple[npt.NDArray[np.intp], npt.NDArray[np.intp]]:
    """Grid levels (half-range, step) for integrands centred at ``x0`` with width ``s0``.

    The integrand's singularities nearest the real axis are at ``x = i pi`` (poles of the
    logistic function) and ``x = -log(1 + z) + i pi`` (zero of ``1 + z s``); their images under
    ``u = asinh((x - x0) / s0)`` bound the strip of analyticity in u.
    """
    d = np.full(x0.shape, np.inf)
    for re in (np.zeros_like(z), -np.log1p(z)):
        u_s = np.arcsinh(((re - x0) + 1j * np.pi) / s0)
        d = np.minimum(d, np.abs(u_s.imag))
    h_needed = 2.0 * np.pi * d / _DECAY
    h_level = np.searchsorted(-np.asarray(_STEPS), -h_needed, side="left")
    reach = _DECAY / np.minimum(rate_left, rate_right) + np.sqrt(2.0 * _DECAY) * s0
    u_level = np.searchsorted(np.asarray(_HALF_RANGES), np.arcsinh(reach / s0), side="left")
    return (
        np.minimum(u_level, len(_HALF_RANGES) - 1).astype(np.intp),
        np.minimum(h_level, len(_STEPS) - 1).astype(np.intp),
    )


def _validate(
    alpha: npt.ArrayLike,
    beta: npt.ArrayLike,
    a: npt.ArrayLike,
    b: npt.ArrayLike,
    horizon: npt.ArrayLike,
    max_count: int,
) -> tuple[FloatArray, FloatArray, FloatArray, FloatArray, FloatArray]:
    integer(max_count, "max_count")
    arrays = {
        "alpha": real_array(alpha, "alpha", ndim=None, coerce=True, positive=True),
        "beta": real_array(beta, "beta", ndim=None, coerce=True, positive=True),
        "a": real_array(a, "a", ndim=None, coerce=True, positive=True),
        "b": real_array(b, "b", ndim=None, coerce=True, positive=True),
        "horizon": real_array(horizon, "horizon", ndim=None, coerce=True, nonnegative=True),
    }
    out = broadcast(arrays)
    al, be, aa, bb, hh = (np.array(o, dtype=np.float64) for o in out)
    return al, be, aa, bb, hh


def _peak(
    alpha: FloatArray, a: FloatArray, b: FloatArray, z: FloatArray, c: FloatArray
) -> tuple[FloatArray, FloatArray]:
    """Peak location and width, in logit coordinates, of the integrand for count ``c``.

    The log-integrand is ``phi(x) = (a+c) log s + b log(1-s) - (alpha+c) log(1 + z s)`` with
    ``s = expit(x)``.  ``phi'(x) = 0`` is the quadratic
    ``z (alpha-a-b) p^2 + (z (a-alpha) - a - b - c) p + (a + c) = 0`` in ``p = s``, which is
    positive at 0 and ``-b (1+z) < 0`` at 1, so it has exactly one root in (0, 1): the
    integrand is unimodal.  The width is ``1 / sqrt(-phi''(x*))``.
    """
    q2 = z * (alpha - a - b)
    q1 = z * (a - alpha) - (a + b + c)
    q0 = a + c
    disc = np.sqrt(np.maximum(q1 * q1 - 4.0 * q2 * q0, 0.0))
    p = 2.0 * q0 / (disc - q1)
    # 1 - p, computed without cancellation from the same quadratic: substitute p = 1 - y.
    r2 = q2
    r1 = -(2.0 * q2 + q1)
    r0 = -b * (1.0 + z)
    disc_y = np.sqrt(np.maximum(r1 * r1 - 4.0 * r2 * r0, 0.0))
    y = 2.0 * r0 / (-r1 - disc_y)
    bad = ~(y > 0)
    if np.any(bad):
        y = np.where(bad, 1.0 - p, y)
    p = np.clip(p, 1e-300, 1.0)
    y = np.clip(y, 1e-300, 1.0)
    x = np.log(p) - np.log(y)
    sy = p * y
    zs = z * p
    curv = (a + c + b) * sy + (alpha + c) * z * sy * (1.0 - 2.0 * p - zs * p) / (1.0 + zs) ** 2
    width = 1.0 / np.sqrt(np.maximum(curv, 1e-300))
    return x, width


def _log_terms(x: FloatArray, z: FloatArray) -> tuple[FloatArray, FloatArray, FloatArray]:
    """``log s``, ``log(1 - s)`` and ``log(1 + z s)`` at ``x``, with ``s = expit(x)``."""
    t = np.exp(-np.abs(x))
    log1p_t = np.log1p(t)
    log_s = np.minimum(x, 0.0) - log1p_t
    log_1ms = np.minimum(-x, 0.0) - log1p_t
    s = np.where(x >= 0.0, 1.0, t) / (1.0 + t)
    return log_s, log_1ms, np.log1p(z * s)


def _converged(total: FloatArray, even: FloatArray, tail: FloatArray) -> npt.NDArray[np.bool_]:
    ok: npt.NDArray[np.bool_] = (np.abs(2.0 * even - total) <= _TOL * total) & (
        tail <= _TAIL_TOL * total
    )
    return ok


def _node_path(
    grid: _Grid,
    alpha: FloatArray,
    a: FloatArray,
    b: FloatArray,
    z: FloatArray,
    max_count: int,
    x0: FloatArray,
    s0: FloatArray,
    xc: FloatArray,
    sc: FloatArray,
) -> tuple[FloatArray, npt.NDArray[np.bool_]]:
    """Log PMF of counts 0..max_count of each node from one grid per node.

    Returns the log PMF, shape (n, max_count + 1), and which entries passed the checks.
    """
    n = alpha.shape[0]
    xg = x0[:, None] + s0[:, None] * grid.sinh[None, :]
    zz = z[:, None]
    log_s, log_1ms, log_1pzs = _log_terms(xg, zz)
    log_t = (
        np.log(s0)[:, None]
        + grid.log_weight[None, :]
        + a[:, None] * log_s
        + b[:, None] * log_1ms
        - alpha[:, None] * log_1pzs
    )
    log_ratio = np.log(zz) + log_s - log_1pzs
    log_ratio_e = np.ascontiguousarray(log_ratio[:, ::2])
    log_ratio_o = np.ascontiguousarray(log_ratio[:, 1::2])
    ratio_e = np.exp(log_ratio_e)
    ratio_o = np.exp(log_ratio_o)
    log_t_e = np.ascontiguousarray(log_t[:, ::2])
    log_t_o = np.ascontiguousarray(log_t[:, 1::2])
    even = np.empty((n, max_count + 1))
    total = np.empty((n, max_count + 1))
    tail = np.empty((n, max_count + 1))
    log_step = np.log((alpha[:, None] + np.arange(max_count)) / np.arange(1, max_count + 1))
    log_coef = np.concatenate([np.zeros((n, 1)), np.cumsum(log_step, axis=1)], axis=1)
    log_scale = np.empty((n, max_count + 1))
    terms_e = terms_o = scale = np.empty(0)
    for c in range(max_count + 1):
        if c % _NODE_RESCALE == 0:
            # Terms restarted from log space every few counts: the grid points that dominate
            # large counts can be far below the others at small ones, beyond what one scale
            # factor for the whole loop could represent.
            le = log_t_e + c * log_ratio_e
            lo = log_t_o + c * log_ratio_o
            scale = np.maximum(np.max(le, axis=1), np.max(lo, axis=1))
            terms_e = np.exp(le - scale[:, None])
            terms_o = np.exp(lo - scale[:, None])
            scale = scale + log_coef[:, c]
        else:
            terms_e *= ratio_e
            terms_o *= ratio_o
            scale += log_step[:, c - 1]
        se = terms_e.sum(axis=1)
        even[:, c] = se
        total[:, c] = se + terms_o.sum(axis=1)
        tail[:, c] = terms_e[:, 0] + terms_e[:, -1]
        log_scale[:, c] = scale
    ok = _converged(total, even, tail)
    with np.errstate(divide="ignore"):
        out = log_scale + np.log(total)
    out -= special.betaln(a, b)[:, None]
    spacing = grid.step * np.hypot(s0[:, None], xc - x0[:, None])
    # A negligible estimate only needs a grid fine enough not to step over the peak.
    accept = (ok & (spacing <= _RESOLVE * sc)) | ((out < _NEGLIGIBLE) & (spacing <= 2.0 * sc))
    return out, accept


def _count_path(
    grid: _Grid,
    alpha: FloatArray,
    a: FloatArray,
    b: FloatArray,
    z: FloatArray,
    c: FloatArray,
    log_coef: FloatArray,
    xc: FloatArray,
    sc: FloatArray,
    *,
    strict: bool = False,
) -> tuple[FloatArray, npt.NDArray[np.bool_], npt.NDArray[np.bool_]]:
    """Log PMF of one count per element, each on a grid centred on that count's own peak.

    ``log_coef`` is ``log(G(alpha + c) / (G(alpha) c!))``.  Unless `strict`, an estimate below
    ``exp(_NEGLIGIBLE)`` is accepted without converging.  Returns the estimates, which passed,
    and which grids were too short (their outermost terms not negligible).
    """
    out = np.empty(alpha.shape[0])
    ok = np.empty(alpha.shape[0], dtype=bool)
    short = np.empty(alpha.shape[0], dtype=bool)
    step = max(1, _CHUNK // grid.sinh.size)
    for lo in range(0, alpha.shape[0], step):
        sl = slice(lo, lo + step)
        xg = xc[sl, None] + sc[sl, None] * grid.sinh[None, :]
        log_s, log_1ms, log_1pzs = _log_terms(xg, z[sl, None])
        phi = (
            (a[sl, None] + c[sl, None]) * log_s
            + b[sl, None] * log_1ms
            - (alpha[sl, None] + c[sl, None]) * log_1pzs
            + grid.log_weight[None, :]
        )
        top = np.max(phi, axis=1)
        terms = np.exp(phi - top[:, None])
        total = terms.sum(axis=1)
        even = terms[:, ::2].sum(axis=1)
        tail = terms[:, 0] + terms[:, -1]
        ok[sl] = _converged(total, even, tail)
        short[sl] = tail > _TAIL_TOL * total
        with np.errstate(divide="ignore"):
            out[sl] = top + np.log(sc[sl]) + np.log(total)
    out += log_coef + c * np.log(z) - special.betaln(a, b)
    return out, (ok if strict else ok | (out < _NEGLIGIBLE)), short


def _groups(*levels: npt.NDArray[np.intp]) -> list[tuple[tuple[int, ...], npt.NDArray[np.intp]]]:
    """Indices of the elements sharing each combination of grid levels."""
    key = np.ravel_multi_index(levels, (len(_HALF_RANGES), len(_STEPS)))
    out = []
    for k in np.unique(key):
        idx = np.nonzero(key == k)[0]
        out.append(
            (tuple(int(v) for v in np.unravel_index(k, (len(_HALF_RANGES), len(_STEPS)))), idx)
        )
    return out


def _log_nb_coef(alpha: FloatArray, max_count: int) -> FloatArray:
    """``log(G(alpha + c) / (G(alpha) c!))`` for c = 0..max_count, shape (n, max_count + 1).

    A running sum of the exact ratios ``(alpha + c) / (c + 1)``: differences of ``gammaln``
    lose ``|gammaln(alpha)| * eps`` in absolute terms, which is 3e-10 at ``alpha = 2.5e5``.
    """
    c = np.arange(max_count, dtype=np.float64)
    steps = np.log((alpha[:, None] + c[None, :]) / (c[None, :] + 1.0))
    return np.concatenate([np.zeros((alpha.shape[0], 1)), np.cumsum(steps, axis=1)], axis=1)


def _count_logpmf(
    alpha: FloatArray,
    a: FloatArray,
    b: FloatArray,
    z: FloatArray,
    c: FloatArray,
    log_coef: FloatArray,
    *,
    strict: bool = False,
) -> FloatArray:
    """Log PMF of one count per element by quadrature, refining each grid until it passes."""
    xc, sc = _peak(alpha, a, b, z, c)
    out = np.empty(alpha.shape[0])
    todo = np.arange(alpha.shape[0])
    u_level, h_level = _levels(xc, sc, z, a + c, b)
    if strict:
        # Halving a step that merely meets the a-priori target rarely agrees to _TOL.
        h_level = np.minimum(h_level + 1, len(_STEPS) - 1)
    while todo.size:
        failed = np.zeros(todo.size, dtype=bool)
        short = np.zeros(todo.size, dtype=bool)
        for (ul, hl), idx in _groups(u_level, h_level):
            i = todo[idx]
            logp, ok, too_short = _count_path(
                _grid(ul, hl),
                alpha[i],
                a[i],
                b[i],
                z[i],
                c[i],
                log_coef[i],
                xc[i],
                sc[i],
                strict=strict,
            )
            out[i] = logp
            failed[idx] = ~ok
            short[idx] = too_short
        # Refine the step of what failed, and lengthen the grids that were too short, until the
        # finest grid has been tried.
        u_max, h_max = len(_HALF_RANGES) - 1, len(_STEPS) - 1
        finest = (h_level == h_max) & ((u_level == u_max) | ~short)
        again = failed & ~finest
        todo = todo[again]
        u_level = np.minimum(u_level[again] + short[again], u_max)
        h_level = np.minimum(h_level[again] + 1, h_max)
    return out


def _recurrence_path(
    alpha: FloatArray, a: FloatArray, b: FloatArray, z: FloatArray, max_count: int
) -> tuple[FloatArray, npt.NDArray[np.bool_]]:
    """Log PMF of counts 0..max_count from the three-term recurrence, and which rows to trust.

    The PGF ``2F1(alpha, a; a+b; -z(1-s))`` satisfies the hypergeometric equation, whose power
    series coefficients obey ``P[k+2] = A_k P[k+1] - B_k P[k]`` with
    ``A_k = ((1+2z) k + a + b + (alpha+a+1) z) / ((1+z)(k+2))`` and
    ``B_k = z (k+alpha)(k+a) / ((1+z)(k+1)(k+2))``.  The PMF is the recurrence's minimal
    solution (it decays like ``(z/(1+z))^k``; the other solution grows polynomially), so the
    ratios ``r_k = P[k+1]/P[k]`` are computed backwards from far beyond ``max_count``
    (Miller's algorithm, ``r_k = B_k / (A_k - r_{k+1})``) and anchored at ``P[0]``, which is
    computed by quadrature.

    A relative error in ``r_{k+1}`` reaches ``r_k`` multiplied by ``r_k r_{k+1} / B_k``; the
    same products, accumulated along the computed sequence, give the damping of the arbitrary
    starting ratio and a first-order bound on the error of every ``P[k]``.  Rows whose bound is
    not below ``_RECURRENCE_TOL`` where ``P`` matters are reported untrusted.
    """
    n = alpha.shape[0]
    w = z / (1.0 + z)
    # Steps beyond max_count for the start ratio's error to be damped below _RECURRENCE_TOL**2
    # at the asymptotic rate w per step (the damping actually achieved is measured below).
    extra = int(np.ceil(np.max(2.0 * np.log(_RECURRENCE_TOL) / np.log(w))))
    top = max_count + max(extra, _RECURRENCE_MIN_EXTRA)
    ok = np.ones(n, dtype=bool)
    ratio = np.empty((n, max_count))
    zp1 = 1.0 + z
    c1 = (a + b) + (alpha + a + 1.0) * z
    c2 = 1.0 + 2.0 * z
    # Start from the minimal root of the recurrence's local characteristic equation
    # r^2 - A r + B = 0 at the top (the asymptotic ratio w is far off while k < alpha).
    A_top = (c2 * top + c1) / (zp1 * (top + 2))
    B_top = z * (top + alpha) * (top + a) / (zp1 * (top + 1) * (top + 2))
    disc = A_top * A_top - 4.0 * B_top
    r_next = np.where(disc > 0, 2.0 * B_top / (A_top + np.sqrt(np.maximum(disc, 0.0))), w)
    log_damp = np.zeros(n)
    err = np.zeros(n)
    err_sum = np.zeros((n, max_count + 1))
    with np.errstate(divide="ignore", invalid="ignore", over="ignore"):
        for k in range(top - 1, -1, -1):
            A_k = (c2 * k + c1) / (zp1 * (k + 2))
            B_k = z * (k + alpha) * (k + a) / (zp1 * (k + 1) * (k + 2))
            denom = A_k - r_next
            r = B_k / denom
            ok &= (denom > 0) & np.isfinite(r)
            amp = r * r_next / B_k
            if k >= max_count:
                log_damp += np.log(amp)
                if k == max_count:
                    # The start ratio may be off by a factor of order one (bounded by 10 here).
                    err = _START_ERROR * np.exp(log_damp) + _EPS_STEP
            else:
                # Rounding in A_k - r_{k+1} is amplified by the cancellation A_k / (A_k - r_{k+1}).
                err = _EPS_STEP * (1.0 + A_k / denom) + err * amp
                ratio[:, k] = r
                err_sum[:, k + 1] = err
            r_next = r
        log_ratio = np.log(ratio)
    # Anchored at the count with the largest probability, computed by quadrature; err_sum[:, k]
    # bounds the relative error of P[k] relative to that anchor.
    err_sum = np.cumsum(err_sum, axis=1)
    log_shape = np.concatenate([np.zeros((n, 1)), np.cumsum(log_ratio, axis=1)], axis=1)
    log_shape = np.where(np.isfinite(log_shape), log_shape, -np.inf)
    anchor = np.argmax(log_shape, axis=1)
    rows = np.arange(n)
    c_anchor = anchor.astype(np.float64)
    log_pa = _count_logpmf(
        alpha, a, b, z, c_anchor, _log_nb_coef(alpha, max_count)[rows, anchor], strict=True
    )
    logp = log_pa[:, None] + log_shape - log_shape[rows, anchor][:, None]
    err_sum = np.abs(err_sum - err_sum[rows, anchor][:, None])
    matters = logp >= _NEGLIGIBLE
    bound = np.where(matters, err_sum, 0.0)
    ok &= np.all(bound <= _RECURRENCE_TOL, axis=1) & np.all(err_sum <= 1e-2, axis=1)
    ok &= np.all(np.isfinite(logp) | (logp == -np.inf), axis=1)
    return logp, ok


def _quadrature_logpmf(
    alpha: FloatArray, a: FloatArray, b: FloatArray, z: FloatArray, max_count: int
) -> FloatArray:
    """Log PMF of counts 0..max_count by quadrature only (node grids, then per-count grids)."""
    counts = np.arange(max_count + 1, dtype=np.float64)
    xc, sc = _peak(alpha[:, None], a[:, None], b[:, None], z[:, None], counts[None, :])
    # The node grid is centred on the peak of the count nearest the predictive mean.
    c_ref = np.clip(np.floor(a / (a + b) * alpha * z), 0, max_count).astype(np.intp)
    rows = np.arange(alpha.shape[0])
    x0, s0 = xc[rows, c_ref], sc[rows, c_ref]

    out = np.empty((alpha.shape[0], max_count + 1))
    pending = np.empty(out.shape, dtype=bool)
    u_level, h_level = _levels(x0, s0, z, a, b)
    # Counts away from the reference shift and narrow the integrand on the node grid: one step
    # finer than the reference count needs keeps most of them resolved.
    h_level = np.minimum(np.maximum(h_level, _NODE_MIN_STEP_LEVEL), len(_STEPS) - 1)
    for (ul, hl), group in _groups(u_level, h_level):
        grid = _grid(ul, hl)
        # Blocks small enough for the running terms to stay in cache across the count loop.
        block = max(1, _NODE_BLOCK // grid.sinh.size)
        for lo in range(0, group.size, block):
            nodes = group[lo : lo + block]
            logp, ok = _node_path(
                grid,
                alpha[nodes],
                a[nodes],
                b[nodes],
                z[nodes],
                max_count,
                x0[nodes],
                s0[nodes],
                xc[nodes],
                sc[nodes],
            )
            out[nodes] = logp
            pending[nodes] = ~ok
    ni, ci = np.nonzero(pending)
    if ni.size:
        log_coef = _log_nb_coef(alpha, max_count)
        out[ni, ci] = _count_logpmf(alpha[ni], a[ni], b[ni], z[ni], counts[ci], log_coef[ni, ci])
    return out


def _logpmf_flat(
    alpha: FloatArray, a: FloatArray, b: FloatArray, z: FloatArray, max_count: int
) -> FloatArray:
    out = np.empty((alpha.shape[0], max_count + 1))
    trusted = np.zeros(alpha.shape[0], dtype=bool)
    # Nodes grouped by the number of steps their recurrence needs to start (a power of two).
    w = z / (1.0 + z)
    with np.errstate(divide="ignore"):
        extra = 2.0 * np.log(_RECURRENCE_TOL) / np.log(w)
    bucket = np.ceil(np.log2(np.maximum(extra, 16.0)))
    for e in np.unique(bucket[z <= _RECURRENCE_MAX_Z]):
        fast = np.nonzero((bucket == e) & (z <= _RECURRENCE_MAX_Z))[0]
        logp, ok = _recurrence_path(alpha[fast], a[fast], b[fast], z[fast], max_count)
        out[fast[ok]] = logp[ok]
        trusted[fast[ok]] = True
    rest = np.nonzero(~trusted)[0]
    if rest.size:
        out[rest] = _quadrature_logpmf(alpha[rest], a[rest], b[rest], z[rest], max_count)
    return out


def _pmf(
    alpha: npt.ArrayLike,
    beta: npt.ArrayLike,
    a: npt.ArrayLike,
    b: npt.ArrayLike,
    horizon: npt.ArrayLike,
    max_count: int,
) -> FloatArray:
    al, be, aa, bb, hh = _validate(alpha, beta, a, b, horizon, max_count)
    shape = al.shape
    al, be, aa, bb, hh = (v.reshape(-1) for v in (al, be, aa, bb, hh))
    z = hh / be
    out = np.zeros((al.size, max_count + 1))
    live = z > 0
    out[~live, 0] = 1.0
    if np.any(live):
        logp = _logpmf_flat(al[live], aa[live], bb[live], z[live], max_count)
        out[live] = np.exp(logp)
    return out.reshape((*shape, max_count + 1))


def arrival_pmf(
    alpha: npt.ArrayLike,
    beta: npt.ArrayLike,
    a: npt.ArrayLike,
    b: npt.ArrayLike,
    horizon: npt.ArrayLike,
    max_count: int,
) -> FloatArray:
    """Probability of 0..max_count customer arrivals over a horizon.

    The paper's predictive distribution (eq. customer_probability): the node's pedestrian rate
    is ``Gamma(alpha, beta)`` (shape, rate), its customer fraction is ``Beta(a, b)``, and
    arrivals are Poisson given both.

    Parameters
    ----------
    alpha, beta : array_like
        Shape and rate of the node's pedestrian-rate posterior, ``> 0``.  ``beta`` is in the
        same time unit as `horizon`.
    a, b : array_like
        Beta hyperparameters of the node's customer fraction, ``> 0``.
    horizon : array_like
        Prediction horizon, ``>= 0``.
    max_count : int
        Largest count to return, ``>= 0``.

    Returns
    -------
    ndarray
        Shape ``S + (max_count + 1,)`` where ``S`` is the broadcast shape of the parameters;
        entry ``k`` along the last axis is ``P(c = k)``.

    Raises
    ------
    ValueError
        If a parameter is NaN, infinite or out of range, if the parameters do not broadcast,
        or if `max_count` is not a non-negative integer.  The message names the argument.

    Notes
    -----
    Accurate to an absolute error below 1e-10, and a relative error below 1e-7 wherever
    ``P >= 1e-12``, over ``beta`` in [0.01, 5000], ``alpha/beta`` in [0.001, 100]
    (``alpha >= 0.05``), ``a + b`` in [0.2, 1e4], ``a/(a+b)`` in [1e-4, 1], ``horizon`` in
    [0.1, 60] and counts 0..200, verified against mpmath at 40 digits.

    Examples
    --------
    >>> import numpy as np
    >>> p = arrival_pmf(alpha=2.0, beta=1.0, a=1.0, b=1.0, horizon=1.0, max_count=3)
    >>> p.shape
    (4,)
    >>> bool(np.all(np.diff(p) < 0))
    True
    """
    return _pmf(alpha, beta, a, b, horizon, max_count)


def arrival_cdf(
    alpha: npt.ArrayLike,
    beta: npt.ArrayLike,
    a: npt.ArrayLike,
    b: npt.ArrayLike,
    horizon: npt.ArrayLike,
    max_count: int,
) -> FloatArray:
    """Cumulative probability of at most 0..max_count customer arrivals over a horizon.

    Same arguments, shape and errors as :func:`arrival_pmf`; entry ``k`` along the last axis is
    ``P(c <= k)``, the running sum of the PMF (clipped to at most 1).

    Examples
    --------
    >>> cdf = arrival_cdf(alpha=2.0, beta=1.0, a=1.0, b=1.0, horizon=1.0, max_count=100)
    >>> round(float(cdf[-1]), 12)
    1.0
    """
    return np.minimum(np.cumsum(_pmf(alpha, beta, a, b, horizon, max_count), axis=-1), 1.0)
