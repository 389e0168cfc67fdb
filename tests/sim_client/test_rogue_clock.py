"""A rogue shuttle in the simulated fleet cannot drag the service's event-time clock.

The paper-campus fleet plays an episode against the real dispatcher (in process, and over
HTTP against a ``hailfleet serve`` process) with one more registered vehicle, a rogue whose
clock runs far ahead: its first batch is stamped 9.9e11 s on the fresh database, and after
every honest report it sends one batch 3,599 s ahead of the clock (inside the tolerance), one
3,601 s ahead and one at 9.9e11 s.  The clock must stay the second-latest of the vehicles'
latest event times, so never past the latest honest one; the batches beyond the tolerance are
refused; and the honest fleet is served as usual, each horizon planned in its turn.
"""

from __future__ import annotations

from collections.abc import Iterator
from pathlib import Path
from typing import Any

import httpx
import numpy as np
import pytest

from app.errors import Invalid
from sim_client.transport import Transport
from sim_client.transports import HttpTransport, ServiceError
from sim_client.transports.inprocess import InProcessTransport
from sim_client.world import World, paper_campus_scenario
from tests.conftest import ADMIN
from tests.e2e.server import Server

Json = dict[str, Any]

TOLERANCE_S = 3600.0
FAR_FUTURE_S = 9.9e11


def _refusal(error: Exception) -> tuple[int, str | None, str]:
    """(status, field, message) of a refused report, whichever transport refused it."""
    if isinstance(error, ServiceError):
        assert error.status is not None
        return error.status, error.field, error.message or ""
    assert isinstance(error, Invalid), error
    return 422, error.field, error.message


class RogueFleet:
    """A transport in front of `inner` that adds a rogue vehicle to the fleet it serves and
    keeps account of every vehicle's latest accepted event time and of the clock."""

    def __init__(self, inner: Transport, refused: type[Exception]) -> None:
        self.inner = inner
        self._refused = refused
        self.rogue: str | None = None
        self._seq = 0
        self.latest: dict[str, float] = {}
        self.clock = 0.0
        self.clocks: list[float] = []
        self.honest_reports = 0
        self.accepted_ahead = 0
        self.refusals: list[tuple[float, tuple[int, str | None, str]]] = []
        """(the clock, the refusal's status, field and message) of each refused batch."""

    # -- what the world calls, passed on ---------------------------------------------------

    def network(self) -> Json:
        return self.inner.network()

    def register(self, name: str) -> str:
        return self.inner.register(name)

    def assignment(self, vehicle_id: str) -> Json:
        return self.inner.assignment(vehicle_id)

    def pushed(self) -> list[Json]:
        return self.inner.pushed()

    def plan(self) -> Json:
        return self.inner.plan()

    def node_posteriors(self) -> list[Json]:
        return self.inner.node_posteriors()

    def close(self) -> None:
        self.inner.close()

    def report(self, vehicle_id: str, batch: Json) -> Json:
        if self.rogue is None:
            self.rogue = self.inner.register("rogue")
            self._rogue_batch(FAR_FUTURE_S, accepted=False)  # its first batch, fresh database
        ack = self._accepted(vehicle_id, batch)
        self.honest_reports += 1
        self._rogue_batch(ack["clock"] + TOLERANCE_S - 1.0, accepted=True)
        self._rogue_batch(self.clock + TOLERANCE_S + 1.0, accepted=False)
        self._rogue_batch(FAR_FUTURE_S, accepted=False)
        return ack

    # -- the bookkeeping -------------------------------------------------------------------

    def honest_latest(self) -> list[float]:
        """The honest vehicles' latest event times, latest first."""
        return sorted((t for v, t in self.latest.items() if v != self.rogue), reverse=True)

    def _accepted(self, vehicle_id: str, batch: Json) -> Json:
        ack = self.inner.report(vehicle_id, batch)
        assert ack["duplicate"] is False
        t = float(batch["event_time"])
        self.latest[vehicle_id] = max(self.latest.get(vehicle_id, t), t)
        # The rule: the second-largest latest event time (never back, from 0).
        times = sorted(self.latest.values(), reverse=True)
        if len(times) >= 2:
            self.clock = max(self.clock, times[1])
        assert ack["clock"] == self.clock, (vehicle_id, batch["event_time"], ack, times[:3])
        honest = self.honest_latest()
        assert honest and self.clock <= honest[0], "the rogue dragged the clock"
        self.clocks.append(self.clock)
        return ack

    def _rogue_batch(self, t: float, *, accepted: bool) -> None:
        assert self.rogue is not None
        self._seq += 1
        body = {"seq": self._seq, "event_time": t}
        if accepted:
            self._accepted(self.rogue, body)
            self.accepted_ahead += 1
            return
        with pytest.raises(self._refused) as refused:
            self.inner.report(self.rogue, body)
        self.refusals.append((self.clock, _refusal(refused.value)))
        self._seq -= 1  # refused: nothing was kept, the number is free


