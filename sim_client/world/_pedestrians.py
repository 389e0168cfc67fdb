"""Pedestrians of an episode, sampled up front, and the sensor readings they produce.

Every pedestrian walks the minimum-walking-time route of their route's origin and destination
and *enters* each link of it at a known time.  Those entry times are what the vehicles'
sensors see: a link count is the number of entries into the link during a traversal, and a
pedestrian *arrives* at node ``n`` whenever they enter a link leaving ``n``.
"""

from __future__ import annotations

from bisect import bisect_left, bisect_right, insort
from collections.abc import Sequence

import numpy as np

from app.engine import Network
from sim_client.world._profiles import RateProfile
from sim_client.world._scenario import PedestrianRoute

__all__ = ["Customer", "PedestrianField", "node_customer_rates", "walk_path"]


def walk_path(net: Network, origin: int, destination: int) -> list[int]:
    """Links of the minimum-walking-time route, ties broken like :meth:`Network.route`.

    Parameters
    ----------
    net : Network
    origin, destination : int
        Node indices.

    Returns
    -------
    list of int
        Link indices from `origin` to `destination` (empty if equal).
    """
    dist = net.walk_time[origin]
    walk = net.link_walk_time
    link_origin = net.link_origin
    links: list[int] = []
    v = destination
    while v != origin:
        cand = net.in_links(v)
        before = dist[link_origin[cand]]
        tol = 1e-9 * max(float(dist[v]), 1.0)
        on_route = (before + walk[cand] <= dist[v] + tol) & (before < dist[v])
        link = int(cand[int(np.argmax(on_route))])
        links.append(link)
        v = int(link_origin[link])
    return links[::-1]


class Customer:
    """A customer of the episode: arrives at their route's origin at `time` and waits.

    ``outcome`` is ``"waiting"`` until they are ``"served"`` (picked up by vehicle
    ``vehicle``) or have ``"walked"``.
    """

    __slots__ = ("destination", "index", "node", "outcome", "route", "time", "vehicle")

    def __init__(self, index: int, route: int, node: int, destination: int, time: float) -> None:
        self.index = index
        self.route = route
        self.node = node
        self.destination = destination
        self.time = time
        self.outcome = "waiting"
        self.vehicle: int | None = None


