"""The shuttles of one episode, acting on their events and reporting to the dispatcher.

A :class:`Fleet` plays the protocol below on an :class:`~sim_client.world._events.EventQueue`
against a :class:`~sim_client.transport.Transport`; the world schedules the episode around it
(:mod:`sim_client.world._world`).  The vehicles' states are
:class:`~sim_client.world._vehicle.Vehicle`, their readings come from
:class:`~sim_client.world._sensors.Sensors`, and their orders are read by
:class:`~sim_client.world._orders.Navigator`.

The fleet's protocol
--------------------
* ``t = 0`` (:meth:`Fleet.begin`): every vehicle, registered at a distinct start node, reports
  its status (free); then each settles (drives, or waits) and, still without an order after
  the first plan, asks for one.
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
  mid-link finishes the link first.  How each kind of order is driven is in
  :mod:`sim_client.world._orders`; a vehicle given ``idle`` reports its status anew and asks
  again, then, while still idle, after each of its status reports.
* :meth:`Fleet.advance_clock` sends the empty batches of vehicles 0 and 1, which move the
  dispatcher's event-time clock (the world's horizon starts).

Customers wait during ``[t_a, t_a + wait_s)``: a free vehicle waiting at the node when they
arrive serves them at once (the lowest-index one), and otherwise the first free vehicle to
arrive at or pass through the node in that interval serves the longest-waiting customer
there.  Serving drives the fastest vehicle route to the customer's destination (the last node
of their route); the drop-off makes the vehicle free at that node.
"""

from __future__ import annotations

from collections.abc import Sequence
from typing import Any, Final, cast

from app.engine import Network
from sim_client.transport import Transport
from sim_client.world._events import EventQueue
from sim_client.world._orders import Navigator
from sim_client.world._pedestrians import Customer, PedestrianField
from sim_client.world._sensors import (
    Dropoff,
    LinkCount,
    NodeObservation,
    Pickup,
    Sensors,
    batch,
)
from sim_client.world._vehicle import Vehicle

__all__ = [
    "P_ACT",
    "P_CUSTOMER",
    "P_HORIZON",
    "P_SAMPLE",
    "P_START",
    "P_TIMEOUT",
    "P_VEHICLE",
    "Fleet",
]

Json = dict[str, Any]

# Priorities of an episode's simultaneous events, the fleet's and the world's: lower runs first.
P_TIMEOUT: Final = 0
P_START: Final = 1
P_HORIZON: Final = 2
P_CUSTOMER: Final = 3
P_VEHICLE: Final = 4
P_ACT: Final = 5
P_SAMPLE: Final = 9

_HEARTBEAT_S: Final = 60.0