def _play(fleet: RogueFleet, until: float, *, replayable: bool = True) -> tuple[World, Any]:
    scenario = paper_campus_scenario()
    world = World(scenario, rng=np.random.default_rng(20170529))
    result = world.run(fleet, until=until)
    # The honest fleet was served as usual: the books close, each horizon was planned in its
    # turn (vehicle 0's batch at its start is the second-latest event time, the rogue's the
    # latest), and every honest report was accepted (a refusal would have ended the episode).
    assert result.customers > 0 and result.customers == result.served + result.walked
    assert result.link_traversals > 0 and result.vehicle_s["waiting"] > 0
    if replayable:
        # In process the episode replays exactly (13 served).  Over HTTP the service plans
        # when a read finds the horizon unplanned, so what it has seen by then depends on
        # timing: served varies from run to run with the same seeds (7-32 in seven runs on
        # one machine, on the code before 2026-12-18 too), and once came out 0 in CI.
        assert result.served > 0
    horizons = [entry[3] for entry in world.trace if entry[1] == "plan"]
    assert horizons == list(range(int(until // scenario.horizon_s)))
    assert fleet.honest_reports == result.reports
    # The rogue's batches inside the tolerance were accepted, every other one refused, the
    # first one (on the fresh database) included, with a message that says what to do.
    assert fleet.accepted_ahead == result.reports
    assert len(fleet.refusals) == 2 * result.reports + 1
    for clock, (status, field, message) in fleet.refusals:
        assert (status, field) == (422, "event_time")
        assert f"service clock {clock}" in message and "HAILFLEET_CLOCK_START_S" in message
        assert ("has not started" if clock == 0 else "second-latest") in message
    assert fleet.refusals[-1][0] > 0
    # The clock never passed the latest honest event time, and kept up with the honest fleet.
    honest = fleet.honest_latest()
    assert fleet.clock == honest[0] and fleet.clock >= until - scenario.horizon_s
    assert fleet.clocks == sorted(fleet.clocks)
    return world, result


def test_a_rogue_shuttle_cannot_drag_the_clock_in_process() -> None:
    scenario = paper_campus_scenario()
    inner = InProcessTransport(
        scenario.network_data,
        planner="chance_constrained",
        horizon_s=scenario.horizon_s,
        route_links=scenario.route_links,
    )
    _play(RogueFleet(inner, Invalid), until=3600.0)


@pytest.fixture
def http_server(sqlite_url: str, tmp_path: Path) -> Iterator[Server]:
    scenario = paper_campus_scenario()
    env = {
        "HAILFLEET_HORIZON_S": str(scenario.horizon_s),
        "HAILFLEET_ROUTE_LINKS": str(scenario.route_links),
        "HAILFLEET_PLANNER": "chance_constrained",
    }
    with Server(sqlite_url, ADMIN, env=env, log_dir=tmp_path) as srv:
        body = {"name": "paper-campus", **scenario.network_data}
        with httpx.Client(base_url=srv.url, timeout=10.0, trust_env=False) as http:
            r = http.put("/v1/network", json=body, headers=srv.admin)
            assert r.status_code == 200, r.text
        yield srv


@pytest.mark.timeout(180)
def test_a_rogue_shuttle_cannot_drag_the_clock_over_http(http_server: Server) -> None:
    with HttpTransport(http_server.url, admin_token=ADMIN, timeout=10.0) as inner:
        fleet = RogueFleet(inner, ServiceError)
        _play(fleet, until=3600.0, replayable=False)
        # The service's own view agrees: its plan is of the honest clock's horizon.
        assert inner.plan()["horizon"] == int(fleet.clock // paper_campus_scenario().horizon_s)
