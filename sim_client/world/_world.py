"""The simulated campus: pedestrians, customers, shuttles and their sensors, against a dispatcher.

One :class:`World` is one episode.  Its pedestrians are sampled when it is built
(:class:`~sim_client.world._pedestrians.PedestrianField`); running it plays the fleet against
a :class:`~sim_client.transport.Transport`, event by event, in simulated time only.  The
scenario's :attr:`~sim_client.world.Scenario.profile`, if any, makes the routes' rates vary
over the episode (:mod:`sim_client.world._profiles`).

The episode
-----------
* ``t = 0``: every vehicle is registered at a distinct start node drawn from the generator
  and reports its status; then the plan of horizon 0 is fetched, pushed assignments are
  applied, and every vehicle still without an order asks for one.  What the vehicles do from
  there, and how they serve customers, is the fleet's protocol
  (:mod:`sim_client.world._fleet`); what they report, the sensors'
  (:mod:`sim_client.world._sensors`).
* At every horizon start ``h * horizon_s > 0`` vehicles 0 and 1 each send an empty batch at
  that event time, which advances the dispatcher's event-time clock (the second-latest event
  time of the fleet, a lone shuttle's own) into the new horizon; then
  ``transport.plan()`` is read (its ``vehicles`` are kept for the horizon cost) and pushed
  assignments are applied.
* Every 60 s of simulated time ``transport.node_posteriors()`` is read for the estimation
  error (:mod:`sim_client.world._estimation`).

The episode ends at ``until + wait_s`` (``until`` defaults to the scenario's duration):
customers arrive only before ``until``, and every one of them is served or has walked by the
end, so ``customers == served + walked``.  Pedestrians keep walking (and being counted) until
the end; those drawn as customers at or after ``until`` are nobody's customers and walk.
Vehicles keep operating (and reporting) until the end; horizons are planned only while they
start before ``until``.
"""

from __future__ import annotations

import math
from typing import Any, Final

import numpy as np

from app.engine import Network, Prior
from app.engine._validation import integer, real_number
from sim_client.transport import Transport
from sim_client.world._estimation import (
    StationaryCounter,
    TrueRates,
    horizon_costs,
    mean_squared_error,
    posterior_rates,
)
from sim_client.world._events import EventQueue
from sim_client.world._fleet import P_CUSTOMER, P_HORIZON, P_SAMPLE, P_START, Fleet
from sim_client.world._pedestrians import PedestrianField
from sim_client.world._result import EpisodeResult, vehicle_seconds
from sim_client.world._scenario import Scenario

__all__ = ["World"]

Json = dict[str, Any]

_SAMPLE_S: Final = 60.0


def _check_time(at: object) -> float:
    t = real_number(at, "at")
    if not math.isfinite(t):
        raise ValueError(f"at must be a finite number of seconds, got {at!r}")
    return t


def _check_rng(rng: object) -> np.random.Generator:
    if not isinstance(rng, np.random.Generator):
        raise ValueError(f"rng must be a numpy.random.Generator, got {type(rng).__name__}")
    return rng


