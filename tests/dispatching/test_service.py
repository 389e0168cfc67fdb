"""Plans per horizon: made once, made again when the fleet grows, moved on by event time."""

from __future__ import annotations

from fastapi.testclient import TestClient

from tests.conftest import register


def _report(
    client: TestClient, vid: str, auth: dict[str, str], seq: int, node: str, t: float
) -> None:
    body = {"seq": seq, "event_time": t, "status": {"node": node, "state": "free", "time": t}}
    r = client.post(f"/v1/vehicles/{vid}/observations", json=body, headers=auth)
    assert r.status_code == 200, r.text


def test_a_plan_made_before_any_vehicle_reported_is_made_again(client: TestClient) -> None:
    empty = client.get("/v1/plan").json()
    assert empty["horizon"] == 0 and empty["vehicles"] == {}
    node = client.get("/v1/network").json()["nodes"][3]["id"]
    vid, auth = register(client)
    _report(client, vid, auth, 1, node, 5.0)
    plan = client.get("/v1/plan").json()
    assert plan["horizon"] == 0
    # Under the uniform prior every node looks busy: the one free vehicle is told to wait.
    assert sum(plan["vehicles"].values()) == 1
    order = client.get(f"/v1/vehicles/{vid}/assignment", headers=auth).json()
    assert order["kind"] == "wait" and order["node"] in plan["vehicles"]


def test_the_event_time_clock_moves_the_horizon(client: TestClient) -> None:
    node = client.get("/v1/network").json()["nodes"][0]["id"]
    vid, auth = register(client)
    _report(client, vid, auth, 1, node, 10.0)
    assert client.get("/v1/plan").json()["horizon"] == 0
    _report(client, vid, auth, 2, node, 610.0)
    plan = client.get("/v1/plan").json()
    assert (plan["horizon"], plan["horizon_start"], plan["horizon_end"]) == (2, 600.0, 900.0)
    assert client.get(f"/v1/vehicles/{vid}/assignment", headers=auth).json()["horizon"] == 2
