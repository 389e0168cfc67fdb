"""A pooled prior: the network-wide level of demand, learned from every link and node.

The service's prior is the same for every link and node, and deliberately weak and low (see
:func:`~app.engine.exploring_prior`), so that its first plans explore.  Once vehicles have
observed part of the network, the rest of it is better predicted by what was seen elsewhere
than by that prior: a link nobody has driven is more likely to carry the network's typical
pedestrian rate than almost none, and a node nobody has watched is more likely to have the
network's typical customer fraction than one half.

:func:`pooled_prior` keeps the configured prior's weight and moves its mean to the pooled
estimate, with the configured prior counted as one more observation.  The concentration of the
population (how much links and nodes differ) is not estimated: its maximum-likelihood estimate
degenerates on the first hours of data (no customer seen yet puts every fraction at zero), and
the configured weight is the one the operator chose.
"""

from __future__ import annotations

import numpy as np
import numpy.typing as npt

from app.engine._validation import real_array
from app.engine.posterior import Beliefs, Prior

__all__ = ["anchored_beliefs", "pooled_prior"]


def pooled_prior(
    prior: Prior,
    *,
    pedestrians: npt.ArrayLike,
    window_s: npt.ArrayLike,
    customers: npt.ArrayLike,
    non_customers: npt.ArrayLike,
) -> Prior:
    """The configured prior re-centred on the network's pooled demand.

    With ``c_l, w_l`` the pedestrians and window of link ``l`` and ``k_n, m_n`` the customers
    and non-customers seen at node ``n``:

    * link rate: ``Gamma(beta_0 r, beta_0)`` with
      ``r = (alpha_0 + sum_l c_l) / (beta_0 + sum_l w_l)``, the window-weighted mean rate of
      all links and of the prior;
    * customer fraction: ``Beta(s p, s (1 - p))`` with ``s = a_0 + b_0`` and
      ``p = (a_0 + sum_n k_n) / (s + sum_n (k_n + m_n))``, the pooled fraction.

    Each link's and node's posterior is then this prior plus its own statistics.  Without any
    observation the result is `prior` itself, so the first plans are the configured prior's.

    Parameters
    ----------
    prior : Prior
        The configured prior; its weights ``beta_0`` and ``a_0 + b_0`` are kept.
    pedestrians, window_s : array_like, shape (L,)
        Every link's pedestrians and observation time in seconds, ``>= 0``.
    customers, non_customers : array_like, shape (N,)
        Every node's customers and non-customers, ``>= 0``.

    Returns
    -------
    Prior

    Raises
    ------
    ValueError
        If `prior` is not a ``Prior``, a statistic is negative or not finite, or a pair's
        shapes differ.

    Examples
    --------
    >>> p = pooled_prior(
    ...     Prior(0.01, 60.0, 1.0, 1.0),
    ...     pedestrians=[30, 0],
    ...     window_s=[600.0, 0.0],
    ...     customers=[2, 0, 0],
    ...     non_customers=[8, 40, 0],
    ... )
    >>> round(p.link_alpha / p.link_beta * 60, 3), round(p.fraction_a, 4), round(p.fraction_b, 4)
    (2.728, 0.1154, 1.8846)
    """
    if not isinstance(prior, Prior):
        raise ValueError(f"prior must be an app.engine.Prior, got {type(prior).__name__}")
    c = real_array(pedestrians, "pedestrians", nonnegative=True)
    w = real_array(window_s, "window_s", shape=c.shape, nonnegative=True)
    k = real_array(customers, "customers", nonnegative=True)
    m = real_array(non_customers, "non_customers", shape=k.shape, nonnegative=True)
    # Each pooled sum scaled by (prior weight / pooled weight): exactly 1 without data.
    scale = prior.link_beta / (prior.link_beta + float(np.sum(w)))
    weight = prior.fraction_a + prior.fraction_b
    k_sum, m_sum = float(np.sum(k)), float(np.sum(m))
    share = weight / (weight + k_sum + m_sum)
    return Prior(
        link_alpha=(prior.link_alpha + float(np.sum(c))) * scale,
        link_beta=prior.link_beta,
        fraction_a=(prior.fraction_a + k_sum) * share,
        fraction_b=(prior.fraction_b + m_sum) * share,
    )


def anchored_beliefs(
    long_run: Beliefs,
    prior: Prior,
    *,
    pedestrians: npt.ArrayLike,
    window_s: npt.ArrayLike,
    customers: npt.ArrayLike,
    non_customers: npt.ArrayLike,
) -> Beliefs:
    """Posteriors of recent, age-weighted statistics, anchored on the long-run posteriors.

    Forgetting with the configured prior as its floor forgets what does not change along
    with what does: a node that was watched all morning and never had a customer goes back
    to the prior's one-in-two customer fraction once its evidence has aged.  This is
    *stabilized forgetting* (Kulhavy and Zarrop, 1993) with the long-run posterior as the
    distribution forgotten towards: every link's rate starts from ``Gamma(beta_0 r_l,
    beta_0)`` with ``r_l`` its long-run posterior mean and ``beta_0`` the configured prior's
    weight, every node's fraction from ``Beta(s p_n, s (1 - p_n))`` with ``p_n`` its long-run
    posterior mean and ``s = a_0 + b_0``, and the weighted statistics are added to them.

    Parameters
    ----------
    long_run : Beliefs
        The posteriors of every observation unweighted (the paper's).
    prior : Prior
        The configured prior: its weights ``beta_0`` and ``a_0 + b_0`` are the anchor's.
    pedestrians, window_s, customers, non_customers : array_like
        The age-weighted statistics, shaped as `long_run`'s links and nodes, ``>= 0``.

    Returns
    -------
    Beliefs

    Examples
    --------
    A link seen at 2 pedestrians a minute all day, quiet in the last few minutes:

    >>> long_run = Beliefs(np.array([121.0]), np.array([3660.0]), np.ones(1), np.ones(1))
    >>> b = anchored_beliefs(
    ...     long_run, Prior(1.0, 60.0, 1.0, 1.0),
    ...     pedestrians=[0.0], window_s=[60.0], customers=[0.0], non_customers=[0.0],
    ... )
    >>> round(float(b.link_alpha[0] / b.link_beta[0] * 60), 3)  # half the anchor's 1.984
    0.992
    """
    if not isinstance(long_run, Beliefs):
        raise ValueError(f"long_run must be an app.engine.Beliefs, got {type(long_run).__name__}")
    if not isinstance(prior, Prior):
        raise ValueError(f"prior must be an app.engine.Prior, got {type(prior).__name__}")
    c = real_array(pedestrians, "pedestrians", shape=long_run.link_alpha.shape, nonnegative=True)
    w = real_array(window_s, "window_s", shape=c.shape, nonnegative=True)
    k = real_array(customers, "customers", shape=long_run.node_a.shape, nonnegative=True)
    m = real_array(non_customers, "non_customers", shape=k.shape, nonnegative=True)
    beta0 = prior.link_beta
    weight = prior.fraction_a + prior.fraction_b
    rate = long_run.link_alpha / long_run.link_beta
    share = long_run.node_a / (long_run.node_a + long_run.node_b)
    return Beliefs(
        link_alpha=beta0 * rate + c,
        link_beta=beta0 + w,
        node_a=weight * share + k,
        node_b=weight * (1.0 - share) + m,
    )
