"""Pacing the world against a (fake) wall clock."""

from __future__ import annotations

import numpy as np
import pytest

from sim_client.realtime import run_paced
from sim_client.world import World, paper_campus_scenario
from tests.sim_client.world.fakes import ScriptedTransport

SCENARIO = paper_campus_scenario()


class _Clock:
    def __init__(self, tick: float = 0.0) -> None:
        self.t = 100.0
        self.tick = tick
        self.sleeps: list[float] = []

    def clock(self) -> float:
        self.t += self.tick
        return self.t

    def sleep(self, seconds: float) -> None:
        self.sleeps.append(seconds)
        self.t += seconds


def _reference(until: float) -> World:
    world = World(SCENARIO, rng=np.random.default_rng(5))
    world.run(ScriptedTransport(world.network), until=until)
    return world


@pytest.mark.parametrize("tick", [0.0, 0.37])
def test_paced_run_has_the_same_events_and_takes_the_scaled_time(tick: float) -> None:
    reference = _reference(600.0)
    world = World(SCENARIO, rng=np.random.default_rng(5))
    fake = _Clock(tick)
    result = run_paced(
        world,
        ScriptedTransport(world.network),
        speed=20.0,
        until=600.0,
        clock=fake.clock,
        sleep=fake.sleep,
    )
    assert world.trace == reference.trace
    assert result == reference.result()
    assert max(fake.sleeps) <= 1.0
    elapsed = fake.t - 100.0
    assert elapsed == pytest.approx(world.end_time / 20.0, abs=1.0)


def test_sim_time_never_runs_ahead_of_the_clock() -> None:
    world = World(SCENARIO, rng=np.random.default_rng(5))
    fake = _Clock()
    seen: list[tuple[float, float]] = []
    transport = ScriptedTransport(world.network)
    original = transport.report

    def report(vid: str, batch: dict[str, object]) -> dict[str, object]:
        seen.append((float(batch["event_time"]), (fake.t - 100.0) * 10.0))  # type: ignore[arg-type]
        return original(vid, batch)

    transport.report = report  # type: ignore[method-assign,assignment]
    run_paced(world, transport, speed=10.0, until=120.0, clock=fake.clock, sleep=fake.sleep)
    assert seen and all(sim <= wall + 1e-6 for sim, wall in seen)


def test_arguments_are_checked() -> None:
    world = World(SCENARIO, rng=np.random.default_rng(0))
    transport = ScriptedTransport(world.network)
    with pytest.raises(ValueError, match="speed"):
        run_paced(world, transport, speed=0.0)
    with pytest.raises(ValueError, match="max_sleep_s"):
        run_paced(world, transport, max_sleep_s=float("inf"))