class World:
    """One episode of the simulated campus (see the module notes).

    Parameters
    ----------
    scenario : Scenario
        Network, routes and fleet parameters.
    rng : numpy.random.Generator
        The only source of randomness.  ``rng.spawn`` gives one child per pedestrian route
        (arrivals and customer draws) and one for the vehicles' start nodes; everything is
        sampled here, so the pedestrians do not depend on the dispatcher.
    prior : app.engine.Prior, optional
        Priors of the stationary counter
        (:class:`~sim_client.world._estimation.StationaryCounter`; default: the flat
        ``Prior()``, links ``Gamma(1, 60 s)``, fractions ``Beta(1, 1)``; to compare with a
        dispatcher pass the prior it plans with, e.g.
        :meth:`sim_client.options.DispatchOptions.prior`).
    waiting_link_counts : bool, default False
        A waiting vehicle also reports, for each outgoing link of its node, the pedestrians who
        entered it while the vehicle watched (the link count of a stationary observer, with the
        watched time as window).  Not a sensor of the paper, whose waiting vehicles only count
        non-customers; a what-if for the experiments: with it, waiting teaches the service
        the node's pedestrian rate too.

    Raises
    ------
    ValueError
        If an argument has the wrong type; the message names it.

    Examples
    --------
    >>> import numpy as np
    >>> from sim_client.world import paper_campus_scenario
    >>> world = World(paper_campus_scenario(), rng=np.random.default_rng(1))
    >>> sum(world.true_customer_counts(0).values()) >= 0
    True
    """

    def __init__(
        self,
        scenario: Scenario,
        *,
        rng: np.random.Generator,
        prior: Prior | None = None,
        waiting_link_counts: bool = False,
    ) -> None:
        if not isinstance(scenario, Scenario):
            raise ValueError(f"scenario must be a Scenario, got {type(scenario).__name__}")
        rng = _check_rng(rng)
        prior = Prior() if prior is None else prior
        if not isinstance(prior, Prior):
            raise ValueError(f"prior must be an app.engine.Prior, got {type(prior).__name__}")
        if not isinstance(waiting_link_counts, bool):
            raise ValueError("waiting_link_counts must be a bool")
        self.waiting_link_counts = waiting_link_counts
        self.scenario = scenario
        self.network = net = scenario.network()
        children = rng.spawn(len(scenario.routes) + 1)
        self._field = PedestrianField(
            net,
            scenario.routes,
            duration_s=scenario.duration_s,
            wait_s=scenario.wait_s,
            rngs=children[:-1],
            profile=scenario.profile,
        )
        starts = children[-1].choice(net.n_nodes, size=scenario.n_vehicles, replace=False)
        self.start_nodes: tuple[str, ...] = tuple(net.node_ids[int(i)] for i in starts)
        self._starts = [int(i) for i in starts]

        self._node_ids = net.node_ids
        self._node_set = frozenset(net.node_ids)
        self._true_rates = TrueRates(net, scenario)
        self._counter = StationaryCounter(net, prior, self._field)

        self._started = False
        self._finished = False
        self._transport: Transport | None = None
        self._fleet: Fleet | None = None
        self._queue = EventQueue()
        self._until = scenario.duration_s
        self._end = scenario.duration_s + scenario.wait_s
        self._plans: list[dict[str, int]] = []
        self._mse_times: list[float] = []
        self._mse: list[float] = []
        self._stationary_mse: list[float] = []
        self.trace: list[tuple[Any, ...]] = []
        """Every fleet event, in order: ``(time, kind, vehicle index or -1, details...)``."""

    # -- the pedestrians, known up front ---------------------------------------------------

    def true_customer_counts(self, horizon: int) -> dict[str, int]:
        """Customer arrivals per node during horizon ``[h H, (h + 1) H)`` of the episode.

        Parameters
        ----------
        horizon : int
            Horizon index ``h >= 0``.

        Returns
        -------
        dict
            Node id -> customers arriving there (every node, zeros included); empty beyond
            the scenario's duration.

        Raises
        ------
        ValueError
            If `horizon` is not a non-negative integer.
        """
        h_s = self.scenario.horizon_s
        t0 = integer(horizon, "horizon") * h_s
        t1 = min(t0 + h_s, self.scenario.duration_s)
        field = self._field
        return {
            node_id: field.customers_between(i, t0, t1) for i, node_id in enumerate(self._node_ids)
        }

    def true_customer_rates(self, *, at: float | None = None) -> dict[str, float]:
        """True customer arrival rate of every node, pedestrians per minute.

        Parameters
        ----------
        at : float, optional
            Time in seconds of the instantaneous rate; by default the rate averaged over the
            scenario's duration.  Without a time-varying profile both are the same.

        Returns
        -------
        dict
            Node id -> ``sum of f_r gamma_r factor_r 60`` over the routes starting there,
            ``factor_r`` the scenario profile's factor of route ``r`` at `at` (or its mean
            over the episode); 1 without a profile.

        Raises
        ------
        ValueError
            If `at` is not a finite number.
        """
        truth = self._true_rates
        rates = truth.mean if at is None else truth.at(_check_time(at))
        return dict(zip(self._node_ids, rates, strict=True))

    @property
    def n_customers(self) -> int:
        """Customers of the whole scenario duration."""
        return len(self._field.customers)

    # -- running ---------------------------------------------------------------------------

    @property
    def now(self) -> float:
        """Current simulated time in seconds."""
        return self._queue.now

    @property
    def end_time(self) -> float:
        """When the episode ends: ``until + wait_s``."""
        return self._end

    @property
    def finished(self) -> bool:
        """Whether the episode has reached its end."""
        return self._finished

    def start(self, transport: Transport, *, until: float | None = None) -> None:
        """Register the fleet and schedule the episode; nothing runs until :meth:`step_until`.

        Parameters
        ----------
        transport : Transport
            The dispatcher.
        until : float, optional
            Customers arrive during ``[0, until)``, ``0 < until <= duration_s``; defaults to
            the scenario's duration.

        Raises
        ------
        RuntimeError
            If the world was already started (a world is one episode).
        ValueError
            If `until` is out of range, or the transport's network lacks a node or link of
            the scenario's.
        """
        if self._started:
            raise RuntimeError("this World was already started; build a new one per episode")
        duration = self.scenario.duration_s
        stop = duration if until is None else real_number(until, "until")
        if not 0 < stop <= duration:
            raise ValueError(f"until must be a number in (0, {duration}], got {until!r}")
        self._check_network(transport.network())
        self._started = True
        self._transport = transport
        self._until = stop
        self._end = self._until + self.scenario.wait_s
        q = self._queue
        self._fleet = fleet = Fleet(
            transport,
            q,
            network=self.network,
            field=self._field,
            starts=self._starts,
            wait_s=self.scenario.wait_s,
            trace=self.trace,
            waiting_link_counts=self.waiting_link_counts,
        )
        q.schedule(0.0, P_START, fleet.begin)
        h_s = self.scenario.horizon_s
        for h in range(math.ceil(self._until / h_s)):
            q.schedule(h * h_s, P_HORIZON, self._horizon, h)
        for c in self._field.customers:
            if c.time < self._until:
                q.schedule(c.time, P_CUSTOMER, fleet.customer_arrives, c)
            else:
                # Outside the shortened episode: nobody serves them, so they walk.
                self._field.walk_customer(c)
        for k in range(1, int(self._until / _SAMPLE_S + 1e-9) + 1):
            q.schedule(k * _SAMPLE_S, P_SAMPLE, self._sample)

    def step_until(self, time: float) -> None:
        """Run every event up to `time` (at most the episode's end).

        Parameters
        ----------
        time : float
            Simulated time in seconds, ``>= now``.

        Raises
        ------
        RuntimeError
            If the world was not started.
        ValueError
            If `time` is before ``now`` or NaN.
        """
        if not self._started:
            raise RuntimeError("start the World before stepping it")
        if not time >= self._queue.now:
            raise ValueError(f"time = {time} must be >= now = {self._queue.now}")
        target = min(time, self._end)
        self._queue.run_until(target)
        if target >= self._end:
            self._finished = True

    def next_event_time(self) -> float | None:
        """Time of the next event to run (the end, if none is due before it), or ``None``."""
        if self._finished:
            return None
        t = self._queue.next_time()
        return self._end if t is None else min(t, self._end)

    def run(self, transport: Transport, *, until: float | None = None) -> EpisodeResult:
        """Run a whole episode as fast as possible.

        Parameters
        ----------
        transport : Transport
            The dispatcher.
        until : float, optional
            As in :meth:`start`.

        Returns
        -------
        EpisodeResult
        """
        self.start(transport, until=until)
        self.step_until(self._end)
        return self.result()

    def result(self) -> EpisodeResult:
        """Summary of the finished episode.

        Returns
        -------
        EpisodeResult

        Raises
        ------
        RuntimeError
            If the episode has not finished.
        """
        if not self._finished:
            raise RuntimeError("the episode has not finished")
        customers = [c for c in self._field.customers if c.time < self._until]
        served = sum(c.outcome == "served" for c in customers)
        walked = sum(c.outcome == "walked" for c in customers)
        costs = horizon_costs(
            self._field,
            self._plans,
            self._node_ids,
            horizon_s=self.scenario.horizon_s,
            until=self._until,
        )
        fleet = self._fleet
        assert fleet is not None
        counts = fleet.counts
        return EpisodeResult(
            duration_s=self._until,
            customers=len(customers),
            served=served,
            walked=walked,
            served_fraction=served / len(customers) if customers else math.nan,
            horizon_costs=tuple(costs),
            max_cost=max(costs) if costs else math.nan,
            plans=tuple(self._plans),
            mse_times_s=tuple(self._mse_times),
            mse=tuple(self._mse),
            stationary_mse=tuple(self._stationary_mse),
            reports=counts["reports"],
            link_traversals=counts["link_traversals"],
            assignments_applied=counts["assignments_applied"],
            assignment_requests=counts["assignment_requests"],
            dropoffs=counts["dropoffs"],
            vehicle_s=vehicle_seconds(self.trace, len(fleet.vehicles), self._end),
        )

    def _check_network(self, data: Json) -> None:
        nodes = {str(n["id"]) for n in data.get("nodes", [])}
        for node_id in self._node_ids:
            if node_id not in nodes:
                raise ValueError(f"transport: the dispatcher's network has no node {node_id!r}")
        links = {
            str(
                link.get("id")
                or Network.default_link_id(link.get("origin"), link.get("destination"))
            )
            for link in data.get("links", [])
        }
        for link_id in self.network.link_ids:
            if link_id not in links:
                raise ValueError(f"transport: the dispatcher's network has no link {link_id!r}")

    # -- the world's events ---------------------------------------------------------------

    def _horizon(self, h: int) -> None:
        transport, fleet = self._transport, self._fleet
        assert transport is not None and fleet is not None
        if h > 0:
            fleet.advance_clock()
        plan = transport.plan()
        vehicles: dict[str, int] = {}
        for node_id, count in (plan.get("vehicles") or {}).items():
            if str(node_id) not in self._node_set:
                raise ValueError(f"plan.vehicles: unknown node {node_id!r}")
            vehicles[str(node_id)] = int(count)
        self._plans.append(vehicles)
        self.trace.append((self._queue.now, "plan", -1, h, tuple(sorted(vehicles.items()))))
        fleet.handle_pushes()

    def _sample(self) -> None:
        transport = self._transport
        assert transport is not None
        t = self._queue.now
        estimate = posterior_rates(transport.node_posteriors(), self._node_ids)
        true = self._true_rates.at(t)
        self._mse_times.append(t)
        self._mse.append(mean_squared_error(true, estimate))
        self._stationary_mse.append(mean_squared_error(true, self._counter.customer_rates(t)))
