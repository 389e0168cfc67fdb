"""A batch resolved against a network: what it adds to the sufficient statistics.

Pure: used both when a batch is accepted and when the statistics are rebuilt from the log, so
the two cannot disagree.  Node observations are the one part that depends on what was counted
before: :func:`resolve` lists their windows, and :func:`count_node_windows` counts them against
the nodes' watermarks (:mod:`app.observations.windows`) before the delta is stored.
"""

from __future__ import annotations

import math
from collections import Counter
from collections.abc import Mapping

from app.engine import Network
from app.errors import Invalid
from app.observations.forgetting import Forgetting, add_terms
from app.observations.schemas import BatchCreate
from app.observations.windows import count_windows
from app.store.delta import Delta, NodeWindow
from app.vocabulary import VehicleState

__all__ = ["count_node_windows", "resolve"]


# Field names of bad items are only formatted when an item is bad: the valid path of a large
# batch should not build two strings per item.


def _node(net: Network, node_id: str, part: str, i: int | None) -> int:
    try:
        return net.node_index(node_id)
    except ValueError:
        where = f"{part}.node" if i is None else f"{part}[{i}].node"
        raise Invalid(f"{where}: unknown node {node_id!r}", field=where) from None


def _link(net: Network, link_id: str, i: int) -> int:
    try:
        return net.link_index(link_id)
    except ValueError:
        where = f"link_counts[{i}].link"
        raise Invalid(f"{where}: unknown link {link_id!r}", field=where) from None


def _time(value: float, event_time: float, part: str, i: int | None) -> None:
    if value > event_time:
        where = f"{part}.time" if i is None else f"{part}[{i}].time"
        raise Invalid(
            f"{where} = {value} is after the batch's event_time {event_time}", field=where
        )


def resolve(
    batch: BatchCreate, net: Network, horizon_s: float, forgetting: Forgetting | None = None
) -> Delta:
    """The statistics increments of `batch` on `net`, or `Invalid` naming the bad field.

    With `forgetting`, also the weighted increments of its link counts and pickups (its node
    windows' come with :func:`count_node_windows`).
    """
    d = Delta()
    event_time = batch.event_time
    # The two large parts, link counts and node observations, are resolved in plain loops
    # over local names: they are most of a batch, and a call per item would double their cost.
    link_index = net.link_index
    pedestrians: dict[int, int] = {}
    window_us: dict[int, int] = {}
    link_times = d.link_times
    for i, lc in enumerate(batch.link_counts):
        try:
            link = link_index(lc.link)
        except ValueError:
            _link(net, lc.link, i)
            raise
        time = lc.time
        if time > event_time:
            _time(time, event_time, "link_counts", i)
        pedestrians[link] = pedestrians.get(link, 0) + lc.pedestrians
        # At least 1 us: a window is positive.
        window_us[link] = window_us.get(link, 0) + (round(lc.window_s * 1e6) or 1)
        link_times.append((time, i, link))
    d.link_pedestrians.update(pedestrians)
    d.link_window_us.update(window_us)
    last = d.link_last_us
    for time, _, link in link_times:
        us = round(time * 1e6)
        if us > last.get(link, -1):
            last[link] = us
    if forgetting is not None and batch.link_counts:
        items = [(link, lc) for (_, _, link), lc in zip(link_times, batch.link_counts, strict=True)]
        add_terms(
            d.decay, forgetting, "pedestrians", ((i, lc.pedestrians, lc.time) for i, lc in items)
        )
        add_terms(
            d.decay,
            forgetting,
            "window_us",
            ((i, round(lc.window_s * 1e6) or 1, lc.time) for i, lc in items),
        )
    if batch.node_observations:
        node_index = net.node_index
        windows: list[NodeWindow] = []
        times: list[float] = []
        for i, no in enumerate(batch.node_observations):
            try:
                node = node_index(no.node)
            except ValueError:
                _node(net, no.node, "node_observations", i)
                raise
            time = no.time
            if time > event_time:
                _time(time, event_time, "node_observations", i)
            end = round(time * 1e6)
            # At least 1 us, as link windows.
            windows.append((node, end - (round(no.window_s * 1e6) or 1), end, no.non_customers))
            times.append(time)
        if times != sorted(times):  # usually listed in time order already
            # By time, then position: the sort is stable.
            windows = [windows[i] for i in sorted(range(len(times)), key=times.__getitem__)]
        d.node_windows = windows
    events: list[tuple[float, int, int, VehicleState, float | None, float | None]] = []
    for i, pu in enumerate(batch.pickups):
        node = _node(net, pu.node, "pickups", i)
        _time(pu.time, event_time, "pickups", i)
        d.node_customers[node] += 1
        d.hails[(node, math.floor(pu.time / horizon_s))] += 1
        if forgetting is not None:
            add_terms(d.decay, forgetting, "customers", ((node, 1, pu.time),))
        events.append((pu.time, 0, node, "serving", None, None))
    for i, do in enumerate(batch.dropoffs):
        node = _node(net, do.node, "dropoffs", i)
        _time(do.time, event_time, "dropoffs", i)
        events.append((do.time, 1, node, "free", None, None))
    if batch.status is not None:
        st = batch.status
        node = _node(net, st.node, "status", None)
        _time(st.time, event_time, "status", None)
        events.append((st.time, 2, node, st.state, st.x, st.y))
    if events:
        d.state = max(events, key=lambda e: (e[0], e[1]))
    d.observations = (
        len(batch.link_counts)
        + len(batch.node_observations)
        + len(batch.pickups)
        + len(batch.dropoffs)
        + (batch.status is not None)
    )
    return d


def count_node_windows(
    delta: Delta, watermarks: Mapping[int, int], forgetting: Forgetting | None = None
) -> None:
    """Count the node windows of `delta` against the nodes' `watermarks` (0 if absent).

    Sets ``delta.node_non_customers`` (the clipped counts, zeros included),
    ``delta.node_window_us`` (the time watched that was not counted yet) and
    ``delta.node_observed_until`` (the new watermarks) by
    :func:`app.observations.windows.count_windows`; ingest calls it with the stored
    watermarks, the log replay with those of the batches replayed before.  With `forgetting`,
    what each window counted and watched is weighed by the window's end into ``delta.decay``.
    """
    each: list[int] | None = None if forgetting is None else []
    watched: list[int] = []
    counted, delta.node_observed_until = count_windows(
        delta.node_windows, watermarks, each=each, watched=watched
    )
    delta.node_non_customers = Counter(counted)
    delta.node_window_us = Counter()
    for w, us in zip(delta.node_windows, watched, strict=True):
        delta.node_window_us[w[0]] += us
    if forgetting is not None and each is not None:
        add_terms(
            delta.decay,
            forgetting,
            "non_customers",
            ((w[0], n, w[2] / 1e6) for w, n in zip(delta.node_windows, each, strict=True)),
        )
        add_terms(
            delta.decay,
            forgetting,
            "node_window_us",
            ((w[0], us, w[2] / 1e6) for w, us in zip(delta.node_windows, watched, strict=True)),
        )
