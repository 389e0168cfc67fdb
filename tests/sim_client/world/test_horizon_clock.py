"""The world moves the dispatcher's clock into each horizon at its start, for a fleet of any
size: the event-time clock is the second-latest of the vehicles' latest event times, so the
horizon's batches come from two vehicles (a lone shuttle drives it alone)."""

from __future__ import annotations

import dataclasses
from typing import Any

import numpy as np
import pytest

from sim_client.transports.inprocess import InProcessTransport
from sim_client.world import World, paper_campus_scenario


class _Plans(InProcessTransport):
    """The in-process dispatcher, noting the horizon of every plan the world reads."""

    def __init__(self, *args: Any, **kwargs: Any) -> None:
        super().__init__(*args, **kwargs)
        self.horizons: list[int] = []

    def plan(self) -> dict[str, Any]:
        plan = super().plan()
        self.horizons.append(int(plan["horizon"]))
        return plan


@pytest.mark.parametrize("n_vehicles", [1, 2, 5])
def test_each_horizon_is_planned_at_its_start(n_vehicles: int) -> None:
    scenario = dataclasses.replace(paper_campus_scenario(), n_vehicles=n_vehicles)
    transport = _Plans(
        scenario.network_data,
        planner="chance_constrained",
        horizon_s=scenario.horizon_s,
        route_links=scenario.route_links,
    )
    World(scenario, rng=np.random.default_rng(5)).run(transport, until=3600.0)
    assert transport.horizons == list(range(12))
