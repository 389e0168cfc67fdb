"""Node-observation windows merged against a node's watermark: each pedestrian counts once.

A node observation says how many non-customers arrived at a node during its window
``(time - window_s, time]``.  Two shuttles at one node at the same time see the same
pedestrians, so their windows cannot simply be added.  Every node keeps a *watermark*, the
latest end of any window counted there (integer microseconds, 0 at first: the origin of the
fleet's clock), and a window counts only its part after the watermark:

* after the watermark: counted whole;
* ending at or before it: nothing (its time was counted already);
* straddling it: its non-customers in proportion to its new part, ``round(n * new / total)``
  (half to even, in exact integer arithmetic),

and the watermark becomes ``max(watermark, end)``.  The functions here are pure: ingest and
the log replay of ``hailfleet db rebuild`` both count with them, so the two cannot disagree.
"""

from __future__ import annotations

from collections.abc import Iterable, Mapping

from app.store.delta import NodeWindow

__all__ = ["NodeWindow", "clip_window", "count_windows"]

# (node index, start us, end us, non-customers): a window ``(start, end]`` at a node.


def clip_window(
    non_customers: int, start_us: int, end_us: int, watermark_us: int
) -> tuple[int, int]:
    """The part of a node-observation window not counted yet, against the node's watermark.

    Parameters
    ----------
    non_customers
        The pedestrians the window reported (``>= 0``).
    start_us, end_us
        The window ``(start_us, end_us]``, in microseconds (``start_us < end_us``).
    watermark_us
        The node's watermark: the latest end of a window counted there (0 if none).

    Returns
    -------
    counted : int
        What the window adds to the node's non-customers: all of them if the window lies
        after the watermark, none if it ends at or before it, else
        ``round(non_customers * (end_us - watermark_us) / (end_us - start_us))``, rounded half
        to even like Python's ``round`` but exactly (never more than `non_customers`).
    watermark_us : int
        The node's new watermark, ``max(watermark_us, end_us)``.

    Examples
    --------
    >>> clip_window(6, 0, 30_000_000, 0)  # after the watermark: counted whole
    (6, 30000000)
    >>> clip_window(6, 0, 30_000_000, 30_000_000)  # the same window again: counted already
    (0, 30000000)
    >>> clip_window(6, 10_000_000, 40_000_000, 30_000_000)  # its last third is new
    (2, 40000000)
    >>> clip_window(3, 0, 40, 30)  # 3 * 10 / 40 = 0.75
    (1, 40)
    >>> clip_window(1, 0, 40, 20)  # 0.5: half to even
    (0, 40)
    """
    if end_us <= start_us:
        raise ValueError(f"a window ends after it starts, got ({start_us}, {end_us}]")
    if end_us <= watermark_us:
        return 0, watermark_us
    if start_us >= watermark_us:
        return non_customers, end_us
    total = end_us - start_us
    counted, rest = divmod(non_customers * (end_us - watermark_us), total)
    if 2 * rest > total or (2 * rest == total and counted % 2):
        counted += 1
    return counted, end_us


def count_windows(
    windows: Iterable[NodeWindow],
    watermarks: Mapping[int, int],
    *,
    each: list[int] | None = None,
    watched: list[int] | None = None,
) -> tuple[dict[int, int], dict[int, int]]:
    """Count `windows`, in the order given, against the nodes' `watermarks`.

    Parameters
    ----------
    windows
        ``(node, start_us, end_us, non_customers)`` in the order they are applied: a batch's
        windows by time, then position (see :func:`app.observations.delta.resolve`); batches
        in the order of the log.
    watermarks
        The watermark of each node before these windows (a node not in it: 0).
    each
        If given, what each window counted is appended to it, in the order of `windows` (a
        forgetting service weighs each by its own time).
    watched
        If given, the time each window watched that was not counted yet (its part after the
        watermark, us) is appended to it, in the order of `windows`: the exposure of the
        pedestrians it counted, which the node's pedestrian rate is learned from.

    Returns
    -------
    counted : dict[int, int]
        The non-customers to add per node (every node of `windows`, zeros included).
    watermarks : dict[int, int]
        The new watermark of every node of `windows`.

    Examples
    --------
    Two shuttles waiting at node 4 report the same 30 s, a third arrives 10 s later:

    >>> w = [(4, 0, 30_000_000, 5), (4, 0, 30_000_000, 5), (4, 10_000_000, 40_000_000, 6)]
    >>> count_windows(w, {})
    ({4: 7}, {4: 40000000})
    >>> count_windows(w, {4: 40_000_000})  # all counted already
    ({4: 0}, {4: 40000000})
    >>> seen = []
    >>> _ = count_windows(w, {}, watched=seen)
    >>> seen  # 30 s, nothing new, then the third window's last 10 s
    [30000000, 0, 10000000]
    """
    counted: dict[int, int] = {}
    marks: dict[int, int] = {}
    for node, start, end, n in windows:
        mark = marks[node] if node in marks else watermarks.get(node, 0)
        add, marks[node] = clip_window(n, start, end, mark)
        counted[node] = counted.get(node, 0) + add
        if each is not None:
            each.append(add)
        if watched is not None:
            watched.append(max(0, end - max(start, mark)))
    return counted, marks
