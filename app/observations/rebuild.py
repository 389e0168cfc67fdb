"""Recompute every statistic from the event log and compare it with what is stored.

The log is replayed in its order (batch id), which is the order ingest applied the batches
in: node windows are counted against the watermarks the batches before them left, so the
node watermarks are compared too.  With a half-life the forgetting sums are integers
(:mod:`app.observations.forgetting`), compared exactly like the counts.
"""

from __future__ import annotations

import json
from collections import Counter
from dataclasses import dataclass, field

from sqlalchemy import delete, select, update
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
from app.observations.delta import count_node_windows, resolve
from app.observations.forgetting import Forgetting, forgetting_of
from app.observations.schemas import read_logged
from app.store.delta import split
from app.store.sql import forgetting_sums

__all__ = ["Rebuild", "rebuild", "resum_forgetting", "stored_half_life"]


@dataclass
class Rebuild:
    """What the log implies, and every stored value that differs from it."""

    batches: int = 0
    differences: list[str] = field(default_factory=list)


def _reconcile(
    session: Session,
    out: Rebuild,
    network_id: int,
    model: type[LinkStat] | type[NodeStat],
    kind: str,
    ids: tuple[str, ...],
    columns: tuple[str, ...],
    expected: dict[int, tuple[int, ...]],
    *,
    fix: bool,
) -> None:
    """Compare one table's rows of a network with what the log implies (and repair them).

    A missing row is a difference too: ingest's ``x = x + d`` would skip it silently.
    """
    index_column = f"{kind}_index"
    seen: set[int] = set()
    rows = session.scalars(select(model).where(model.network_id == network_id))
    for row in rows:
        i = getattr(row, index_column)
        if i not in expected:
            out.differences.append(f"network {network_id}: stored {kind} index {i} is unknown")
            if fix:
                session.delete(row)
            continue
        seen.add(i)
        stored = tuple(getattr(row, c) for c in columns)
        if stored != expected[i]:
            out.differences.append(
                f"network {network_id} {kind} {ids[i]}: stored {stored}, log {expected[i]}"
            )
            if fix:
                for c, v in zip(columns, expected[i], strict=True):
                    setattr(row, c, v)
    for i in sorted(set(expected) - seen):
        out.differences.append(f"network {network_id} {kind} {ids[i]}: missing, log {expected[i]}")
        if fix:
            session.add(
                model(
                    network_id=network_id,
                    **{index_column: i},
                    **dict(zip(columns, expected[i], strict=True)),
                )
            )


@dataclass
class _Replay:
    """What the log of one network implies."""

    ped: Counter[int] = field(default_factory=Counter)
    win: Counter[int] = field(default_factory=Counter)
    cus: Counter[int] = field(default_factory=Counter)
    non: Counter[int] = field(default_factory=Counter)
    marks: dict[int, int] = field(default_factory=dict)  # node watermarks so far
    link_last: dict[int, int] = field(default_factory=dict)
    hails: Counter[tuple[int, int]] = field(default_factory=Counter)
    decay: Counter[tuple[str, int, int]] = field(default_factory=Counter)
    batches: int = 0


def _replay(
    session: Session, network_id: int, net: Network, horizon_s: float, forgetting: Forgetting | None
) -> _Replay:
    out = _Replay()
    # In log order: the order ingest applied them in (node windows are counted against the
    # watermarks of the batches before; see SqlStore.lock_node_windows).
    for batch in session.scalars(
        select(Batch).where(Batch.network_id == network_id).order_by(Batch.id)
    ):
        d = resolve(read_logged(batch.body), net, horizon_s, forgetting)
        if d.node_windows:
            count_node_windows(d, out.marks, forgetting)
            out.marks.update(d.node_observed_until)
        out.ped.update(d.link_pedestrians)
        out.win.update(d.link_window_us)
        out.cus.update(d.node_customers)
        out.non.update(d.node_non_customers)
        out.hails.update(d.hails)
        out.decay.update(d.decay)
        for i, last in d.link_last_us.items():
            out.link_last[i] = max(out.link_last.get(i, -1), last)
        out.batches += 1
    return out


def _write_decay(session: Session, network_id: int, decay: Counter[tuple[str, int, int]]) -> None:
    session.execute(delete(ForgettingSum).where(ForgettingSum.network_id == network_id))
    session.add_all(
        ForgettingSum(network_id=network_id, stat=st, item=i, epoch=e, hi=hi, lo=lo)
        for (st, i, e), v in sorted(decay.items())
        if v
        for hi, lo in (split(v),)
    )


