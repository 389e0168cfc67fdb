"""The prior a fresh deployment starts from, derived from the network by a stated rule.

The paper's setup (section Experiments) says of its planners: "The sensing, chance-constrained,
and expected value planners initially assign all vehicles to explore the network.  During the
first 10 minutes, the arrival rate error is reduced from exploration."  It calls its priors
"uniform uninformative" but gives no numbers.  :func:`exploring_prior` turns that text into a
rule, so the prior is derived from the setup and never picked from a result:

* every link's rate prior weighs one minute of observation (``beta_0 = 60 s``), no more;
* every node's customer fraction is the paper's uniform ``Beta(1, 1)``;
* the link rate's prior mean ``alpha_0 / beta_0`` is the largest at which, before anything is
  observed, *no node is worth a waiting vehicle* to the expected-value planner or to the
  chance-constrained planner at risk threshold ``eta``: so the horizon-0 plans are empty and
  the whole fleet explores, as in the paper.
"""

from __future__ import annotations

import math

import numpy as np
from scipy.integrate import quad
from scipy.optimize import brentq
from scipy.special import betaln

from app.engine._arrivals import arrival_pmf
from app.engine._validation import positive_float, real_number
from app.engine.network import Network
from app.engine.posterior import Prior

__all__ = ["exploring_prior"]

# The prior mean is put this far (relatively) below the boundary, so that rounding can never
# tip a horizon-0 plan onto the other side of a tie.
_MARGIN = 1e-6


def _p_zero(alpha: float, beta: float, a: float, b: float, horizon: float) -> float:
    """``P(c = 0) = int Beta(p; a, b) (beta / (beta + p horizon))**alpha dp``, by QUADPACK's
    algebraic-weight rule (the Beta density's endpoint powers are its weight)."""
    value, _ = quad(
        lambda p: math.exp(-alpha * math.log1p(p * horizon / beta)),
        0.0,
        1.0,
        weight="alg",
        wvar=(a - 1.0, b - 1.0),
        epsabs=1e-14,
        epsrel=1e-12,
    )
    return float(value / math.exp(betaln(a, b)))


def exploring_prior(
    network: Network,
    *,
    horizon: float,
    eta: float,
    weight_s: float = 60.0,
    fraction_a: float = 1.0,
    fraction_b: float = 1.0,
) -> Prior:
    """The weakest-mean prior under which the first plans send every vehicle exploring.

    With the same ``Gamma(alpha_0, beta_0)`` on every link, the node prior is exactly
    ``Gamma(d_n alpha_0, beta_0)`` (``d_n`` outgoing links; the Welch-Satterthwaite match of
    equal-rate Gammas is exact), so the most demanding node is one of largest out-degree
    ``d``.  No node is worth a waiting vehicle when, at every node,

    * expected value: ``E[c_n] <= 1/2``, since ``(m - 1)**2 >= m**2`` exactly when
      ``m <= 1/2`` and the costs are convex in the number of vehicles, so no count beats zero
      at any fleet size; this gives ``alpha_0 <= beta_0 (a + b) / (2 a d horizon)``;
    * chance-constrained: ``P(c_n = 0) >= eta`` (zero vehicles meet the node's constraint at
      cost 0, the least any plan can cost) and, when ``eta <= 1/2``, also
      ``P(c_n = v) < eta`` for ``v >= 1`` (no vehicle count ties with zero at cost 0);
      ``P(c_n = 0)`` falls as ``alpha_0`` grows, and the boundary is found by Brent's method
      on ``P(c_n = 0)`` computed by quadrature of its defining integral (checked against the
      exact predictive distribution, :func:`~app.engine.arrival_pmf`).

    Both conditions hold for any fleet size.  The returned mean is the smaller of the two
    boundaries, a relative ``1e-6`` below it.

    Parameters
    ----------
    network : Network
        The network being served.
    horizon : float
        Planning horizon in seconds, ``> 0``.
    eta : float
        The chance-constrained planner's risk threshold, in (0, 1).
    weight_s : float, default 60.0
        Seconds of observation the link prior weighs: its rate ``beta_0``.
    fraction_a, fraction_b : float, default 1.0
        The node fraction prior ``Beta(a, b)``; the paper's uniform prior by default.

    Returns
    -------
    Prior

    Raises
    ------
    ValueError
        If an argument is out of range; the message names it.

    Examples
    --------
    >>> from app.engine.network import grid_network
    >>> net = grid_network(3, 3)
    >>> prior = exploring_prior(net, horizon=300.0, eta=0.9)
    >>> prior.link_beta, prior.fraction_a, prior.fraction_b
    (60.0, 1.0, 1.0)
    >>> round(prior.link_alpha / prior.link_beta * 60.0, 4)  # pedestrians per minute
    0.0231
    """
    if not isinstance(network, Network):
        raise ValueError(f"network must be a Network, got {type(network).__name__}")
    horizon = positive_float(horizon, "horizon")
    eta = real_number(eta, "eta")
    if not 0.0 < eta < 1.0:
        raise ValueError(f"eta must be a number in (0, 1), got {eta!r}")
    weight = positive_float(weight_s, "weight_s")
    a = positive_float(fraction_a, "fraction_a")
    b = positive_float(fraction_b, "fraction_b")
    degree = int(np.bincount(network.link_origin, minlength=network.n_nodes).max())

    alpha_ev = weight * (a + b) / (2.0 * a * degree * horizon)

    def empty_cc(alpha0: float) -> bool:
        pmf = arrival_pmf(degree * alpha0, weight, a, b, horizon, 1 if eta > 0.5 else 64)
        if pmf[0] < eta:
            return False
        # P(c = v) for v beyond the computed range is at most 1 - F(64) < 1 - P(c = 0).
        return eta > 0.5 or bool(np.all(pmf[1:] < eta))

    # P(c = 0) -> 1 as alpha_0 -> 0, so some small alpha_0 satisfies the constraint; the
    # boundary is bracketed by halving, then found by Brent's method on log alpha_0.
    low = alpha_ev
    while not empty_cc(low):
        low /= 2.0
    if low < alpha_ev:
        high = min(2.0 * low, alpha_ev)
        if empty_cc(high):
            low = high
        else:

            def gap(x: float) -> float:
                # Continuous where only P(c = 0) >= eta decides (eta > 1/2): Brent converges
                # in a few steps; otherwise a sign, and Brent bisects.
                if eta > 0.5:
                    return _p_zero(degree * math.exp(x), weight, a, b, horizon)
                return eta + (1.0 if empty_cc(math.exp(x)) else -1.0)

            root = brentq(lambda x: gap(x) - eta, math.log(low), math.log(high), xtol=1e-10)
            low = math.exp(root)
            while not empty_cc(low):  # the sign change is at most xtol away
                low *= 1.0 - 1e-10
    alpha0 = min(alpha_ev, low) * (1.0 - _MARGIN)
    return Prior(link_alpha=alpha0, link_beta=weight, fraction_a=a, fraction_b=b)
