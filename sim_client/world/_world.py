"""The simulated campus: pedestrians, customers, shuttles and their sensors, against a dispatcher.

One :class:`World` is one episode.  Its pedestrians are sampled when it is built
(:class:`~sim_client.world._pedestrians.PedestrianField`); running it plays the fleet against
a :class:`~sim_client.transport.Transport`, event by event, in simulated time only.  The
scenario's :attr:`~sim_client.world.Scenario.profile`, if any, makes the routes' rates vary
over the episode (:mod:`sim_client.world._profiles`).

The fleet's protocol
--------------------
* ``t = 0``: every vehicle is registered and reports its status (free) at its start node, a
  distinct node drawn from the generator; then the plan of horizon 0 is fetched, pushed
  assignments are applied, and every vehicle still without an order asks for one.
* Every arrival at a node is one batch: the link count of the traversal, the arrival
  observation of the node (a free vehicle's only), any pickup or drop-off there, and the
  status.
* A vehicle at a node that has nothing to drive waits there: it reports the non-customer
  arrivals it saw at least every 60 s (a status report, with the node observation if its
  window is not empty), and once more when it leaves (if its window is not empty).
* A vehicle asks for an order when its route is finished, after a drop-off (unless a pushed
  assignment already gave it one) and at ``t = 0``; reaching a wait node is no reason to ask.
* After every report and every request, ``transport.pushed()`` is read and every assignment
  whose ``version`` differs from the one the vehicle last applied is applied to a free
  vehicle (a serving vehicle keeps going; after its drop-off it asks anew).  A vehicle
  mid-link finishes the link first.  ``wait`` drives the fastest path to the node;
  ``route`` drives its links in order, first driving to the start of any link that does not
  begin where the vehicle is (if the vehicle is on the route's first link, that link counts
  as driven); ``serve`` (while free) and ``idle`` keep the vehicle where it is, ``idle`` with a
  fresh status report.
* At every horizon start ``h * horizon_s > 0`` vehicle 0 sends an empty batch at that event
  time, which advances the dispatcher's event-time clock into the new horizon; then
  ``transport.plan()`` is read (its ``vehicles`` are kept for the horizon cost) and pushed
  assignments are applied.
* Every 60 s of simulated time ``transport.node_posteriors()`` is read for the estimation
  error.

Sensors
-------
* Link count of a traversal of link ``l`` during ``[t0, t1]``: the pedestrians who entered
  ``l`` during ``[t0, t1]``, window ``t1 - t0``.
* Node observations count non-customer arrivals at a node over the time during which the
  vehicle could have been hailed there, so that customers (counted by the service as
  pickups) and non-customers are counted over the same exposure:

  - Arrival: a customer waits ``wait_s``, so a *free* vehicle arriving at ``n`` at time ``t``
    can be hailed by any customer who arrived in ``(t - wait_s, t]``; its observation on
    arrival counts the non-customers who arrived at ``n`` in that interval.  A vehicle that
    drops off at ``n`` is free there and observes; a vehicle carrying a customer cannot be
    hailed and makes no node observation.
  - Waiting: a free vehicle waiting at ``n`` since ``obs_start`` observes
    ``(obs_start, now]`` at its heartbeat (every 60 s), when it departs and when it picks up a
    customer who has just arrived; each report starts the next window.
  - One count per node-instant: the world keeps, per node, the end ``observed_until[n]`` of
    the latest node-observation window any vehicle has reported (initially 0, the start of
    the episode).  Every window ``(start, end]`` is clipped to
    ``start = max(start, observed_until[n])`` and reported with the clipped ``window_s``, or
    skipped when empty; then ``observed_until[n] = end``.  Reported windows at a node thus
    never overlap and each non-customer arrival is counted at most once, even when several
    vehicles wait at or pass one node: a vehicle passing a waiting one claims part of the
    waiter's open window, and the waiter's next report starts where the passer's ended.
  - Observations only look back, so nothing is reported before it happened.
  - What remains: a vehicle serves one customer, so a customer left waiting in its window
    while it takes another, and who then walks, is counted by neither sensor (the fraction
    is then slightly low); so are the customers missing from windows after ``until``, when
    nobody is a customer any more.
* A pedestrian arrives at ``n`` when entering a link leaving ``n``.  Customers are excluded at
  their origin (where they are customers); a customer who walked is an ordinary pedestrian
  at the later nodes of their route, so those arrivals count as non-customers there.  Served
  customers ride and enter no links.

Customers wait during ``[t_a, t_a + wait_s)``: a free vehicle waiting at the node when they
arrive serves them at once (the lowest-index one), and otherwise the first free vehicle to
arrive at or pass through the node in that interval serves the longest-waiting customer
there.  Serving drives the fastest vehicle route to the customer's destination (the last node
of their route); the drop-off makes the vehicle free at that node.

The episode ends at ``until + wait_s`` (``until`` defaults to the scenario's duration):
customers arrive only before ``until``, and every one of them is served or has walked by the
end, so ``customers == served + walked``.  Pedestrians keep walking (and being counted) until
the end; those drawn as customers at or after ``until`` are nobody's customers and walk.
Vehicles keep operating (and reporting) until the end; horizons are planned only while they
start before ``until``.
"""