class PedestrianField:
    """The pedestrians of one episode and their link entries.

    Arrivals on route ``r`` are a Poisson process of rate ``gamma_r`` sampled on
    ``[-W_r, duration + wait)``, where the warm-up ``W_r`` is route ``r``'s walking time plus
    the customers' wait: at time 0 the campus is already in its stationary state, and it stays
    so while the last customers resolve, so the entries into every link form a Poisson process
    of rate ``mu_l`` (less the customers who ride) throughout the episode.  Only arrivals in
    ``[0, duration)`` can be customers of the episode; pedestrians drawn as customers before
    or after it wait unserved and walk, like customers nobody picked up, and count nowhere.
    Each route uses its own generator, in this order: the episode's count
    ``Poisson(gamma duration)``, its times and customer draws, then those of the warm-up
    ``[-W_r, 0)``, then those of the tail ``[duration, duration + wait)``.

    With a time-varying `profile` route ``r`` is instead an inhomogeneous Poisson process of
    piecewise-constant intensity ``gamma_r * profile.factor(r, t)``, sampled exactly: each of
    the three intervals is cut into the profile's pieces (:meth:`RateProfile.pieces`; the
    warm-up lies in the first piece, the tail in the last one if the profile's breaks are
    before `duration_s`), and each piece ``(t0, t1, f)`` in turn draws its count
    ``Poisson(gamma f (t1 - t0))`` and then its times uniformly in ``[t0, t1)``; after the
    last piece come the interval's customer draws.  At time 0 the campus is then in the
    stationary state of the first piece's rates; after a break the link entries follow the new
    rates with the delay of the walk to the link.  A profile that is ``None`` or
    :attr:`~RateProfile.is_constant` draws exactly as the homogeneous world does.

    Parameters
    ----------
    net : Network
    routes : sequence of PedestrianRoute
    duration_s, wait_s : float
        Episode length and customers' wait, seconds.
    rngs : sequence of numpy.random.Generator
        One per route.
    profile : RateProfile, optional
        The routes' rate multipliers over time (default: constant).
    """

    def __init__(
        self,
        net: Network,
        routes: Sequence[PedestrianRoute],
        *,
        duration_s: float,
        wait_s: float,
        rngs: Sequence[np.random.Generator],
        profile: RateProfile | None = None,
    ) -> None:
        self.wait_s = wait_s
        varying = profile is not None and not profile.is_constant
        link_origin = net.link_origin.tolist()
        walk_time = net.link_walk_time.tolist()
        self._link_origin: list[int] = link_origin
        self.link_entries: list[list[float]] = [[] for _ in range(net.n_links)]
        self.node_arrivals: list[list[float]] = [[] for _ in range(net.n_nodes)]
        self.customer_times: list[list[float]] = [[] for _ in range(net.n_nodes)]
        self.route_links: list[list[int]] = []
        self.route_offsets: list[list[float]] = []
        arrivals: list[tuple[float, int]] = []
        for r, (route, rng) in enumerate(zip(routes, rngs, strict=True)):
            o = net.node_index(route.origin)
            d = net.node_index(route.destination)
            links = walk_path(net, o, d)
            offsets = [0.0]
            for link in links[:-1]:
                offsets.append(offsets[-1] + walk_time[link])
            self.route_links.append(links)
            self.route_offsets.append(offsets)
            warm_s = offsets[-1] + walk_time[links[-1]] + wait_s
            for start, length, episode in (
                (0.0, duration_s, True),
                (-warm_s, warm_s, False),
                (duration_s, wait_s, False),
            ):
                if varying:
                    assert profile is not None
                    times = _piecewise_times(
                        rng, route.gamma, profile.pieces(r, start, start + length)
                    )
                    n = len(times)
                else:
                    # The paper's homogeneous world: these draws must not change.
                    n = int(rng.poisson(route.gamma * length))
                    times = np.sort(rng.uniform(start, start + length, n)).tolist()
                is_customer = (rng.random(n) < route.customer_fraction).tolist()
                for t, customer in zip(times, is_customer, strict=True):
                    if not customer:
                        self._walk(r, t, skip_origin=False)
                    elif episode:
                        arrivals.append((t, r))
                    else:
                        self._walk(r, t + wait_s, skip_origin=True)
        for entries in self.link_entries:
            entries.sort()
        for entries in self.node_arrivals:
            entries.sort()
        arrivals.sort()
        self.customers: list[Customer] = []
        for t, r in arrivals:
            links = self.route_links[r]
            node = link_origin[links[0]]
            dest = int(net.link_destination[links[-1]])
            self.customers.append(Customer(len(self.customers), r, node, dest, t))
            self.customer_times[node].append(t)

    def _walk(self, route: int, start: float, *, skip_origin: bool) -> None:
        entries = self.link_entries
        arrivals = self.node_arrivals
        origin = self._link_origin
        for k, (link, offset) in enumerate(
            zip(self.route_links[route], self.route_offsets[route], strict=True)
        ):
            t = start + offset
            entries[link].append(t)
            if k or not skip_origin:
                arrivals[origin[link]].append(t)

    def walk_customer(self, customer: Customer) -> None:
        """The customer gives up waiting and walks their route, starting after the wait.

        Their entries are inserted in order; the customer's own start at their origin is not a
        non-customer arrival there.
        """
        start = customer.time + self.wait_s
        origin = self._link_origin
        for k, (link, offset) in enumerate(
            zip(self.route_links[customer.route], self.route_offsets[customer.route], strict=True)
        ):
            t = start + offset
            insort(self.link_entries[link], t)
            if k:
                insort(self.node_arrivals[origin[link]], t)

    def link_count(self, link: int, t0: float, t1: float) -> int:
        """Pedestrians who entered `link` during the half-open interval ``(t0, t1]``.

        Half-open like :meth:`node_count`, so back-to-back windows never share an entry.
        """
        entries = self.link_entries[link]
        return bisect_right(entries, t1) - bisect_right(entries, t0)

    def node_count(self, node: int, t0: float, t1: float) -> int:
        """Non-customer arrivals at `node` during the half-open interval ``(t0, t1]``."""
        entries = self.node_arrivals[node]
        return bisect_right(entries, t1) - bisect_right(entries, t0)

    def customers_between(self, node: int, t0: float, t1: float) -> int:
        """Customer arrivals at `node` during ``[t0, t1)``."""
        times = self.customer_times[node]
        return bisect_left(times, t1) - bisect_left(times, t0)

    def arrivals_until(self, node: int, t: float) -> tuple[int, int]:
        """``(customers, non_customers)`` arrived at `node` during ``[0, t]``."""
        cus = self.customer_times[node]
        non = self.node_arrivals[node]
        return (
            bisect_right(cus, t),
            bisect_right(non, t) - bisect_left(non, 0.0),
        )


def _piecewise_times(
    rng: np.random.Generator, gamma: float, pieces: Sequence[tuple[float, float, float]]
) -> list[float]:
    """Sorted arrival times of a Poisson process of rate ``gamma * f`` on each piece."""
    times: list[float] = []
    for t0, t1, f in pieces:
        n = int(rng.poisson(gamma * f * (t1 - t0)))
        times.extend(np.sort(rng.uniform(t0, t1, n)).tolist())
    return times


def node_customer_rates(
    net: Network,
    routes: Sequence[PedestrianRoute],
    *,
    profile: RateProfile | None = None,
    at: float | None = None,
    duration_s: float | None = None,
) -> list[float]:
    """True customer arrival rate of every node in pedestrians per minute.

    ``sum of f_r gamma_r * 60`` over the routes whose origin is the node, each term multiplied
    by the `profile`'s factor of route ``r``: at time `at`, or, if `at` is ``None``, averaged
    over the episode ``[0, duration_s)``.  Without a profile, or with a constant one, the
    factors are 1 and `at` and `duration_s` are not used.

    Raises
    ------
    ValueError
        If a time-varying profile is given with neither `at` nor `duration_s`.
    """
    rates = [0.0] * net.n_nodes
    if profile is None or profile.is_constant:
        for route in routes:
            rates[net.node_index(route.origin)] += route.customer_fraction * route.gamma * 60.0
        return rates
    if at is None and duration_s is None:
        raise ValueError("node_customer_rates: a time-varying profile needs at or duration_s")
    for r, route in enumerate(routes):
        if at is not None:
            factor = profile.factor(r, at)
        else:
            assert duration_s is not None
            factor = profile.mean_factor(r, duration_s)
        rates[net.node_index(route.origin)] += route.customer_fraction * route.gamma * factor * 60.0
    return rates
