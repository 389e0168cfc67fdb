"""What the shuttles' sensors report, and the parts of the batch that carries it.

The parts
---------
A batch is the ``BatchCreate`` body of ``POST /v1/vehicles/{id}/observations``
(:mod:`app.observations.schemas`).  The builders here (:func:`link_count`,
:func:`node_observation`, :func:`pickup`, :func:`dropoff`, :func:`status`, :func:`batch`)
return its parts as the JSON objects the transports send, typed by the :class:`~typing.TypedDict`
of the same name: each has the fields of the API's schema (``LinkCount`` those of
``LinkCountIn``, ``Batch`` those of ``BatchCreate``, and so on) in the schema's order, which
the tests check against the schemas.  Plain dicts rather than the pydantic models: the
transports send JSON, the service validates each batch with the schema on receipt (in process
too), and building a batch as models and dumping it costs some 25 us against 1.5 us, a few
per cent of an in-process episode.

Sensors
-------
:class:`Sensors` reads the pedestrians of an episode
(:class:`~sim_client.world._pedestrians.PedestrianField`):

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
  - One count per node-instant: the sensors keep, per node, the end ``observed_until[n]`` of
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
* With ``waiting_link_counts``, a waiting vehicle also counts, for each link leaving its node,
  the pedestrians who entered it while the vehicle watched (window: the watched time).
"""

from __future__ import annotations

from typing import NotRequired, TypedDict

from app.engine import Network
from app.vocabulary import VehicleState
from sim_client.world._pedestrians import PedestrianField

__all__ = [
    "Batch",
    "Dropoff",
    "LinkCount",
    "NodeObservation",
    "Pickup",
    "Sensors",
    "Status",
    "batch",
    "dropoff",
    "link_count",
    "node_observation",
    "pickup",
    "status",
]


class LinkCount(TypedDict):
    """``LinkCountIn``: pedestrians who entered a link during the window ending at `time`."""

    link: str
    pedestrians: int
    window_s: float
    time: float


class NodeObservation(TypedDict):
    """``NodeObservationIn``: non-customers who arrived at a node in ``(time - window_s, time]``."""

    node: str
    non_customers: int
    window_s: float
    time: float


class Pickup(TypedDict):
    """``PickupIn``: a customer picked up."""

    node: str
    time: float


class Dropoff(TypedDict):
    """``DropoffIn``: a customer set down."""

    node: str
    time: float


class Status(TypedDict):
    """``StatusIn``: where the vehicle is and whether it is free."""

    node: str
    state: VehicleState
    x: NotRequired[float]
    y: NotRequired[float]
    time: float


class Batch(TypedDict):
    """``BatchCreate``: one report; the lists are always present, possibly empty."""

    seq: int
    event_time: float
    link_counts: list[LinkCount]
    node_observations: list[NodeObservation]
    pickups: list[Pickup]
    dropoffs: list[Dropoff]
    status: NotRequired[Status]


def link_count(link: str, pedestrians: int, window_s: float, time: float) -> LinkCount:
    """`pedestrians` entered link `link` in the `window_s` seconds to event time `time`."""
    return {"link": link, "pedestrians": pedestrians, "window_s": window_s, "time": time}


def node_observation(
    node: str, non_customers: int, window_s: float, time: float
) -> NodeObservation:
    """`non_customers` arrived at node `node` in the `window_s` seconds to event time `time`."""
    return {"node": node, "non_customers": non_customers, "window_s": window_s, "time": time}


def pickup(node: str, time: float) -> Pickup:
    """A pickup at node `node` at event time `time`."""
    return {"node": node, "time": time}


def dropoff(node: str, time: float) -> Dropoff:
    """A drop-off at node `node` at event time `time`."""
    return {"node": node, "time": time}


def status(
    node: str,
    state: VehicleState,
    time: float,
    *,
    x: float | None = None,
    y: float | None = None,
) -> Status:
    """A status report.

    Parameters
    ----------
    node : str
        Node id of the vehicle's position.
    state : app.vocabulary.VehicleState
        ``"free"`` or ``"serving"``.
    time : float
        Event time in seconds.
    x, y : float, optional
        The position's coordinates; both or neither.

    Returns
    -------
    Status
    """
    if x is None or y is None:
        return {"node": node, "state": state, "time": time}
    return {"node": node, "state": state, "x": x, "y": y, "time": time}


