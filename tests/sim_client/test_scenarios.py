"""The named scenarios, over other durations and with rate profiles."""

from __future__ import annotations

import pytest

from sim_client.scenarios import SCENARIOS, scenario
from sim_client.world import diurnal_profile, paper_campus_scenario, step_profile


def test_the_defaults_are_the_papers_world() -> None:
    assert scenario("paper-campus") == paper_campus_scenario()
    assert scenario("paper-campus", profile="constant").profile is None
    for name in SCENARIOS:
        assert scenario(name).profile is None and scenario(name).duration_s == 3600.0


def test_a_profile_is_built_for_the_final_duration() -> None:
    s = scenario("paper-campus", profile="diurnal", duration_s=4 * 3600.0, seed=3)
    assert s.duration_s == 4 * 3600.0 and s.profile == diurnal_profile(4 * 3600.0)
    assert s.routes == paper_campus_scenario(seed=3).routes
    m = scenario("mit-tech-square", profile="step", customer_fraction=1.0)
    assert m.profile == step_profile(3600.0)
    assert max(r.customer_fraction for r in m.routes) == 1.0
    longer = scenario("paper-campus", duration_s=7200.0)
    assert longer.duration_s == 7200.0 and longer.profile is None


def test_bad_names_and_durations_are_rejected() -> None:
    with pytest.raises(ValueError, match=r"one of \('constant', 'diurnal', 'step'\)"):
        scenario("paper-campus", profile="weekly")
    with pytest.raises(ValueError, match="scenario must be one of"):
        scenario("campus")
    with pytest.raises(ValueError, match="duration_s"):
        scenario("paper-campus", duration_s=0.0)