from __future__ import annotations

import math
from collections import deque
from dataclasses import asdict, dataclass
from typing import Any, Final

import numpy as np

from app.engine import Prior, node_rates
from sim_client.transport import Transport
from sim_client.world._events import EventQueue
from sim_client.world._pedestrians import Customer, PedestrianField, node_customer_rates
from sim_client.world._scenario import Scenario

__all__ = ["EpisodeResult", "World"]

Json = dict[str, Any]

# Priorities of simultaneous events: lower runs first.
_P_TIMEOUT: Final = 0
_P_START: Final = 1
_P_HORIZON: Final = 2
_P_CUSTOMER: Final = 3
_P_VEHICLE: Final = 4
_P_ACT: Final = 5
_P_SAMPLE: Final = 9

_HEARTBEAT_S: Final = 60.0
_SAMPLE_S: Final = 60.0
_ORDER_KINDS: Final = frozenset({"wait", "route", "serve", "idle"})

_ORDER_ACTIVITY: Final = {"wait": "waiting", "route": "exploring"}

_TRANSIENT: Final = 0
_WAITING: Final = 1
_DRIVING: Final = 2


@dataclass(frozen=True)
class EpisodeResult:
    """What one episode measured.

    Attributes
    ----------
    duration_s : float
        Customers arrived during ``[0, duration_s)``.
    customers, served, walked : int
        Customers, and how many were picked up or walked; ``served + walked == customers``.
    served_fraction : float
        ``served / customers`` (NaN without customers).
    horizon_costs : tuple of float
        Per horizon ``h``: ``sum_n (c_n - v_n)**2`` with ``c_n`` the customers arriving at
        ``n`` during the horizon and ``v_n`` the vehicles the horizon's plan put at ``n``.
    max_cost : float
        Largest horizon cost (NaN without horizons).
    plans : tuple of dict
        Each horizon's plan ``vehicles`` (node id -> count).
    mse_times_s : tuple of float
        Sample times, every 60 s from 60 to `duration_s`.
    mse : tuple of float
        At each sample time, the mean over nodes of the squared error (in (ped/min)**2)
        between the true customer arrival rate at that time
        (:meth:`World.true_customer_rates` with ``at=`` the sample time; constant without a
        time-varying profile) and the dispatcher's estimate ``fraction_mean * rate_mean * 60``.
    stationary_mse : tuple of float
        The same for the stationary counter (see :class:`World`), against the same true
        rates.
    reports, link_traversals, assignments_applied, assignment_requests, dropoffs : int
        Batches sent, links driven to their end, orders applied, ``assignment()`` calls and
        drop-offs.
    vehicle_s : dict of str to float
        Vehicle-seconds per activity, summed over the vehicles from 0 to the episode's end
        (:attr:`World.end_time`), with exactly the keys ``"waiting"``, ``"exploring"``,
        ``"serving"`` and ``"idle"``; they add up to ``n_vehicles * end_time``.  A vehicle's
        activity at time ``t`` is set by the last of its :attr:`World.trace` events of kind
        ``"order"``, ``"pickup"`` or ``"dropoff"`` at or before ``t`` (in trace order):

        - an applied order of kind ``wait``: ``"waiting"``, driving to the node or waiting
          there;
        - an applied order of kind ``route``: ``"exploring"``, also once the route is driven,
          until its next such event;
        - an applied order of kind ``serve`` or ``idle``: ``"idle"``;
        - a pickup: ``"serving"``; a drop-off: ``"idle"``.

        Before its first such event a vehicle is ``"idle"``.  An order counts from when it is
        applied, also while the vehicle finishes the link it is on.
    """

    duration_s: float
    customers: int
    served: int
    walked: int
    served_fraction: float
    horizon_costs: tuple[float, ...]
    max_cost: float
    plans: tuple[dict[str, int], ...]
    mse_times_s: tuple[float, ...]
    mse: tuple[float, ...]
    stationary_mse: tuple[float, ...]
    reports: int
    link_traversals: int
    assignments_applied: int
    assignment_requests: int
    dropoffs: int
    vehicle_s: dict[str, float]

    def to_dict(self) -> dict[str, Any]:
        """The result as plain JSON-able values (tuples become lists).

        Returns
        -------
        dict
        """
        out = asdict(self)
        for key, value in out.items():
            if isinstance(value, tuple):
                out[key] = list(value)
        return out