def _networks(session: Session, route_links: int) -> list[tuple[int, Network]]:
    return [
        (record.id, Network.from_dict(json.loads(record.data), route_links=route_links))
        for record in session.scalars(select(NetworkRecord).order_by(NetworkRecord.id))
    ]


def stored_half_life(session: Session, *, for_update: bool = False) -> float | None:
    """The half-life the stored forgetting sums were summed with (None: none are kept);
    `for_update` locks the row until the transaction ends."""
    query = select(ServiceState.half_life_s).where(ServiceState.id == 1)
    return session.scalars(query.with_for_update() if for_update else query).one()


def _set_half_life(session: Session, half_life_s: float | None) -> None:
    session.execute(
        update(ServiceState).where(ServiceState.id == 1).values(half_life_s=half_life_s)
    )


def resum_forgetting(
    session: Session, horizon_s: float, route_links: int, half_life_s: float | None
) -> int:
    """Sum the forgetting sums again from the log for `half_life_s` (none kept if None).

    A service started with a half-life other than the one the stored sums hold calls it
    first.  Returns the batches replayed.
    """
    forgetting = forgetting_of(half_life_s)
    batches = 0
    for network_id, net in _networks(session, route_links):
        if forgetting is None:
            session.execute(delete(ForgettingSum).where(ForgettingSum.network_id == network_id))
            continue
        replay = _replay(session, network_id, net, horizon_s, forgetting)
        _write_decay(session, network_id, replay.decay)
        batches += replay.batches
    _set_half_life(session, half_life_s)
    session.flush()
    return batches


def rebuild(
    session: Session,
    horizon_s: float,
    route_links: int,
    *,
    fix: bool,
    half_life_s: float | None = None,
) -> Rebuild:
    """Replay the log in order; report (and with `fix`, overwrite) differing statistics.

    `half_life_s` is the service's setting: the forgetting sums are compared with those it
    implies (none when None), and the half-life they were summed with with it.
    """
    out = Rebuild()
    forgetting = forgetting_of(half_life_s)
    kept_for = stored_half_life(session)
    if kept_for != half_life_s:
        out.differences.append(
            f"forgetting sums were kept for half-life {kept_for}, the setting is {half_life_s}"
        )
        if fix:
            _set_half_life(session, half_life_s)
    for network_id, net in _networks(session, route_links):
        r = _replay(session, network_id, net, horizon_s, forgetting)
        out.batches += r.batches
        _reconcile(
            session,
            out,
            network_id,
            LinkStat,
            "link",
            net.link_ids,
            ("pedestrians", "window_us", "last_us"),
            {i: (r.ped[i], r.win[i], r.link_last.get(i, -1)) for i in range(net.n_links)},
            fix=fix,
        )
        _reconcile(
            session,
            out,
            network_id,
            NodeStat,
            "node",
            net.node_ids,
            ("customers", "non_customers", "observed_until_us"),
            {i: (r.cus[i], r.non[i], r.marks.get(i, 0)) for i in range(net.n_nodes)},
            fix=fix,
        )
        stored = {
            (h.node_index, h.horizon): h.served
            for h in session.scalars(select(HailCount).where(HailCount.network_id == network_id))
        }
        if stored != dict(r.hails):
            out.differences.append(f"network {network_id}: hail counters differ from the log")
            if fix:
                session.execute(delete(HailCount).where(HailCount.network_id == network_id))
                session.add_all(
                    HailCount(network_id=network_id, node_index=n, horizon=h, served=c)
                    for (n, h), c in r.hails.items()
                )
        expected_decay = {k: v for k, v in r.decay.items() if v}
        stored_decay = {(st, i, e): v for st, i, e, v in forgetting_sums(session, network_id) if v}
        if stored_decay != expected_decay:
            keys = sorted(stored_decay.keys() ^ expected_decay.keys()) or sorted(
                k for k in expected_decay if stored_decay[k] != expected_decay[k]
            )
            out.differences.append(
                f"network {network_id}: {len(keys)} forgetting sums differ from the log, "
                f"first {keys[0]}"
            )
            if fix:
                _write_decay(session, network_id, r.decay)
    session.flush()
    return out
