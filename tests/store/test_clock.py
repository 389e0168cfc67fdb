"""The event-time clock's quorum (:meth:`app.store.Store.advance`): the two latest event times
the stores keep, updated from each batch alone, give the clock that recomputing the
second-largest of every vehicle's latest event time from all the batches gives, on the
in-memory and both SQL stores; and one shuttle cannot drag it."""

from __future__ import annotations

import contextlib
import math
from collections.abc import Iterator
from dataclasses import dataclass
from typing import Any

import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st
from sqlalchemy import select, update

from app.engine import Network
from app.models import ServiceState
from app.scenarios import paper_campus_network_data
from app.store import Store
from app.store.memory import MemoryStores
from app.store.sql import SqlStores

VEHICLES = ("va", "vb", "vc", "vd")


@dataclass(frozen=True)
class Register:
    vehicle: str


@dataclass(frozen=True)
class Report:
    vehicle: str
    time: float
    start: float = 0.0


Op = Register | Report


@dataclass(frozen=True)
class Expected:
    """What recomputing from every batch so far gives."""

    clock: float
    lead: float
    second: float | None
    latest: dict[str, float]


def _brute_force(clock: float, ops: list[Op]) -> list[Expected]:
    """After each report: the clock by the rule, the largest and second-largest latest event
    time (`clock` the one of a migrated row: its lead starts there, the clock never below)."""
    registered: set[str] = set()
    latest: dict[str, float] = {}
    out = []
    for op in ops:
        if isinstance(op, Register):
            registered.add(op.vehicle)
            continue
        latest[op.vehicle] = max(latest.get(op.vehicle, -math.inf), op.time)
        times = sorted(latest.values(), reverse=True)
        if len(times) >= 2:
            quorum: float | None = times[1]
        elif registered <= {op.vehicle}:
            quorum = times[0]
        else:
            quorum = None
        clock = max(clock, op.start, clock if quorum is None else quorum)
        second = times[1] if len(times) >= 2 else None
        out.append(Expected(clock, times[0], second, dict(latest)))
    return out


_TIMES = st.sampled_from([0.0, 1.0, 2.5, 5.0, 10.0, 60.0, 3599.0, 9.9e11])


@st.composite
def _scripts(draw: st.DrawFn) -> tuple[float, list[Op]]:
    """A starting clock and registrations and reports, out of order, ties included."""
    clock = draw(st.sampled_from([0.0, 0.0, 4.0]))
    first = draw(st.integers(1, len(VEHICLES)))
    ops: list[Op] = [Register(v) for v in VEHICLES[:first]]
    registered = first
    for _ in range(draw(st.integers(1, 24))):
        if registered < len(VEHICLES) and draw(st.integers(0, 9)) == 0:
            ops.append(Register(VEHICLES[registered]))
            registered += 1
            continue
        vehicle = VEHICLES[draw(st.integers(0, registered - 1))]
        start = draw(st.sampled_from([0.0, 0.0, 0.0, 3.0, 7.0]))
        ops.append(Report(vehicle, draw(_TIMES), start))
    return clock, ops


def _play(store: Store, ops: list[Op]) -> Iterator[float]:
    for op in ops:
        if isinstance(op, Register):
            store.add_vehicle(op.vehicle, op.vehicle, f"digest-{op.vehicle}")
        else:
            yield store.advance(op.vehicle, op.time, fleet_changed=False, clock_start=op.start)


class _RollBack(Exception):
    pass


@given(_scripts())
@settings(max_examples=400, deadline=None, database=None)
def test_the_memory_store_keeps_the_two_latest_from_each_batch(
    script: tuple[float, list[Op]],
) -> None:
    clock, ops = script
    stores = MemoryStores(Network.from_dict(paper_campus_network_data(), route_links=5))
    tables = stores._tables
    tables.clock = tables.clock_lead = clock
    expected = _brute_force(clock, ops)
    with stores.write() as store:
        for got, want in zip(_play(store, ops), expected, strict=True):
            assert got == store.state().clock == want.clock
            # The kept pair is the recomputed one, the lead vehicle one whose latest event time
            # is the lead.  A migrated row's clock counts as the first reporter's latest event
            # time: the kept times differ only below that clock, which bounds the new one.
            assert tables.clock_lead == max(want.lead, clock)
            assert tables.clock_lead_vehicle in want.latest
            if want.lead > clock:
                assert want.latest[tables.clock_lead_vehicle] == want.lead
            if clock == 0 or want.second is None:
                assert tables.clock_second == want.second
            else:
                assert tables.clock_second is not None
                assert max(tables.clock_second, clock) == max(want.second, clock)