class _Vehicle:
    __slots__ = (
        "applied",
        "customer",
        "id",
        "index",
        "link",
        "link_start",
        "needs_order",
        "node",
        "obs_start",
        "path",
        "phase",
        "seq",
        "serving",
        "token",
        "wait_node",
    )

    def __init__(self, index: int, node: int) -> None:
        self.index = index
        self.id = ""
        self.node = node
        self.link = -1
        self.link_start = 0.0
        self.phase = _TRANSIENT
        self.serving = False
        self.customer: Customer | None = None
        self.path: deque[int] = deque()
        self.wait_node: int | None = None
        self.obs_start = 0.0
        self.token = 0
        self.applied: object = None
        self.needs_order = True
        self.seq = 0


def _vehicle_seconds(trace: list[tuple[Any, ...]], n_vehicles: int, end: float) -> dict[str, float]:
    """Vehicle-seconds per activity during ``[0, end]``, as :class:`EpisodeResult` defines."""
    totals = {"waiting": 0.0, "exploring": 0.0, "serving": 0.0, "idle": 0.0}
    activity = ["idle"] * n_vehicles
    since = [0.0] * n_vehicles
    for t, kind, v, *details in trace:
        if kind == "order":
            new = _ORDER_ACTIVITY.get(details[0], "idle")
        elif kind == "pickup":
            new = "serving"
        elif kind == "dropoff":
            new = "idle"
        else:
            continue
        totals[activity[v]] += t - since[v]
        activity[v] = new
        since[v] = t
    for v in range(n_vehicles):
        totals[activity[v]] += end - since[v]
    return totals


def _check_time(at: object) -> float:
    if (
        isinstance(at, bool)
        or not isinstance(at, (int, float, np.integer, np.floating))
        or not math.isfinite(float(at))
    ):
        raise ValueError(f"at must be a finite number of seconds, got {at!r}")
    return float(at)


def _check_rng(rng: object) -> np.random.Generator:
    if not isinstance(rng, np.random.Generator):
        raise ValueError(f"rng must be a numpy.random.Generator, got {type(rng).__name__}")
    return rng


