"""What an episode measured: :class:`EpisodeResult`, and the fleet's time per activity."""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import asdict, dataclass
from typing import Any, Final

__all__ = ["ACTIVITIES", "EpisodeResult", "vehicle_seconds"]

ACTIVITIES: Final = ("waiting", "exploring", "serving", "idle")
"""The keys of :attr:`EpisodeResult.vehicle_s`, in order."""

_ORDER_ACTIVITY: Final = {"wait": "waiting", "route": "exploring"}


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
        (:meth:`sim_client.world.World.true_customer_rates` with ``at=`` the sample time;
        constant without a time-varying profile) and the dispatcher's estimate
        ``fraction_mean * rate_mean * 60``.
    stationary_mse : tuple of float
        The same for the stationary counter
        (:class:`~sim_client.world._estimation.StationaryCounter`), against the same true
        rates.
    reports, link_traversals, assignments_applied, assignment_requests, dropoffs : int
        Batches sent, links driven to their end, orders applied, ``assignment()`` calls and
        drop-offs.
    vehicle_s : dict of str to float
        Vehicle-seconds per activity, summed over the vehicles from 0 to the episode's end
        (:attr:`sim_client.world.World.end_time`), with exactly the keys ``"waiting"``,
        ``"exploring"``, ``"serving"`` and ``"idle"``; they add up to
        ``n_vehicles * end_time``.  A vehicle's activity at time ``t`` is set by the last of
        its :attr:`sim_client.world.World.trace` events of kind ``"order"``, ``"pickup"`` or
        ``"dropoff"`` at or before ``t`` (in trace order):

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


def vehicle_seconds(
    trace: Sequence[tuple[Any, ...]], n_vehicles: int, end: float
) -> dict[str, float]:
    """Vehicle-seconds per activity during ``[0, end]``, as :attr:`EpisodeResult.vehicle_s` says.

    Parameters
    ----------
    trace : sequence of tuple
        :attr:`sim_client.world.World.trace` events ``(time, kind, vehicle, details...)``;
        only kinds ``"order"`` (details: the order's kind first), ``"pickup"`` and
        ``"dropoff"`` count.
    n_vehicles : int
        Vehicles ``0 .. n_vehicles - 1``.
    end : float
        The episode's end.

    Returns
    -------
    dict of str to float
        Exactly the keys of :data:`ACTIVITIES`, in that order.

    Examples
    --------
    >>> vehicle_seconds([(10.0, "order", 0, "wait", 1), (30.0, "pickup", 0, 7)], 2, 100.0)
    {'waiting': 20.0, 'exploring': 0.0, 'serving': 70.0, 'idle': 110.0}
    """
    totals = dict.fromkeys(ACTIVITIES, 0.0)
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