@pytest.fixture
def sql_stores(database_url: str) -> Iterator[SqlStores]:
    stores = SqlStores.connect(database_url, route_links=5)
    yield stores
    stores.dispose()


def _row(store: Any) -> tuple[Any, ...]:
    query = select(
        ServiceState.clock,
        ServiceState.clock_lead_vehicle,
        ServiceState.clock_lead,
        ServiceState.clock_second,
    )
    return tuple(store.session.execute(query).one())


@given(script=_scripts())
@settings(
    max_examples=120,
    deadline=None,
    database=None,
    suppress_health_check=[HealthCheck.function_scoped_fixture],
)
def test_the_sql_store_s_one_update_keeps_what_the_memory_store_keeps(
    sql_stores: SqlStores, script: tuple[float, list[Op]]
) -> None:
    """Every right-hand side of the UPDATE reads the old row, on SQLite and PostgreSQL."""
    clock, ops = script
    memory = MemoryStores(Network.from_dict(paper_campus_network_data(), route_links=5))
    tables = memory._tables
    tables.clock = tables.clock_lead = clock
    expected = _brute_force(clock, ops)
    with contextlib.suppress(_RollBack), sql_stores.write() as store:
        # As migration 0005 leaves an existing row.
        store.session.execute(update(ServiceState).values(clock=clock, clock_lead=clock))
        with memory.write() as mem:
            played = zip(_play(store, ops), _play(mem, ops), expected, strict=True)
            for got, mem_got, want in played:
                assert got == mem_got == want.clock
                assert _row(store) == (
                    tables.clock,
                    tables.clock_lead_vehicle,
                    tables.clock_lead,
                    tables.clock_second,
                )
        raise _RollBack  # the next example starts from the migrated row again


def test_one_shuttle_cannot_drag_the_clock_of_a_fleet() -> None:
    stores = MemoryStores(Network.from_dict(paper_campus_network_data(), route_links=5))
    with stores.write() as store:
        store.add_vehicle("honest", "honest", "-")
        store.add_vehicle("rogue", "rogue", "-")
        # Alone among two registered, however far inside the tolerance, ten times.
        for k in range(1, 11):
            assert store.advance("rogue", 3599.0 * k, fleet_changed=False, clock_start=0.0) == 0
        # The other one reports: the clock goes to its time, not the rogue's.
        assert store.advance("honest", 120.0, fleet_changed=False, clock_start=0.0) == 120.0
        assert store.advance("rogue", 1e12, fleet_changed=False, clock_start=0.0) == 120.0
        # An old batch of the honest one moves nothing; its next one moves the clock to it.
        assert store.advance("honest", 60.0, fleet_changed=False, clock_start=0.0) == 120.0
        assert store.advance("honest", 300.0, fleet_changed=False, clock_start=0.0) == 300.0
        # The start is a floor the clock never goes back from.
        assert store.advance("honest", 310.0, fleet_changed=False, clock_start=5e3) == 5e3
        assert store.advance("honest", 320.0, fleet_changed=False, clock_start=0.0) == 5e3


def test_a_one_shuttle_fleet_drives_the_clock_until_a_second_registers() -> None:
    stores = MemoryStores(Network.from_dict(paper_campus_network_data(), route_links=5))
    with stores.write() as store:
        store.add_vehicle("only", "only", "-")
        assert store.advance("only", 50.0, fleet_changed=False, clock_start=0.0) == 50.0
        assert store.advance("only", 40.0, fleet_changed=False, clock_start=0.0) == 50.0
        assert store.advance("only", 3000.0, fleet_changed=False, clock_start=0.0) == 3000.0
        store.add_vehicle("new", "new", "-")
        assert store.advance("only", 6000.0, fleet_changed=False, clock_start=0.0) == 3000.0
        assert store.advance("new", 4000.0, fleet_changed=False, clock_start=0.0) == 4000.0
