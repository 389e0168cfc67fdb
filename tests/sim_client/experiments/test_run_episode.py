"""The default episode function on the real simulated campus (one short episode each)."""

from __future__ import annotations

import math

import numpy as np

from sim_client.experiments import EpisodeSpec, PaperConfig, episode_specs, run_episode


def _spec(planner: str, eta: float | None = None) -> EpisodeSpec:
    specs = episode_specs(PaperConfig(runs=1, seed=4, experiments=("ride_hailing",)))
    return next(s for s in specs if (s.planner, s.eta) == (planner, eta))


def test_an_episode_is_summarised_and_repeatable() -> None:
    spec = _spec("chance_constrained", 0.9)
    first = run_episode(spec)
    assert first == run_episode(spec)
    assert 0.0 <= first["served_fraction"] <= 1.0
    assert first["served"] <= first["customers"]
    assert math.isfinite(first["max_cost"]) and first["max_cost"] >= 0.0
    times = first["mse_times_s"]
    assert len(times) == len(first["mse"]) == len(first["stationary_mse"]) > 0
    assert times == sorted(times)
    assert first["waiting_vehicles"] >= 0.0


def test_sensing_never_waits() -> None:
    out = run_episode(_spec("sensing"))
    assert out["waiting_vehicles"] == 0.0
    assert np.isnan(out["waiting_at_customer_origins"])
