"""How well the dispatcher knows the campus: true rates, estimates, and the plans' costs.

* The true customer arrival rate of a node is ``sum of f_r gamma_r * 60`` pedestrians per
  minute over the routes starting there, each term scaled by the scenario profile's factor
  (:class:`TrueRates`).
* The dispatcher's estimate of it is ``fraction_mean * rate_mean * 60`` of the node's
  ``NodePosteriorPublic`` (:func:`posterior_rates`); the *stationary counter*'s is the
  posterior mean of a dispatcher that saw every arrival at the node (:class:`StationaryCounter`).
  Each is scored by the mean over nodes of the squared error (:func:`mean_squared_error`).
* A horizon's cost is ``sum_n (c_n - v_n)**2``, ``c_n`` the customers arriving at node ``n``
  during the horizon and ``v_n`` the vehicles its plan put there (:func:`horizon_costs`).
"""

from __future__ import annotations

from collections.abc import Mapping, Sequence
from typing import Any

import numpy as np

from app.engine import Network, Prior, node_rates
from sim_client.world._pedestrians import PedestrianField, node_customer_rates
from sim_client.world._scenario import Scenario

__all__ = [
    "StationaryCounter",
    "TrueRates",
    "horizon_costs",
    "mean_squared_error",
    "posterior_rates",
]


class TrueRates:
    """The true customer arrival rate of every node, pedestrians per minute.

    Parameters
    ----------
    network : app.engine.Network
    scenario : Scenario
        Its routes and rate profile.

    Examples
    --------
    >>> from sim_client.world import paper_campus_scenario
    >>> sc = paper_campus_scenario()
    >>> rates = TrueRates(sc.network(), sc)
    >>> round(sum(rates.mean), 9), rates.at(100.0) == rates.mean, rates.varying
    (1.5, True, False)
    """

    def __init__(self, network: Network, scenario: Scenario) -> None:
        self._network = network
        self._scenario = scenario
        profile = scenario.profile
        self.varying = profile is not None and not profile.is_constant
        """Whether the rates change over the episode."""
        self.mean: list[float] = node_customer_rates(
            network, scenario.routes, profile=profile, duration_s=scenario.duration_s
        )
        """Per node index, the rate averaged over the scenario's duration."""

    def at(self, t: float) -> list[float]:
        """Per node index, the rate at time `t` (:attr:`mean` if it does not vary)."""
        if not self.varying:
            return self.mean
        sc = self._scenario
        return node_customer_rates(self._network, sc.routes, profile=sc.profile, at=t)


class StationaryCounter:
    """The estimate of a counter that sees every arrival at every node from time 0.

    A node's pedestrian-rate prior is the moment-matched sum of its outgoing links' priors,
    as the service computes it (:func:`app.engine.node_rates`); the counter adds every true
    arrival at the node (customers and non-customers) to it over the elapsed time, and the
    true customers and non-customers to the node's Beta.

    Parameters
    ----------
    network : app.engine.Network
    prior : app.engine.Prior
    field : PedestrianField
        The episode's pedestrians.

    Examples
    --------
    >>> from app.engine import Prior
    >>> from sim_client.world import paper_campus_scenario
    >>> sc = paper_campus_scenario()
    >>> net = sc.network()
    >>> field = PedestrianField(net, (), duration_s=60.0, wait_s=60.0, rngs=())
    >>> counter = StationaryCounter(net, Prior(), field)
    >>> counter.customer_rates(60.0)[0] > 0.0  # no arrivals yet: the prior's mean
    True
    """

    def __init__(self, network: Network, prior: Prior, field: PedestrianField) -> None:
        n_links = network.n_links
        alpha0, beta0 = node_rates(
            np.full(n_links, prior.link_alpha),
            np.full(n_links, prior.link_beta),
            network.link_origin,
            network.n_nodes,
        )
        self._alpha0: list[float] = alpha0.tolist()
        self._beta0: list[float] = beta0.tolist()
        self._fa = prior.fraction_a
        self._fb = prior.fraction_b
        self._field = field

    def customer_rates(self, t: float) -> list[float]:
        """Per node index, the estimated customer rate at `t`, pedestrians per minute."""
        alpha0, beta0, fa, fb = self._alpha0, self._beta0, self._fa, self._fb
        arrivals_until = self._field.arrivals_until
        out = []
        for i in range(len(alpha0)):
            cus, non = arrivals_until(i, t)
            rate = (alpha0[i] + cus + non) / (beta0[i] + t)
            frac = (fa + cus) / (fa + fb + cus + non)
            out.append(frac * rate * 60.0)
        return out


def posterior_rates(
    posteriors: Sequence[Mapping[str, Any]], node_ids: Sequence[str]
) -> list[float]:
    """The dispatcher's estimated customer rates, pedestrians per minute, in node order.

    Parameters
    ----------
    posteriors : sequence of dict
        ``NodePosteriorPublic`` bodies (``node``, ``fraction_mean``, ``rate_mean`` per second).
    node_ids : sequence of str
        The nodes, in the order of the result.

    Returns
    -------
    list of float

    Raises
    ------
    ValueError
        If a node of `node_ids` has no posterior.

    Examples
    --------
    >>> posterior_rates([{"node": "a", "fraction_mean": 0.5, "rate_mean": 0.1}], ["a"])
    [3.0]
    """
    estimate = {
        str(p["node"]): float(p["fraction_mean"]) * float(p["rate_mean"]) * 60.0 for p in posteriors
    }
    out = []
    for node_id in node_ids:
        if node_id not in estimate:
            raise ValueError(f"node_posteriors: no posterior for node {node_id!r}")
        out.append(estimate[node_id])
    return out


def mean_squared_error(true: Sequence[float], estimate: Sequence[float]) -> float:
    """Mean over nodes of ``(true - estimate)**2``.

    Examples
    --------
    >>> mean_squared_error([1.0, 2.0], [1.0, 0.0])
    2.0
    """
    err = 0.0
    # Summed left to right on purpose: sum() compensates float sums from Python 3.12 on, which
    # would change the figures of a seed.
    for a, b in zip(true, estimate, strict=True):
        err += (a - b) ** 2
    return err / len(true)


def horizon_costs(
    field: PedestrianField,
    plans: Sequence[Mapping[str, int]],
    node_ids: Sequence[str],
    *,
    horizon_s: float,
    until: float,
) -> list[float]:
    """Per horizon ``h``, the squared mismatch of its plan and its customers.

    Parameters
    ----------
    field : PedestrianField
        The episode's pedestrians.
    plans : sequence of dict
        Per horizon, from 0, the plan's ``vehicles`` (node id -> count; a node it leaves out
        has none).
    node_ids : sequence of str
        Every node, by index.
    horizon_s : float
        Horizon length; horizon ``h`` is ``[h horizon_s, (h + 1) horizon_s)``.
    until : float
        Customers arrive before `until`: the last horizon ends there.

    Returns
    -------
    list of float
        ``sum_n (c_n - v_n)**2`` per horizon.
    """
    costs: list[float] = []
    for h, plan in enumerate(plans):
        t0 = h * horizon_s
        t1 = min(t0 + horizon_s, until)
        cost = 0.0
        for i, node_id in enumerate(node_ids):
            diff = field.customers_between(i, t0, t1) - plan.get(node_id, 0)
            cost += diff * diff
        costs.append(cost)
    return costs
