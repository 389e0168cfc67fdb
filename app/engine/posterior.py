"""Conjugate Bayesian beliefs over pedestrian link rates and node customer fractions.

The paper (Miller & How, sections "Bayesian Updates" and "Customer Arrival Estimation") models

* the pedestrian arrival rate ``mu_l`` of each directed link as ``Gamma(alpha_l, beta_l)``
  (shape, rate; rate in pedestrians per second, so ``beta`` is in seconds).  Observing ``m_l``
  pedestrians over a window of ``t_l`` seconds gives ``alpha_l += m_l``, ``beta_l += t_l``;
* the customer fraction ``p_n`` of each node as ``Beta(a_n, b_n)``.  Picking up ``c_n``
  customers and seeing ``not c_n`` non-customer pedestrians gives ``a_n += c_n``,
  ``b_n += not c_n``;
* the pedestrian rate of a node, ``lambda_n = sum of mu_l over links leaving n``, as one Gamma
  matched to the mean and variance of that sum (the Welch-Satterthwaite approximation).

Everything here is a pure function of its arguments: inputs are never mutated.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import numpy.typing as npt

from app.engine._validation import index_array, integer, positive_float, real_array

__all__ = [
    "Beliefs",
    "Prior",
    "beta_mean_var",
    "gamma_mean_var",
    "node_rates",
    "update_fractions",
    "update_link_rates",
    "watched_node_rates",
]

FloatArray = npt.NDArray[np.float64]
IndexArray = npt.NDArray[np.intp]


def _hyper(value: npt.ArrayLike, name: str) -> FloatArray:
    return real_array(value, name, allow_scalar=True, positive=True)


def _nonnegative(value: npt.ArrayLike, name: str) -> FloatArray:
    return real_array(value, name, allow_scalar=True, nonnegative=True)


def _indices(value: npt.ArrayLike, size: int, name: str) -> IndexArray:
    return index_array(value, name, high=size, allow_scalar=True, allow_integral_floats=True)


def _same_length(names: tuple[str, ...], *arrays: npt.NDArray[np.generic]) -> None:
    lengths = [a.shape[0] for a in arrays]
    if len(set(lengths)) > 1:
        shown = ", ".join(f"{n}({k})" for n, k in zip(names, lengths, strict=True))
        raise ValueError(f"{', '.join(names)} must have equal lengths, got {shown}")


def _conjugate(
    p: npt.ArrayLike,
    q: npt.ArrayLike,
    index: npt.ArrayLike,
    dp: npt.ArrayLike,
    dq: npt.ArrayLike,
    names: tuple[str, str, str, str, str],
    dq_positive: bool,
) -> tuple[FloatArray, FloatArray]:
    """``p[index] += dp`` and ``q[index] += dq`` on copies, summing repeated indices."""
    n_p, n_q, n_i, n_dp, n_dq = names
    pp = _hyper(p, n_p)
    qq = _hyper(q, n_q)
    _same_length((n_p, n_q), pp, qq)
    idx = _indices(index, pp.shape[0], n_i)
    inc_p = _nonnegative(dp, n_dp)
    inc_q = _hyper(dq, n_dq) if dq_positive else _nonnegative(dq, n_dq)
    _same_length((n_i, n_dp, n_dq), idx, inc_p, inc_q)
    n = pp.shape[0]
    return (
        pp + np.bincount(idx, weights=inc_p, minlength=n),
        qq + np.bincount(idx, weights=inc_q, minlength=n),
    )


@dataclass(frozen=True)
class Prior:
    """Prior hyperparameters shared by every link and node.

    Parameters
    ----------
    link_alpha, link_beta : float
        Shape and rate (seconds) of the Gamma prior on each link's pedestrian rate, ``> 0``.
        The default ``Gamma(1, 60 s)`` is a weak prior worth one pedestrian seen in one minute:
        mean 1 pedestrian/min, standard deviation equal to the mean, so one minute of real
        observation already weighs as much as the prior.
    fraction_a, fraction_b : float
        Beta prior on each node's customer fraction, ``> 0``.  The default ``Beta(1, 1)`` is
        the paper's uniform prior.

    Raises
    ------
    ValueError
        If a hyperparameter is not finite and positive; the message names it.

    Examples
    --------
    >>> Prior().link_alpha / Prior().link_beta * 60.0  # pedestrians per minute
    1.0
    >>> Prior(fraction_a=2.0).fraction_a
    2.0
    """

    link_alpha: float = 1.0
    link_beta: float = 60.0
    fraction_a: float = 1.0
    fraction_b: float = 1.0

    def __post_init__(self) -> None:
        for name in ("link_alpha", "link_beta", "fraction_a", "fraction_b"):
            object.__setattr__(self, name, positive_float(getattr(self, name), name))


def gamma_mean_var(alpha: npt.ArrayLike, beta: npt.ArrayLike) -> tuple[FloatArray, FloatArray]:
    """Mean ``alpha / beta`` and variance ``alpha / beta**2`` of ``Gamma(alpha, beta)``.

    Parameters
    ----------
    alpha, beta : array_like
        Shape and rate, ``> 0``, of equal length (scalars are treated as length 1).

    Returns
    -------
    mean, var : ndarray
        One-dimensional float arrays.

    Raises
    ------
    ValueError
        If a parameter is not finite and positive, or the lengths differ.

    Examples
    --------
    >>> mean, var = gamma_mean_var([2.0], [4.0])
    >>> float(mean[0]), float(var[0])
    (0.5, 0.125)
    """
    al = _hyper(alpha, "alpha")
    be = _hyper(beta, "beta")
    _same_length(("alpha", "beta"), al, be)
    return al / be, al / (be * be)


def beta_mean_var(a: npt.ArrayLike, b: npt.ArrayLike) -> tuple[FloatArray, FloatArray]:
    """Mean ``a / (a + b)`` and variance ``a b / ((a + b)**2 (a + b + 1))`` of ``Beta(a, b)``.

    Parameters
    ----------
    a, b : array_like
        Beta hyperparameters, ``> 0``, of equal length (scalars are treated as length 1).

    Returns
    -------
    mean, var : ndarray
        One-dimensional float arrays.

    Raises
    ------
    ValueError
        If a parameter is not finite and positive, or the lengths differ.

    Examples
    --------
    >>> mean, var = beta_mean_var([1.0], [1.0])
    >>> float(mean[0]), round(float(var[0]), 6)
    (0.5, 0.083333)
    """
    aa = _hyper(a, "a")
    bb = _hyper(b, "b")
    _same_length(("a", "b"), aa, bb)
    s = aa + bb
    return aa / s, aa * bb / (s * s * (s + 1.0))


def update_link_rates(
    alpha: npt.ArrayLike,
    beta: npt.ArrayLike,
    link: npt.ArrayLike,
    count: npt.ArrayLike,
    window: npt.ArrayLike,
) -> tuple[FloatArray, FloatArray]:
    """Gamma-Poisson update of link pedestrian rates from a batch of link counts.

    Observation ``i`` saw ``count[i]`` pedestrians on link ``link[i]`` during ``window[i]``
    seconds; each adds ``alpha[link] += count`` and ``beta[link] += window``.  A link may
    appear several times in one batch; all of its observations are added.

    Parameters
    ----------
    alpha, beta : array_like
        Current shape and rate (seconds) of each link, shape ``(n_links,)``, ``> 0``.
    link : array_like of int
        Observed link of each observation, in ``[0, n_links)``.
    count : array_like
        Pedestrians counted, ``>= 0`` (integers or non-negative floats), same length as `link`.
    window : array_like
        Observation window in seconds, ``> 0``, same length as `link`.

    Returns
    -------
    alpha, beta : ndarray
        New arrays of shape ``(n_links,)``; the inputs are not modified.

    Raises
    ------
    ValueError
        If a value is NaN, infinite or out of range, an index is out of range, or lengths
        differ.  The message names the argument.

    Examples
    --------
    >>> al, be = update_link_rates([1.0, 1.0], [60.0, 60.0], [1, 1], [3, 2], [30.0, 10.0])
    >>> al.tolist(), be.tolist()
    ([1.0, 6.0], [60.0, 100.0])
    """
    return _conjugate(
        alpha, beta, link, count, window, ("alpha", "beta", "link", "count", "window"), True
    )


def update_fractions(
    a: npt.ArrayLike,
    b: npt.ArrayLike,
    node: npt.ArrayLike,
    successes: npt.ArrayLike,
    failures: npt.ArrayLike,
) -> tuple[FloatArray, FloatArray]:
    """Beta-Bernoulli update of node customer fractions from a batch of node observations.

    Observation ``i`` at node ``node[i]`` picked up ``successes[i]`` customers and saw
    ``failures[i]`` non-customer pedestrians: ``a[node] += successes``,
    ``b[node] += failures``.  A node may appear several times in one batch.

    Parameters
    ----------
    a, b : array_like
        Current Beta hyperparameters of each node, shape ``(n_nodes,)``, ``> 0``.
    node : array_like of int
        Observed node of each observation, in ``[0, n_nodes)``.
    successes, failures : array_like
        Customers picked up and non-customers seen, ``>= 0``, same length as `node`.

    Returns
    -------
    a, b : ndarray
        New arrays of shape ``(n_nodes,)``; the inputs are not modified.

    Raises
    ------
    ValueError
        If a value is NaN, infinite or out of range, an index is out of range, or lengths
        differ.  The message names the argument.

    Examples
    --------
    >>> a, b = update_fractions([1.0, 1.0], [1.0, 1.0], [0, 0], [1, 2], [5, 0])
    >>> a.tolist(), b.tolist()
    ([4.0, 1.0], [6.0, 1.0])
    """
    return _conjugate(
        a, b, node, successes, failures, ("a", "b", "node", "successes", "failures"), False
    )


def node_rates(
    alpha: npt.ArrayLike,
    beta: npt.ArrayLike,
    link_origin: npt.ArrayLike,
    n_nodes: int,
) -> tuple[FloatArray, FloatArray]:
    """Moment-matched Gamma belief of each node's pedestrian rate.

    A node's rate is the sum of the independent ``Gamma(alpha_l, beta_l)`` rates of the links
    leaving it.  The sum has mean ``M = sum alpha_l / beta_l`` and variance
    ``V = sum alpha_l / beta_l**2``; the Welch-Satterthwaite approximation is the Gamma with the
    same two moments, ``alpha_n = M**2 / V`` and ``beta_n = M / V``.  With a single outgoing
    link it is that link's Gamma; when all outgoing links share ``beta`` it is exact.

    Parameters
    ----------
    alpha, beta : array_like
        Shape and rate (seconds) of each link, shape ``(n_links,)``, ``> 0``.
    link_origin : array_like of int
        Origin node of each link, shape ``(n_links,)``, in ``[0, n_nodes)``.
    n_nodes : int
        Number of nodes, ``>= 1``.  Every node must be the origin of at least one link.

    Returns
    -------
    alpha_n, beta_n : ndarray
        Shape ``(n_nodes,)``.

    Raises
    ------
    ValueError
        If a value is out of range, lengths differ, or a node has no outgoing link (its rate
        would be unobservable); the message names the argument.

    Examples
    --------
    >>> al, be = node_rates([1.0, 2.0, 3.0], [2.0, 2.0, 1.0], [0, 0, 1], 2)
    >>> al.tolist(), be.tolist()
    ([3.0, 3.0], [2.0, 1.0])
    """
    al = _hyper(alpha, "alpha")
    be = _hyper(beta, "beta")
    _same_length(("alpha", "beta"), al, be)
    n = integer(n_nodes, "n_nodes", low=1)
    origin = _indices(link_origin, n, "link_origin")
    _same_length(("alpha", "link_origin"), al, origin)
    mean = al / be
    mean_n = np.bincount(origin, weights=mean, minlength=n)
    var_n = np.bincount(origin, weights=mean / be, minlength=n)
    empty = np.bincount(origin, minlength=n) == 0
    if np.any(empty):
        raise ValueError(
            f"link_origin gives no outgoing link for node(s) {np.nonzero(empty)[0][:10].tolist()}"
        )
    return mean_n * mean_n / var_n, mean_n / var_n


def watched_node_rates(
    alpha_n: npt.ArrayLike,
    beta_n: npt.ArrayLike,
    arrivals: npt.ArrayLike,
    window_s: npt.ArrayLike,
) -> tuple[FloatArray, FloatArray]:
    """Each node's pedestrian-rate belief updated with what vehicles saw at the node itself.

    The rule, from the paper's model: pedestrians "traveling along links will generate
    arrivals at the origin node of that link, with node arrival rates
    ``lambda_n = sum_{l in l(n, .)} mu_l``", and a node's arrivals are split into customers and
    non-customers by its fraction ``p_n``.  So the arrivals a vehicle observes at node ``n``
    over a window of ``w`` seconds, customers ``k`` and non-customers ``m``, are a
    Poisson count ``k + m ~ Pois(lambda_n w)``: evidence on ``lambda_n``, as a link count is on
    ``mu_l``.  With the node's belief from its links, ``Gamma(alpha_n, beta_n)``
    (:func:`node_rates`), as the prior of ``lambda_n``, the update is the paper's conjugate
    one, ``Gamma(alpha_n + k + m, beta_n + w)`` summed over the node's windows.

    The paper's planners use the node windows only for the fraction (``k`` and ``m`` update
    ``Beta(a_n, b_n)``), where an empty window counts nothing: a vehicle waiting all day at a
    node where nobody arrives leaves that node's belief where it was, and the planner that
    sent it there sends it again every horizon.  Here the empty window is evidence that the
    node is quiet.

    Parameters
    ----------
    alpha_n, beta_n : array_like, shape (N,)
        The nodes' Gamma beliefs from their links (shape, rate in seconds), ``> 0``.
    arrivals : array_like, shape (N,)
        Customers plus non-customers observed at each node, ``>= 0``.
    window_s : array_like, shape (N,)
        Total length of the node-observation windows they were counted in, seconds,
        ``>= 0``; windows must not overlap (each arrival counted once) and must not be the
        same watch that also reported the node's outgoing links (a waiting vehicle's link
        counts), which would count the same pedestrians twice.

    Returns
    -------
    alpha_n, beta_n : ndarray
        Shape ``(N,)``.

    Raises
    ------
    ValueError
        If a value is out of range or the lengths differ; the message names the argument.

    Examples
    --------
    A node whose links suggest 1 pedestrian a minute, watched for an hour with nobody seen:

    >>> al, be = watched_node_rates([1.0], [60.0], [0], [3600.0])
    >>> round(float(al[0] / be[0] * 60), 4)
    0.0164
    """
    al = real_array(alpha_n, "alpha_n", positive=True)
    be = real_array(beta_n, "beta_n", shape=al.shape, positive=True)
    k = real_array(arrivals, "arrivals", shape=al.shape, nonnegative=True)
    w = real_array(window_s, "window_s", shape=al.shape, nonnegative=True)
    return al + k, be + w


def _frozen(arr: FloatArray) -> FloatArray:
    out = np.array(arr, dtype=np.float64, copy=True)
    out.setflags(write=False)
    return out


@dataclass(frozen=True, eq=False)
class Beliefs:
    """Immutable beliefs over every link rate and node customer fraction.

    Parameters
    ----------
    link_alpha, link_beta : array_like
        Gamma shape and rate (seconds) of each link's pedestrian rate, shape ``(n_links,)``.
    node_a, node_b : array_like
        Beta hyperparameters of each node's customer fraction, shape ``(n_nodes,)``.

    The arrays are copied and stored read-only; every update returns a new ``Beliefs``.

    Raises
    ------
    ValueError
        If a hyperparameter is not finite and positive, or a pair's lengths differ.

    Examples
    --------
    >>> b = Beliefs.initial(3, 2)
    >>> b = b.observe_links([0, 0], [2, 1], [30.0, 30.0]).observe_nodes([1], [1], [3])
    >>> b.link_alpha.tolist(), b.link_beta.tolist()
    ([4.0, 1.0, 1.0], [120.0, 60.0, 60.0])
    >>> b.node_a.tolist(), b.node_b.tolist()
    ([1.0, 2.0], [1.0, 4.0])
    """

    link_alpha: FloatArray
    link_beta: FloatArray
    node_a: FloatArray
    node_b: FloatArray

    def __post_init__(self) -> None:
        al = _hyper(self.link_alpha, "link_alpha")
        be = _hyper(self.link_beta, "link_beta")
        _same_length(("link_alpha", "link_beta"), al, be)
        aa = _hyper(self.node_a, "node_a")
        bb = _hyper(self.node_b, "node_b")
        _same_length(("node_a", "node_b"), aa, bb)
        for name, arr in (("link_alpha", al), ("link_beta", be), ("node_a", aa), ("node_b", bb)):
            object.__setattr__(self, name, _frozen(arr))

    @property
    def n_links(self) -> int:
        """Number of links."""
        return int(self.link_alpha.shape[0])

    @property
    def n_nodes(self) -> int:
        """Number of nodes."""
        return int(self.node_a.shape[0])

    @classmethod
    def initial(cls, n_links: int, n_nodes: int, prior: Prior | None = None) -> Beliefs:
        """Beliefs equal to the prior everywhere.

        Parameters
        ----------
        n_links, n_nodes : int
            Number of links and nodes, ``>= 0``.
        prior : Prior, optional
            Prior hyperparameters; defaults to ``Prior()``.

        Returns
        -------
        Beliefs

        Raises
        ------
        ValueError
            If a count is negative or not an integer, or `prior` is not a ``Prior``.

        Examples
        --------
        >>> Beliefs.initial(2, 1, Prior(link_beta=30.0)).link_beta.tolist()
        [30.0, 30.0]
        """
        nl = integer(n_links, "n_links")
        nn = integer(n_nodes, "n_nodes")
        if prior is None:
            prior = Prior()
        elif not isinstance(prior, Prior):
            raise ValueError(f"prior must be a Prior, got {type(prior).__name__}")
        return cls(
            link_alpha=np.full(nl, prior.link_alpha),
            link_beta=np.full(nl, prior.link_beta),
            node_a=np.full(nn, prior.fraction_a),
            node_b=np.full(nn, prior.fraction_b),
        )

    def observe_links(
        self, link: npt.ArrayLike, count: npt.ArrayLike, window: npt.ArrayLike
    ) -> Beliefs:
        """Beliefs after a batch of link counts; see :func:`update_link_rates`.

        Parameters
        ----------
        link : array_like of int
            Observed links, in ``[0, n_links)``.
        count : array_like
            Pedestrians counted, ``>= 0``.
        window : array_like
            Observation windows in seconds, ``> 0``.

        Returns
        -------
        Beliefs
            New beliefs; node beliefs are unchanged.

        Raises
        ------
        ValueError
            As :func:`update_link_rates`.

        Examples
        --------
        >>> Beliefs.initial(1, 1).observe_links([0], [5], [60.0]).link_alpha.tolist()
        [6.0]
        """
        names = ("link_alpha", "link_beta", "link", "count", "window")
        al, be = _conjugate(self.link_alpha, self.link_beta, link, count, window, names, True)
        return Beliefs(link_alpha=al, link_beta=be, node_a=self.node_a, node_b=self.node_b)

    def observe_nodes(
        self, node: npt.ArrayLike, customers: npt.ArrayLike, non_customers: npt.ArrayLike
    ) -> Beliefs:
        """Beliefs after a batch of node observations; see :func:`update_fractions`.

        Parameters
        ----------
        node : array_like of int
            Observed nodes, in ``[0, n_nodes)``.
        customers : array_like
            Customers picked up, ``>= 0``.
        non_customers : array_like
            Non-customer pedestrians seen, ``>= 0``.

        Returns
        -------
        Beliefs
            New beliefs; link beliefs are unchanged.

        Raises
        ------
        ValueError
            As :func:`update_fractions`.

        Examples
        --------
        >>> Beliefs.initial(1, 1).observe_nodes([0], [1], [4]).node_b.tolist()
        [5.0]
        """
        names = ("node_a", "node_b", "node", "customers", "non_customers")
        aa, bb = _conjugate(self.node_a, self.node_b, node, customers, non_customers, names, False)
        return Beliefs(link_alpha=self.link_alpha, link_beta=self.link_beta, node_a=aa, node_b=bb)

    def node_rates(self, link_origin: npt.ArrayLike) -> tuple[FloatArray, FloatArray]:
        """Moment-matched Gamma belief of each node's pedestrian rate; see :func:`node_rates`.

        Parameters
        ----------
        link_origin : array_like of int
            Origin node of each link, shape ``(n_links,)``, in ``[0, n_nodes)``.

        Returns
        -------
        alpha_n, beta_n : ndarray
            Shape ``(n_nodes,)``.

        Raises
        ------
        ValueError
            As :func:`node_rates`.

        Examples
        --------
        >>> al, be = Beliefs.initial(2, 1).node_rates([0, 0])
        >>> al.tolist(), be.tolist()
        ([2.0], [60.0])
        """
        return node_rates(self.link_alpha, self.link_beta, link_origin, self.n_nodes)