class World:
    """One episode of the simulated campus; see the module notes for the protocol.

    Parameters
    ----------
    scenario : Scenario
        Network, routes and fleet parameters.
    rng : numpy.random.Generator
        The only source of randomness.  ``rng.spawn`` gives one child per pedestrian route
        (arrivals and customer draws) and one for the vehicles' start nodes; everything is
        sampled here, so the pedestrians do not depend on the dispatcher.
    prior : app.engine.Prior, optional
        Priors of the stationary counter (default: the flat ``Prior()``, links
        ``Gamma(1, 60 s)``, fractions ``Beta(1, 1)``; to compare with a dispatcher pass the
        prior it plans with, e.g. :meth:`sim_client.options.DispatchOptions.prior`).  A
        node's pedestrian-rate prior is the moment-matched sum of its outgoing links' priors,
        as the service computes it
        (:func:`app.engine.node_rates`); the counter then adds every true arrival at the node
        (customers and non-customers) to it over the elapsed time, and the true customers and
        non-customers to the node's Beta.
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
        self._out_links = [net.out_links(n).tolist() for n in range(net.n_nodes)]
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
        self._link_ids = net.link_ids
        self._origin: list[int] = net.link_origin.tolist()
        self._dest: list[int] = net.link_destination.tolist()
        self._time: list[float] = net.link_time.tolist()
        self._x: list[float] = net.xy[:, 0].tolist()
        self._y: list[float] = net.xy[:, 1].tolist()
        self._routes: dict[tuple[int, int], tuple[int, ...]] = {}
        self._true_rates = node_customer_rates(
            net, scenario.routes, profile=scenario.profile, duration_s=scenario.duration_s
        )
        profile = scenario.profile
        self._varying = profile is not None and not profile.is_constant
        n_links = net.n_links
        alpha0, beta0 = node_rates(
            np.full(n_links, prior.link_alpha),
            np.full(n_links, prior.link_beta),
            net.link_origin,
            net.n_nodes,
        )
        self._stat_prior = (alpha0.tolist(), beta0.tolist(), prior.fraction_a, prior.fraction_b)

        self._started = False
        self._finished = False
        self._transport: Transport | None = None
        self._queue = EventQueue()
        self._vehicles: list[_Vehicle] = []
        self._by_id: dict[str, _Vehicle] = {}
        self._waiting: list[list[Customer]] = [[] for _ in range(net.n_nodes)]
        self._observed_until = [0.0] * net.n_nodes
        self._until = scenario.duration_s
        self._end = scenario.duration_s + scenario.wait_s
        self._plans: list[dict[str, int]] = []
        self._mse_times: list[float] = []
        self._mse: list[float] = []
        self._stationary_mse: list[float] = []
        self._counts = {
            "reports": 0,
            "link_traversals": 0,
            "assignments_applied": 0,
            "assignment_requests": 0,
            "dropoffs": 0,
        }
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
        if isinstance(horizon, bool) or not isinstance(horizon, (int, np.integer)) or horizon < 0:
            raise ValueError(f"horizon must be a non-negative integer, got {horizon!r}")
        h_s = self.scenario.horizon_s
        t0 = int(horizon) * h_s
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
        if at is None or not self._varying:
            if at is not None:
                _check_time(at)
            return dict(zip(self._node_ids, self._true_rates, strict=True))
        return dict(zip(self._node_ids, self._rates_at(_check_time(at)), strict=True))

    def _rates_at(self, t: float) -> list[float]:
        if not self._varying:
            return self._true_rates
        sc = self.scenario
        return node_customer_rates(self.network, sc.routes, profile=sc.profile, at=t)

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
        if until is None:
            until = duration
        if (
            isinstance(until, bool)
            or not isinstance(until, (int, float))
            or not 0 < until <= duration
        ):
            raise ValueError(f"until must be a number in (0, {duration}], got {until!r}")
        self._check_network(transport.network())
        self._started = True
        self._transport = transport
        self._until = float(until)
        self._end = self._until + self.scenario.wait_s
        for i, node in enumerate(self._starts):
            v = _Vehicle(i, node)
            v.id = transport.register(f"shuttle-{i}")
            self._vehicles.append(v)
            self._by_id[v.id] = v
        q = self._queue
        q.schedule(0.0, _P_START, self._begin)
        h_s = self.scenario.horizon_s
        for h in range(math.ceil(self._until / h_s)):
            q.schedule(h * h_s, _P_HORIZON, self._horizon, h)
        for c in self._field.customers:
            if c.time < self._until:
                q.schedule(c.time, _P_CUSTOMER, self._customer_arrives, c)
            else:
                # Outside the shortened episode: nobody serves them, so they walk.
                self._field.walk_customer(c)
        for k in range(1, int(self._until / _SAMPLE_S + 1e-9) + 1):
            q.schedule(k * _SAMPLE_S, _P_SAMPLE, self._sample)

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
        h_s = self.scenario.horizon_s
        field = self._field
        costs: list[float] = []
        for h, plan in enumerate(self._plans):
            t0 = h * h_s
            t1 = min(t0 + h_s, self._until)
            cost = 0.0
            for i, node_id in enumerate(self._node_ids):
                diff = field.customers_between(i, t0, t1) - plan.get(node_id, 0)
                cost += diff * diff
            costs.append(cost)
        counts = self._counts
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
            vehicle_s=_vehicle_seconds(self.trace, len(self._vehicles), self._end),
        )

    def _check_network(self, data: Json) -> None:
        nodes = {str(n["id"]) for n in data.get("nodes", [])}
        for node_id in self._node_ids:
            if node_id not in nodes:
                raise ValueError(f"transport: the dispatcher's network has no node {node_id!r}")
        links = {
            str(link.get("id") or f"{link.get('origin')}->{link.get('destination')}")
            for link in data.get("links", [])
        }
        for link_id in self._link_ids:
            if link_id not in links:
                raise ValueError(f"transport: the dispatcher's network has no link {link_id!r}")

    # -- episode-level events --------------------------------------------------------------

    def _begin(self) -> None:
        for v in self._vehicles:
            self._report(v)
        for v in self._vehicles:
            self._settle(v)
            self._queue.schedule(0.0, _P_ACT, self._ask_if_needed, v)

    def _horizon(self, h: int) -> None:
        transport = self._transport
        assert transport is not None
        if h > 0:
            self._report(self._vehicles[0], status=False)
        plan = transport.plan()
        vehicles: dict[str, int] = {}
        for node_id, count in (plan.get("vehicles") or {}).items():
            if str(node_id) not in self._node_set:
                raise ValueError(f"plan.vehicles: unknown node {node_id!r}")
            vehicles[str(node_id)] = int(count)
        self._plans.append(vehicles)
        self.trace.append((self._queue.now, "plan", -1, h, tuple(sorted(vehicles.items()))))
        self._handle_pushes()

    def _sample(self) -> None:
        transport = self._transport
        assert transport is not None
        t = self._queue.now
        estimate = {
            str(p["node"]): float(p["fraction_mean"]) * float(p["rate_mean"]) * 60.0
            for p in transport.node_posteriors()
        }
        true = self._rates_at(t)
        err = 0.0
        for i, node_id in enumerate(self._node_ids):
            if node_id not in estimate:
                raise ValueError(f"node_posteriors: no posterior for node {node_id!r}")
            err += (true[i] - estimate[node_id]) ** 2
        alpha0, beta0, fa, fb = self._stat_prior
        field = self._field
        err_s = 0.0
        for i in range(len(true)):
            cus, non = field.arrivals_until(i, t)
            rate = (alpha0[i] + cus + non) / (beta0[i] + t)
            frac = (fa + cus) / (fa + fb + cus + non)
            err_s += (true[i] - frac * rate * 60.0) ** 2
        self._mse_times.append(t)
        self._mse.append(err / len(true))
        self._stationary_mse.append(err_s / len(true))

    # -- customers -------------------------------------------------------------------------

    def _customer_arrives(self, c: Customer) -> None:
        self._waiting[c.node].append(c)
        for v in self._vehicles:
            if v.phase == _WAITING and v.node == c.node and not v.serving:
                obs = self._waiting_observation(v)
                v.phase = _TRANSIENT
                v.token += 1
                pickups = self._pick_up(v)
                self._report(v, node_observations=obs, pickups=pickups)
                self._continue(v)
                break
        if c.outcome == "waiting":
            self._queue.schedule(c.time + self.scenario.wait_s, _P_TIMEOUT, self._timeout, c)

    def _timeout(self, c: Customer) -> None:
        if c.outcome != "waiting":
            return
        self._waiting[c.node].remove(c)
        c.outcome = "walked"
        self._field.walk_customer(c)
        self.trace.append((self._queue.now, "walk", -1, c.index))

    def _pick_up(self, v: _Vehicle) -> list[Json]:
        """Serve the longest-waiting customer at the vehicle's node, if any."""
        queue = self._waiting[v.node]
        if not queue:
            return []
        c = queue.pop(0)
        c.outcome = "served"
        c.vehicle = v.index
        v.serving = True
        v.customer = c
        v.applied = None
        v.wait_node = None
        v.needs_order = False
        v.path = deque(self._route(v.node, c.destination))
        t = self._queue.now
        self.trace.append((t, "pickup", v.index, c.index))
        return [{"node": self._node_ids[v.node], "time": t}]

    # -- vehicles --------------------------------------------------------------------------

    def _route(self, origin: int, destination: int) -> tuple[int, ...]:
        key = (origin, destination)
        route = self._routes.get(key)
        if route is None:
            route = tuple(int(x) for x in self.network.route(origin, destination))
            self._routes[key] = route
        return route

    def _node_observation(self, node: int, start: float) -> list[Json]:
        """The observation of `node` over ``(start, now]``, clipped to its watermark."""
        t = self._queue.now
        start = max(start, self._observed_until[node])
        if t <= start:
            return []
        self._observed_until[node] = t
        return [
            {
                "node": self._node_ids[node],
                "non_customers": self._field.node_count(node, start, t),
                "window_s": t - start,
                "time": t,
            }
        ]

    def _waiting_observation(self, v: _Vehicle) -> list[Json]:
        return self._node_observation(v.node, v.obs_start)

    def _arrive(self, v: _Vehicle) -> None:
        t = self._queue.now
        link = v.link
        node = self._dest[link]
        v.node = node
        v.phase = _TRANSIENT
        self._counts["link_traversals"] += 1
        link_counts = [
            {
                "link": self._link_ids[link],
                "pedestrians": self._field.link_count(link, v.link_start, t),
                "window_s": t - v.link_start,
                "time": t,
            }
        ]
        dropoffs: list[Json] = []
        if v.serving and not v.path:
            customer = v.customer
            assert customer is not None
            v.serving = False
            v.customer = None
            v.needs_order = True
            self._counts["dropoffs"] += 1
            self.trace.append((t, "dropoff", v.index, customer.index))
            dropoffs.append({"node": self._node_ids[node], "time": t})
        observations: list[Json] = []
        pickups: list[Json] = []
        if not v.serving:
            # Free here: hailable by every customer still waiting, who arrived in the last wait_s.
            # A free vehicle waiting here has watched since its last report: the passer's
            # window reaches back to it, so no time between the two goes unreported.
            start = t - self.scenario.wait_s
            for u in self._vehicles:
                if u.phase == _WAITING and u.node == node and not u.serving:
                    start = min(start, u.obs_start)
            observations = self._node_observation(node, start)
            pickups = self._pick_up(v)
            if not pickups and not v.path and v.wait_node is None:
                v.needs_order = True
        self._report(
            v,
            link_counts=link_counts,
            node_observations=observations,
            pickups=pickups,
            dropoffs=dropoffs,
        )
        self._continue(v)

    def _watched_links(self, v: _Vehicle) -> list[Json]:
        """Stationary link counts of a waiting vehicle (``waiting_link_counts`` only)."""
        t = self._queue.now
        if not self.waiting_link_counts or t <= v.obs_start:
            return []
        return [
            {
                "link": self._link_ids[link],
                "pedestrians": self._field.link_count(link, v.obs_start, t),
                "window_s": t - v.obs_start,
                "time": t,
            }
            for link in self._out_links[v.node]
        ]

    def _heartbeat(self, v: _Vehicle, token: int) -> None:
        if token != v.token:
            return
        obs = self._waiting_observation(v)
        links = self._watched_links(v)
        v.obs_start = self._queue.now
        self._queue.schedule(v.obs_start + _HEARTBEAT_S, _P_VEHICLE, self._heartbeat, v, token)
        self._report(v, node_observations=obs, link_counts=links)

    def _depart(self, v: _Vehicle, token: int) -> None:
        if token != v.token or v.phase != _WAITING:
            return
        obs = self._waiting_observation(v)
        links = self._watched_links(v)
        v.phase = _TRANSIENT
        v.token += 1
        if obs or links:
            self._report(v, node_observations=obs, link_counts=links)
        self._continue(v)

    def _idle_status(self, v: _Vehicle, token: int) -> None:
        if token == v.token and v.phase == _WAITING:
            self._report(v)

    def _ask_if_needed(self, v: _Vehicle) -> None:
        if v.needs_order and v.phase == _WAITING:
            self._ask(v)

    def _continue(self, v: _Vehicle) -> None:
        """Next step of a vehicle at a node that has just reported."""
        if not v.serving and v.needs_order:
            self._ask(v)
        self._settle(v)

    def _settle(self, v: _Vehicle) -> None:
        if v.path:
            link = v.path.popleft()
            if self._origin[link] != v.node:
                raise AssertionError(f"vehicle {v.index}: link {link} does not start at {v.node}")
            v.link = link
            v.link_start = t = self._queue.now
            v.phase = _DRIVING
            v.token += 1
            self.trace.append((t, "link", v.index, link))
            self._queue.schedule(t + self._time[link], _P_VEHICLE, self._arrive, v)
        else:
            v.phase = _WAITING
            v.obs_start = t = self._queue.now
            v.token += 1
            self._queue.schedule(t + _HEARTBEAT_S, _P_VEHICLE, self._heartbeat, v, v.token)

    def _ask(self, v: _Vehicle) -> None:
        transport = self._transport
        assert transport is not None
        v.needs_order = False
        self._counts["assignment_requests"] += 1
        order = transport.assignment(v.id)
        self._receive(v, order)
        self._handle_pushes()

    # -- orders ----------------------------------------------------------------------------

    def _handle_pushes(self) -> None:
        transport = self._transport
        assert transport is not None
        for order in transport.pushed():
            v = self._by_id.get(str(order.get("vehicle_id")))
            if v is not None:
                self._receive(v, order)

    def _receive(self, v: _Vehicle, order: Json) -> None:
        version = order.get("version")
        if version == v.applied or v.serving:
            return
        kind = order.get("kind")
        if kind not in _ORDER_KINDS:
            raise ValueError(f"assignment.kind: unknown kind {kind!r} for vehicle {v.id!r}")
        net = self.network
        anchor = self._dest[v.link] if v.phase == _DRIVING else v.node
        path: list[int] = []
        wait_node: int | None = anchor
        if kind == "wait":
            node = order.get("node")
            if node is None:
                raise ValueError(f"assignment.node: a wait order of {v.id!r} has no node")
            wait_node = net.node_index(str(node))
            path.extend(self._route(anchor, wait_node))
        elif kind == "route":
            links = [net.link_index(str(x)) for x in order.get("route") or []]
            if v.phase == _DRIVING and links and links[0] == v.link:
                links = links[1:]
            here = anchor
            for link in links:
                if self._origin[link] != here:
                    path.extend(self._route(here, self._origin[link]))
                path.append(link)
                here = self._dest[link]
            wait_node = None
        v.applied = version
        v.needs_order = False
        v.path = deque(path)
        v.wait_node = wait_node
        self._counts["assignments_applied"] += 1
        t = self._queue.now
        self.trace.append((t, "order", v.index, kind, version))
        if v.phase == _WAITING:
            if path:
                v.token += 1
                self._queue.schedule(t, _P_ACT, self._depart, v, v.token)
            elif kind == "idle":
                self._queue.schedule(t, _P_ACT, self._idle_status, v, v.token)

    def _report(
        self,
        v: _Vehicle,
        *,
        link_counts: list[Json] | None = None,
        node_observations: list[Json] | None = None,
        pickups: list[Json] | None = None,
        dropoffs: list[Json] | None = None,
        status: bool = True,
    ) -> None:
        transport = self._transport
        assert transport is not None
        t = self._queue.now
        v.seq += 1
        batch: Json = {
            "seq": v.seq,
            "event_time": t,
            "link_counts": link_counts or [],
            "node_observations": node_observations or [],
            "pickups": pickups or [],
            "dropoffs": dropoffs or [],
        }
        if status:
            node = v.node
            batch["status"] = {
                "node": self._node_ids[node],
                "state": "serving" if v.serving else "free",
                "x": self._x[node],
                "y": self._y[node],
                "time": t,
            }
        self._counts["reports"] += 1
        self.trace.append((t, "report", v.index, v.seq))
        transport.report(v.id, batch)
        self._handle_pushes()
