"""A fake episode function for the runner's tests: deterministic in the spec, no world needed.

Served fractions are planner constants plus noise drawn from the run's seed, so planners of
one run share the noise, as they share pedestrians in the real experiment.
"""

from __future__ import annotations

from typing import Any

import numpy as np

from sim_client.experiments import EpisodeSpec

__all__ = ["TIMES", "fake_episode", "fake_episode_cc_worst"]

TIMES = [float(t) for t in range(0, 3601, 300)]
_BASE = {
    "sensing": 0.30,
    "expected_value": 0.50,
    "chance_constrained": 0.52,
    "oracle": 0.80,
    "served": 0.45,
    "pooled_expected_value": 0.55,
    "pooled_served": 0.62,
    "thompson": 0.40,
}


def _episode(spec: EpisodeSpec, base: dict[str, float]) -> dict[str, Any]:
    # Spawning, as the world does, advances the SeedSequence the generator was built from.
    rng = np.random.default_rng(spec.seed_sequence()).spawn(1)[0]
    noise = float(rng.normal(0.0, 0.03))
    bonus = 0.0 if spec.eta is None else -0.1 * abs(spec.eta - 0.9)
    served = base[spec.planner] + bonus + noise
    t = np.asarray(TIMES)
    scale = {"sensing": 3.0, "expected_value": 1.5, "chance_constrained": 1.4, "oracle": 2.0}
    mse = scale.get(spec.planner, 1.2) / (1.0 + t / 600.0) + abs(noise)
    waiting = {"sensing": 0.0, "oracle": 3.0}.get(spec.planner, 2.0)
    return {
        "waiting_vehicles": waiting,
        "waiting_first_horizon": 0.0,
        "waiting_at_customer_origins": float("nan") if waiting == 0.0 else 0.6 + noise,
        "waiting_vehicle_min": 60.0 * waiting,
        "exploring_vehicle_min": 60.0 * (5.0 - waiting),
        "served_fraction": served,
        "max_cost": 100.0 * (1.0 - served),
        "customers": 60,
        "served": round(60 * served),
        "mse_times_s": TIMES,
        "mse": mse.tolist(),
        "stationary_mse": (0.5 / (1.0 + t / 300.0) + abs(noise)).tolist(),
    }


def fake_episode(spec: EpisodeSpec) -> dict[str, Any]:
    """Chance-constrained (eta 0.9) ranks as in the paper."""
    return _episode(spec, _BASE)


def fake_episode_cc_worst(spec: EpisodeSpec) -> dict[str, Any]:
    """Chance-constrained serves fewer than sensing: the report must say it differs."""
    return _episode(spec, {**_BASE, "chance_constrained": 0.10})
