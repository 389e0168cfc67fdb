"""A reference for node-observation counting, written apart from the service's code.

Each node's watermark is the latest end of the windows counted there (0 at first); a window
counts the share of its non-customers that falls after it (exact fractions, rounded half to
even), windows of a batch by time then position, batches in log order.  The expected
statistics of a database are its log replayed with this, in batch id order.
"""

from __future__ import annotations

import json
from collections import Counter
from collections.abc import Iterable
from fractions import Fraction
from typing import Any

from sqlalchemy import create_engine, select

from app.engine import Network
from app.models import Batch, NetworkRecord, NodeStat
from tests.e2e.server import Totals

Window = tuple[str, int, int, int]  # node, start us, end us, non-customers


def windows_of(body: dict[str, Any]) -> list[Window]:
    """The node windows of a batch body, in the order they are applied."""
    items = sorted(
        enumerate(body.get("node_observations", [])), key=lambda item: (item[1]["time"], item[0])
    )
    out = []
    for _i, no in items:
        end = round(no["time"] * 1e6)
        length = max(1, round(no["window_s"] * 1e6))
        out.append((no["node"], end - length, end, no["non_customers"]))
    return out


def new_share(start: int, end: int, watermark: int) -> Fraction:
    """The fraction of ``(start, end]`` after `watermark`, from the interval difference."""
    lo, hi = max(start, watermark), end
    return Fraction(max(0, hi - lo), end - start)


def replay(
    windows: Iterable[Window],
    marks: dict[str, int] | None = None,
    watched: Counter[str] | None = None,
) -> tuple[Counter[str], dict[str, int]]:
    """Non-customers counted per node, and the watermarks, after `windows` in order; the time
    each node was watched for the first time (the windows' parts after the watermark, us) is
    added to `watched` if given."""
    marks = {} if marks is None else marks
    counted: Counter[str] = Counter()
    for node, start, end, n in windows:
        mark = marks.get(node, 0)
        counted[node] += round(n * new_share(start, end, mark))
        if watched is not None:
            watched[node] += max(0, end - max(start, mark))
        marks[node] = max(mark, end)
    return counted, marks


def log_totals(database_url: str) -> tuple[Totals, dict[str, int]]:
    """What the current network's statistics must be: its log replayed in id order (links,
    pickups and hails summed; node windows by :func:`replay`), and the node watermarks that
    are not 0."""
    engine = create_engine(database_url)
    try:
        with engine.connect() as conn:
            nid = conn.execute(select(NetworkRecord.id).where(NetworkRecord.current)).scalar_one()
            bodies = conn.execute(
                select(Batch.body).where(Batch.network_id == nid).order_by(Batch.id)
            ).scalars()
            totals = Totals()
            marks: dict[str, int] = {}
            for text in bodies:
                body = json.loads(text.encode())
                totals.add({**body, "node_observations": []})
                counted, marks = replay(windows_of(body), marks, totals.node_window_us)
                totals.non_customers.update(counted)
            return totals, {node: mark for node, mark in marks.items() if mark}
    finally:
        engine.dispose()


def stored_watermarks(database_url: str) -> dict[str, int]:
    """The stored watermarks of the current network's nodes that are not 0."""
    engine = create_engine(database_url)
    try:
        with engine.connect() as conn:
            nid, data = conn.execute(
                select(NetworkRecord.id, NetworkRecord.data).where(NetworkRecord.current)
            ).one()
            ids = Network.from_dict(json.loads(data)).node_ids
            rows = conn.execute(
                select(NodeStat.node_index, NodeStat.observed_until_us).where(
                    NodeStat.network_id == nid, NodeStat.observed_until_us != 0
                )
            )
            return {ids[i]: mark for i, mark in rows}
    finally:
        engine.dispose()
