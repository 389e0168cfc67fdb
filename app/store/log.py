"""What the log replay (:mod:`app.observations.rebuild`) reads and repairs.

Every network, its batches in log order, and each table the replay compares, as plain rows
keyed by index; the repairs overwrite rows with what the log implies.  On a session whose
transaction the caller owns (``hailfleet db rebuild`` reads in one snapshot).
"""

from __future__ import annotations

import json
from collections.abc import Iterator, Mapping
from typing import Literal

from sqlalchemy import delete, func, select, update
from sqlalchemy.orm import Session

from app.engine import Network
from app.models import (
    Batch,
    ForgettingSum,
    HailCount,
    LinkStat,
    NetworkRecord,
    NodeStat,
    ServiceState,
)
from app.store.delta import split
from app.store.sql import forgetting_sums

__all__ = ["LogStore", "StatTable"]

StatTable = Literal["link", "node"]
"""``"link"``: (pedestrians, window_us, last_us) per link; ``"node"``: (customers,
non_customers, observed_until_us) per node."""

_TABLES: dict[str, tuple[type[LinkStat] | type[NodeStat], str, tuple[str, ...]]] = {
    "link": (LinkStat, "link_index", ("pedestrians", "window_us", "last_us")),
    "node": (
        NodeStat,
        "node_index",
        ("customers", "non_customers", "observed_until_us", "window_us"),
    ),
}


class LogStore:
    """The event log and the tables derived from it, on `session`.

    Parameters
    ----------
    session : Session
        The caller's transaction.
    route_links : int
        Links per candidate exploration route of the networks built.
    """

    def __init__(self, session: Session, route_links: int) -> None:
        self.session = session
        self._route_links = route_links

    def networks(self) -> list[tuple[int, Network]]:
        """Every network ever loaded, by record id."""
        return [
            (record.id, Network.from_dict(json.loads(record.data), route_links=self._route_links))
            for record in self.session.scalars(select(NetworkRecord).order_by(NetworkRecord.id))
        ]

    def bodies(self, network_id: int) -> Iterator[str]:
        """The logged bodies of the network's batches, in log order (the order ingest applied
        them in)."""
        query = select(Batch.body).where(Batch.network_id == network_id).order_by(Batch.id)
        yield from self.session.scalars(query)

    def batch_count(self) -> int:
        """How many batches the log holds, of every network."""
        return int(self.session.scalar(select(func.count()).select_from(Batch)) or 0)

    def rows(self, table: StatTable, network_id: int) -> dict[int, tuple[int, ...]]:
        """The network's stored rows of `table`, by index."""
        model, index, columns = _TABLES[table]
        query = select(getattr(model, index), *(getattr(model, c) for c in columns)).where(
            model.network_id == network_id
        )
        return {int(i): tuple(rest) for i, *rest in self.session.execute(query)}

    def put_rows(
        self,
        table: StatTable,
        network_id: int,
        rows: Mapping[int, tuple[int, ...]],
        *,
        drop: frozenset[int] = frozenset(),
    ) -> None:
        """Write `rows` (replacing any stored ones of their indices) and delete those of `drop`."""
        model, index, columns = _TABLES[table]
        session = self.session
        for i in sorted(drop):
            session.execute(
                delete(model).where(model.network_id == network_id, getattr(model, index) == i)
            )
        for i, values in sorted(rows.items()):
            session.merge(
                model(
                    network_id=network_id, **{index: i}, **dict(zip(columns, values, strict=True))
                )
            )
        session.flush()

    def hails(self, network_id: int) -> dict[tuple[int, int], int]:
        """Hails served by (node index, horizon)."""
        query = select(HailCount.node_index, HailCount.horizon, HailCount.served).where(
            HailCount.network_id == network_id
        )
        return {(int(n), int(h)): int(c) for n, h, c in self.session.execute(query)}

    def put_hails(self, network_id: int, hails: Mapping[tuple[int, int], int]) -> None:
        """Replace the network's hail counters."""
        self.session.execute(delete(HailCount).where(HailCount.network_id == network_id))
        self.session.add_all(
            HailCount(network_id=network_id, node_index=n, horizon=h, served=c)
            for (n, h), c in hails.items()
        )

    def forgetting_sums(self, network_id: int) -> dict[tuple[str, int, int], int]:
        """The network's nonzero forgetting sums by (statistic, index, epoch)."""
        return {(st, i, e): v for st, i, e, v in forgetting_sums(self.session, network_id) if v}

    def put_forgetting_sums(
        self, network_id: int, sums: Mapping[tuple[str, int, int], int]
    ) -> None:
        """Replace the network's forgetting sums (zeros are not stored)."""
        self.session.execute(delete(ForgettingSum).where(ForgettingSum.network_id == network_id))
        self.session.add_all(
            ForgettingSum(network_id=network_id, stat=st, item=i, epoch=e, hi=hi, lo=lo)
            for (st, i, e), v in sorted(sums.items())
            if v
            for hi, lo in (split(v),)
        )

    def flush(self) -> None:
        """Send what was written to the database (the transaction stays the caller's)."""
        self.session.flush()

    def half_life(self, *, for_update: bool = False) -> float | None:
        """The half-life the stored forgetting sums were summed with (None: none are kept);
        `for_update` locks the row until the transaction ends."""
        query = select(ServiceState.half_life_s).where(ServiceState.id == 1)
        return self.session.scalars(query.with_for_update() if for_update else query).one()

    def node_window_time(self, *, for_update: bool = False) -> bool:
        """Whether the nodes' watched time (``node_stats.window_us``) is summed from the whole
        log (False after migration 0007 on a database that had one); `for_update` locks the
        row until the transaction ends."""
        query = select(ServiceState.node_window_time).where(ServiceState.id == 1)
        return bool(self.session.scalars(query.with_for_update() if for_update else query).one())

    def set_node_window_time(self) -> None:
        """Record that the nodes' watched time is summed from the whole log."""
        self.session.execute(
            update(ServiceState).where(ServiceState.id == 1).values(node_window_time=True)
        )

    def set_half_life(self, half_life_s: float | None) -> None:
        """Record the half-life the forgetting sums are now summed with."""
        self.session.execute(
            update(ServiceState).where(ServiceState.id == 1).values(half_life_s=half_life_s)
        )
