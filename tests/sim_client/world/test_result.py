"""The episode's summary: the fleet's time per activity, and plain JSON."""

from __future__ import annotations

import json
import math
from typing import Any

from sim_client.world._result import ACTIVITIES, EpisodeResult, vehicle_seconds


def test_the_split_of_a_hand_made_trace() -> None:
    trace: list[tuple[Any, ...]] = [
        (0.0, "report", 0, 1),
        (0.0, "order", 0, "route", 1),
        (0.0, "order", 1, "idle", 1),
        (5.0, "plan", -1, 0, ()),
        (10.0, "order", 1, "wait", 2),
        (20.0, "pickup", 0, 3),
        (20.0, "link", 0, 7),
        (50.0, "dropoff", 0, 3),
        (60.0, "order", 0, "serve", 2),
        (70.0, "walk", -1, 4),
        (80.0, "order", 1, "route", 3),
        (80.0, "order", 1, "wait", 4),
        (90.0, "pickup", 1, 5),
    ]
    # vehicle 0: exploring 0-20, serving 20-50, idle 50-100; vehicle 1: idle 0-10,
    # waiting 10-90, serving 90-100; vehicle 2: idle throughout.
    split = vehicle_seconds(trace, 3, 100.0)
    assert split == {"waiting": 80.0, "exploring": 20.0, "serving": 40.0, "idle": 160.0}
    assert tuple(split) == ACTIVITIES
    assert vehicle_seconds([], 2, 10.0) == {
        "waiting": 0.0,
        "exploring": 0.0,
        "serving": 0.0,
        "idle": 20.0,
    }


def test_to_dict_is_plain_json() -> None:
    result = EpisodeResult(
        duration_s=60.0,
        customers=0,
        served=0,
        walked=0,
        served_fraction=math.nan,
        horizon_costs=(1.0, 2.0),
        max_cost=2.0,
        plans=({"a": 1},),
        mse_times_s=(60.0,),
        mse=(0.5,),
        stationary_mse=(0.25,),
        reports=1,
        link_traversals=0,
        assignments_applied=0,
        assignment_requests=1,
        dropoffs=0,
        vehicle_s=dict.fromkeys(ACTIVITIES, 15.0),
    )
    data = result.to_dict()
    assert data["horizon_costs"] == [1.0, 2.0] and data["plans"] == [{"a": 1}]
    assert json.loads(json.dumps(data, allow_nan=True))["mse_times_s"] == [60.0]