def batch(
    seq: int,
    event_time: float,
    *,
    link_counts: list[LinkCount] | None = None,
    node_observations: list[NodeObservation] | None = None,
    pickups: list[Pickup] | None = None,
    dropoffs: list[Dropoff] | None = None,
    status: Status | None = None,
) -> Batch:
    """A batch of the given parts (the lists it is given, not copies).

    Parameters
    ----------
    seq : int
        The vehicle's batch number, from 1.
    event_time : float
        When the batch was made, event time in seconds.
    link_counts, node_observations, pickups, dropoffs : list, optional
        The parts; empty when omitted.
    status : Status, optional
        The vehicle's status; a batch without one only advances the service's clock.

    Returns
    -------
    Batch

    Examples
    --------
    >>> batch(1, 5.0, pickups=[pickup("n1", 5.0)], status=status("n1", "serving", 5.0))
    ... # doctest: +NORMALIZE_WHITESPACE
    {'seq': 1, 'event_time': 5.0, 'link_counts': [], 'node_observations': [],
     'pickups': [{'node': 'n1', 'time': 5.0}], 'dropoffs': [],
     'status': {'node': 'n1', 'state': 'serving', 'time': 5.0}}
    """
    out: Batch = {
        "seq": seq,
        "event_time": event_time,
        "link_counts": link_counts or [],
        "node_observations": node_observations or [],
        "pickups": pickups or [],
        "dropoffs": dropoffs or [],
    }
    if status is not None:
        out["status"] = status
    return out


class Sensors:
    """The fleet's sensors over one episode's pedestrians (see the module notes).

    Parameters
    ----------
    network : app.engine.Network
    field : PedestrianField
        The episode's pedestrians.
    waiting_link_counts : bool, default False
        Whether :meth:`watched_links` reports anything.

    Examples
    --------
    >>> from sim_client.world import paper_campus_scenario
    >>> sc = paper_campus_scenario()
    >>> net = sc.network()
    >>> field = PedestrianField(net, (), duration_s=60.0, wait_s=60.0, rngs=())
    >>> sensors = Sensors(net, field)
    >>> sensors.node_window(0, 0.0, 30.0)
    [{'node': 'n00', 'non_customers': 0, 'window_s': 30.0, 'time': 30.0}]
    >>> sensors.node_window(0, 10.0, 30.0)  # (10, 30] was counted already
    []
    """

    def __init__(
        self, network: Network, field: PedestrianField, *, waiting_link_counts: bool = False
    ) -> None:
        self.field = field
        self.waiting_link_counts = waiting_link_counts
        self._node_ids = network.node_ids
        self._link_ids = network.link_ids
        self._x: list[float] = network.xy[:, 0].tolist()
        self._y: list[float] = network.xy[:, 1].tolist()
        self._out_links: list[list[int]] = [
            network.out_links(n).tolist() for n in range(network.n_nodes)
        ]
        self.observed_until = [0.0] * network.n_nodes
        """Per node index, the end of the latest node-observation window reported."""

    def traversal(self, link: int, start: float, t: float) -> LinkCount:
        """The link count of a traversal of `link` during ``[start, t]``."""
        return link_count(self._link_ids[link], self.field.link_count(link, start, t), t - start, t)

    def node_window(self, node: int, start: float, t: float) -> list[NodeObservation]:
        """The observation of `node` over ``(start, t]``, clipped to its watermark.

        Returns
        -------
        list of NodeObservation
            One observation, or none if the clipped window is empty; the watermark moves to
            `t` when there is one.
        """
        start = max(start, self.observed_until[node])
        if t <= start:
            return []
        self.observed_until[node] = t
        return [
            node_observation(
                self._node_ids[node], self.field.node_count(node, start, t), t - start, t
            )
        ]

    def watched_links(self, node: int, start: float, t: float) -> list[LinkCount]:
        """A stationary observer's link counts at `node` over ``(start, t]``.

        Returns
        -------
        list of LinkCount
            One per link leaving `node`; none without ``waiting_link_counts`` or when the
            window is empty.
        """
        if not self.waiting_link_counts or t <= start:
            return []
        return [self.traversal(link, start, t) for link in self._out_links[node]]

    def status(self, node: int, serving: bool, t: float) -> Status:
        """The status of a vehicle at `node`, with the node's coordinates."""
        return status(
            self._node_ids[node],
            "serving" if serving else "free",
            t,
            x=self._x[node],
            y=self._y[node],
        )

    def pickup(self, node: int, t: float) -> Pickup:
        """A pickup at `node`."""
        return pickup(self._node_ids[node], t)

    def dropoff(self, node: int, t: float) -> Dropoff:
        """A drop-off at `node`."""
        return dropoff(self._node_ids[node], t)
