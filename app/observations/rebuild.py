"""Recompute every statistic from the event log and compare it with what is stored.

The log is replayed in its order (batch id), which is the order ingest applied the batches
in: node windows are counted against the watermarks the batches before them left, so the
node watermarks are compared too.  With a half-life the forgetting sums are integers
(:mod:`app.observations.forgetting`), compared exactly like the counts.
"""

from __future__ import annotations

from collections import Counter
from collections.abc import Callable, Mapping
from dataclasses import dataclass, field

from app.engine import Network
from app.observations.delta import count_node_windows, resolve
from app.observations.forgetting import Forgetting, forgetting_of
from app.observations.schemas import read_logged
from app.store.log import LogStore, StatTable

__all__ = ["Rebuild", "rebuild", "resum_forgetting"]


@dataclass
class Rebuild:
    """What the log implies, and every stored value that differs from it."""

    batches: int = 0
    differences: list[str] = field(default_factory=list)


def _reconcile(
    log: LogStore,
    out: Rebuild,
    network_id: int,
    table: StatTable,
    ids: tuple[str, ...],
    expected: Mapping[int, tuple[int, ...]],
    *,
    fix: bool,
) -> None:
    """Compare one table's rows of a network with what the log implies (and repair them).

    A missing row is a difference too: ingest's ``x = x + d`` would skip it silently.
    """
    stored = log.rows(table, network_id)
    unknown = frozenset(stored) - expected.keys()
    wrong: dict[int, tuple[int, ...]] = {}
    for i in sorted(stored):
        if i in unknown:
            out.differences.append(f"network {network_id}: stored {table} index {i} is unknown")
        elif stored[i] != expected[i]:
            out.differences.append(
                f"network {network_id} {table} {ids[i]}: stored {stored[i]}, log {expected[i]}"
            )
            wrong[i] = expected[i]
    for i in sorted(expected.keys() - stored.keys()):
        out.differences.append(f"network {network_id} {table} {ids[i]}: missing, log {expected[i]}")
        wrong[i] = expected[i]
    if fix and (wrong or unknown):
        log.put_rows(table, network_id, wrong, drop=unknown)


@dataclass
class _Replay:
    """What the log of one network implies."""

    ped: Counter[int] = field(default_factory=Counter)
    win: Counter[int] = field(default_factory=Counter)
    cus: Counter[int] = field(default_factory=Counter)
    non: Counter[int] = field(default_factory=Counter)
    marks: dict[int, int] = field(default_factory=dict)  # node watermarks so far
    watched: Counter[int] = field(default_factory=Counter)  # node window time, us
    link_last: dict[int, int] = field(default_factory=dict)
    hails: Counter[tuple[int, int]] = field(default_factory=Counter)
    decay: Counter[tuple[str, int, int]] = field(default_factory=Counter)
    batches: int = 0


def _replay(
    log: LogStore,
    network_id: int,
    net: Network,
    horizon_s: float,
    forgetting: Forgetting | None,
    progress: Callable[[], None] | None = None,
) -> _Replay:
    out = _Replay()
    # In log order: the order ingest applied them in (node windows are counted against the
    # watermarks of the batches before; see SqlStore.lock_node_windows).
    for body in log.bodies(network_id):
        d = resolve(read_logged(body), net, horizon_s, forgetting)
        if d.node_windows:
            count_node_windows(d, out.marks, forgetting)
            out.marks.update(d.node_observed_until)
        out.ped.update(d.link_pedestrians)
        out.win.update(d.link_window_us)
        out.cus.update(d.node_customers)
        out.non.update(d.node_non_customers)
        out.watched.update(d.node_window_us)
        out.hails.update(d.hails)
        out.decay.update(d.decay)
        for i, last in d.link_last_us.items():
            out.link_last[i] = max(out.link_last.get(i, -1), last)
        out.batches += 1
        if progress is not None:
            progress()
    return out


def resum_forgetting(log: LogStore, horizon_s: float, half_life_s: float | None) -> int:
    """Sum the forgetting sums again from the log for `half_life_s` (none kept if None).

    A service started with a half-life other than the one the stored sums hold calls it
    first.  Returns the batches replayed.
    """
    forgetting = forgetting_of(half_life_s)
    batches = 0
    for network_id, net in log.networks():
        if forgetting is None:
            log.put_forgetting_sums(network_id, {})
            continue
        replay = _replay(log, network_id, net, horizon_s, forgetting)
        log.put_forgetting_sums(network_id, replay.decay)
        batches += replay.batches
    log.set_half_life(half_life_s)
    log.flush()
    return batches


def rebuild(
    log: LogStore,
    horizon_s: float,
    *,
    fix: bool,
    half_life_s: float | None = None,
    progress: Callable[[], None] | None = None,
) -> Rebuild:
    """Replay the log in order; report (and with `fix`, overwrite) differing statistics.

    `half_life_s` is the service's setting: the forgetting sums are compared with those it
    implies (none when None), and the half-life they were summed with with it.  `progress`,
    if given, is called once per batch replayed (:meth:`LogStore.batch_count` in all).
    """
    out = Rebuild()
    forgetting = forgetting_of(half_life_s)
    kept_for = log.half_life()
    if kept_for != half_life_s:
        out.differences.append(
            f"forgetting sums were kept for half-life {kept_for}, the setting is {half_life_s}"
        )
        if fix:
            log.set_half_life(half_life_s)
    for network_id, net in log.networks():
        r = _replay(log, network_id, net, horizon_s, forgetting, progress)
        out.batches += r.batches
        links = {i: (r.ped[i], r.win[i], r.link_last.get(i, -1)) for i in range(net.n_links)}
        _reconcile(log, out, network_id, "link", net.link_ids, links, fix=fix)
        nodes = {
            i: (r.cus[i], r.non[i], r.marks.get(i, 0), r.watched[i]) for i in range(net.n_nodes)
        }
        _reconcile(log, out, network_id, "node", net.node_ids, nodes, fix=fix)
        if log.hails(network_id) != dict(r.hails):
            out.differences.append(f"network {network_id}: hail counters differ from the log")
            if fix:
                log.put_hails(network_id, r.hails)
        expected_decay = {k: v for k, v in r.decay.items() if v}
        stored_decay = log.forgetting_sums(network_id)
        if stored_decay != expected_decay:
            keys = sorted(stored_decay.keys() ^ expected_decay.keys()) or sorted(
                k for k in expected_decay if stored_decay[k] != expected_decay[k]
            )
            out.differences.append(
                f"network {network_id}: {len(keys)} forgetting sums differ from the log, "
                f"first {keys[0]}"
            )
            if fix:
                log.put_forgetting_sums(network_id, r.decay)
    log.flush()
    return out