class Fleet:
    """The shuttles of one episode (see the module notes); registers them on creation.

    Parameters
    ----------
    transport : Transport
        The dispatcher.
    queue : EventQueue
        The episode's events; the fleet schedules its own on it.
    network : app.engine.Network
    field : PedestrianField
        The episode's pedestrians.
    starts : sequence of int
        Start node index of each vehicle; vehicle ``i`` registers as ``shuttle-i``.
    wait_s : float
        How long a customer waits.
    trace : list
        Where the fleet's events are appended, ``(time, kind, vehicle index or -1,
        details...)`` (see :attr:`sim_client.world.World.trace`).
    waiting_link_counts : bool, default False
        As :class:`~sim_client.world._sensors.Sensors` takes it.

    Attributes
    ----------
    vehicles : list of Vehicle
        In registration order.
    counts : dict of str to int
        ``reports``, ``link_traversals``, ``assignments_applied``, ``assignment_requests``
        and ``dropoffs`` so far.
    """

    def __init__(
        self,
        transport: Transport,
        queue: EventQueue,
        *,
        network: Network,
        field: PedestrianField,
        starts: Sequence[int],
        wait_s: float,
        trace: list[tuple[Any, ...]],
        waiting_link_counts: bool = False,
    ) -> None:
        self._transport = transport
        self._queue = queue
        self._field = field
        self._wait_s = wait_s
        self._trace = trace
        self._sensors = Sensors(network, field, waiting_link_counts=waiting_link_counts)
        self._navigator = Navigator(network)
        self._origin: list[int] = network.link_origin.tolist()
        self._dest: list[int] = network.link_destination.tolist()
        self._time: list[float] = network.link_time.tolist()
        self._waiting: list[list[Customer]] = [[] for _ in range(network.n_nodes)]
        self.counts = {
            "reports": 0,
            "link_traversals": 0,
            "assignments_applied": 0,
            "assignment_requests": 0,
            "dropoffs": 0,
        }
        self.vehicles = [
            Vehicle(i, node, transport.register(f"shuttle-{i}")) for i, node in enumerate(starts)
        ]
        self._by_id = {v.id: v for v in self.vehicles}

    # -- what the world calls ----------------------------------------------------------------

    def begin(self) -> None:
        """``t = 0``: every vehicle reports, settles, and asks for an order if it has none."""
        for v in self.vehicles:
            self._report(v)
        for v in self.vehicles:
            self._settle(v)
            self._queue.schedule(0.0, P_ACT, self._ask_if_needed, v)

    def advance_clock(self) -> None:
        """The empty batches of vehicles 0 and 1, which move the dispatcher's event-time clock
        to now: it is the second-latest of the vehicles' latest event times (a one-shuttle
        fleet's own), and no vehicle has reported a later one."""
        for v in self.vehicles[:2]:
            self._report(v, with_status=False)

    def customer_arrives(self, c: Customer) -> None:
        """`c` starts waiting at their node, served at once by a vehicle waiting there."""
        self._waiting[c.node].append(c)
        for v in self.vehicles:
            if v.hailable_at(c.node):
                obs = self._waiting_observation(v)
                v.leave()
                pickups = self._pick_up(v)
                self._report(v, node_observations=obs, pickups=pickups)
                self._continue(v)
                break
        if c.outcome == "waiting":
            self._queue.schedule(c.time + self._wait_s, P_TIMEOUT, self._timeout, c)

    def handle_pushes(self) -> None:
        """Apply every assignment pushed since the last call."""
        for order in self._transport.pushed():
            v = self._by_id.get(str(order.get("vehicle_id")))
            if v is not None:
                self._receive(v, order)

    # -- customers -------------------------------------------------------------------------

    def _timeout(self, c: Customer) -> None:
        if c.outcome != "waiting":
            return
        self._waiting[c.node].remove(c)
        c.outcome = "walked"
        self._field.walk_customer(c)
        self._trace.append((self._queue.now, "walk", -1, c.index))

    def _pick_up(self, v: Vehicle) -> list[Pickup]:
        """Serve the longest-waiting customer at the vehicle's node, if any."""
        queue = self._waiting[v.node]
        if not queue:
            return []
        c = queue.pop(0)
        c.outcome = "served"
        c.vehicle = v.index
        v.board(c, self._navigator.route(v.node, c.destination))
        t = self._queue.now
        self._trace.append((t, "pickup", v.index, c.index))
        return [self._sensors.pickup(v.node, t)]

    # -- vehicles --------------------------------------------------------------------------

    def _waiting_observation(self, v: Vehicle) -> list[NodeObservation]:
        return self._sensors.node_window(v.node, v.obs_start, self._queue.now)

    def _watched_links(self, v: Vehicle) -> list[LinkCount]:
        return self._sensors.watched_links(v.node, v.obs_start, self._queue.now)

    def _arrive(self, v: Vehicle) -> None:
        t = self._queue.now
        sensors = self._sensors
        link_counts = [sensors.traversal(v.link, v.link_start, t)]
        node = v.arrive()
        self.counts["link_traversals"] += 1
        dropoffs: list[Dropoff] = []
        if v.serving and not v.path:
            customer = v.drop_off()
            self.counts["dropoffs"] += 1
            self._trace.append((t, "dropoff", v.index, customer.index))
            dropoffs.append(sensors.dropoff(node, t))
        observations: list[NodeObservation] = []
        pickups: list[Pickup] = []
        if not v.serving:
            # Free here: hailable by every customer still waiting, who arrived in the last wait_s.
            # A free vehicle waiting here has watched since its last report: the passer's
            # window reaches back to it, so no time between the two goes unreported.
            start = t - self._wait_s
            for u in self.vehicles:
                if u.hailable_at(node):
                    start = min(start, u.obs_start)
            observations = sensors.node_window(node, start, t)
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

    def _heartbeat(self, v: Vehicle, generation: int) -> None:
        if not v.is_current(generation):
            return
        obs = self._waiting_observation(v)
        links = self._watched_links(v)
        v.obs_start = self._queue.now
        self._queue.schedule(v.obs_start + _HEARTBEAT_S, P_VEHICLE, self._heartbeat, v, generation)
        self._report(v, node_observations=obs, link_counts=links)
        if v.needs_order and not v.serving:  # still idle: the service may place it now
            self._ask(v)

    def _depart(self, v: Vehicle, generation: int) -> None:
        if not v.is_current(generation) or not v.waiting:
            return
        obs = self._waiting_observation(v)
        links = self._watched_links(v)
        v.leave()
        if obs or links:
            self._report(v, node_observations=obs, link_counts=links)
        self._continue(v)

    def _idle_status(self, v: Vehicle, generation: int) -> None:
        if v.is_current(generation) and v.waiting:
            self._report(v)
            # The service can place the vehicle now: ask rather than wait for a push, which
            # over a network may come after the world has moved on (or never, in a short run).
            if v.is_current(generation) and v.waiting and not v.serving:
                self._ask(v)

    def _ask_if_needed(self, v: Vehicle) -> None:
        if v.needs_order and v.waiting:
            self._ask(v)

    def _continue(self, v: Vehicle) -> None:
        """Next step of a vehicle at a node that has just reported."""
        if not v.serving and v.needs_order:
            self._ask(v)
        self._settle(v)

    def _settle(self, v: Vehicle) -> None:
        t = self._queue.now
        link = v.next_link()
        if link is not None:
            if self._origin[link] != v.node:
                raise AssertionError(f"vehicle {v.index}: link {link} does not start at {v.node}")
            v.drive(link, self._dest[link], t)
            self._trace.append((t, "link", v.index, link))
            self._queue.schedule(t + self._time[link], P_VEHICLE, self._arrive, v)
        else:
            generation = v.wait(t)
            self._queue.schedule(t + _HEARTBEAT_S, P_VEHICLE, self._heartbeat, v, generation)

    def _ask(self, v: Vehicle) -> None:
        v.needs_order = False
        self.counts["assignment_requests"] += 1
        order = self._transport.assignment(v.id)
        self._receive(v, order)
        self.handle_pushes()

    # -- orders and reports ------------------------------------------------------------------

    def _receive(self, v: Vehicle, order: Json) -> None:
        version = order.get("version")
        if version == v.applied or v.serving:
            return
        on_link = v.link if v.driving else None
        plan = self._navigator.itinerary(order, anchor=v.anchor(), on_link=on_link, vehicle=v.id)
        v.follow(version, plan.path, plan.wait_node)
        self.counts["assignments_applied"] += 1
        t = self._queue.now
        self._trace.append((t, "order", v.index, plan.kind, version))
        if v.waiting:
            if plan.path:
                self._queue.schedule(t, P_ACT, self._depart, v, v.cancel_pending())
            elif plan.kind == "idle":
                self._queue.schedule(t, P_ACT, self._idle_status, v, v.generation)
        if plan.kind == "idle":
            v.needs_order = True  # asked for again after its next status

    def _report(
        self,
        v: Vehicle,
        *,
        link_counts: list[LinkCount] | None = None,
        node_observations: list[NodeObservation] | None = None,
        pickups: list[Pickup] | None = None,
        dropoffs: list[Dropoff] | None = None,
        with_status: bool = True,
    ) -> None:
        t = self._queue.now
        seq = v.next_seq()
        body = batch(
            seq,
            t,
            link_counts=link_counts,
            node_observations=node_observations,
            pickups=pickups,
            dropoffs=dropoffs,
            status=self._sensors.status(v.node, v.serving, t) if with_status else None,
        )
        self.counts["reports"] += 1
        self._trace.append((t, "report", v.index, seq))
        self._transport.report(v.id, cast(Json, body))
        self.handle_pushes()
