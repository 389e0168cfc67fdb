"""The dashboard's page, its static files and its two reads (no browser)."""

from __future__ import annotations

from typing import Any

import pytest
from fastapi.testclient import TestClient

from app.dashboard import service
from app.dashboard.endpoints import ASSETS
from tests.conftest import register


def _post(client: TestClient, vid: str, auth: dict[str, str], body: dict[str, Any]) -> None:
    r = client.post(f"/v1/vehicles/{vid}/observations", json=body, headers=auth)
    assert r.status_code == 200, r.text


def test_root_redirects_to_the_dashboard(client: TestClient) -> None:
    r = client.get("/", follow_redirects=False)
    assert r.status_code in (302, 307)
    assert r.headers["location"] == "/dashboard"


def test_the_dashboard_serves_its_page_and_files(client: TestClient) -> None:
    page = client.get("/dashboard")
    assert page.status_code == 200
    assert page.headers["content-type"].startswith("text/html")
    assert '<svg id="map"' in page.text
    for name in ("dashboard.js", "dashboard.css"):
        assert f'"/dashboard/{name}"' in page.text
        r = client.get(f"/dashboard/{name}")
        assert r.status_code == 200, name
        assert r.headers["content-type"] == ASSETS[name]
        assert len(r.content) > 1000
    # Offline: nothing is loaded from another host.
    for name in ("", "/dashboard.js", "/dashboard.css"):
        text = client.get("/dashboard" + name).text
        assert "http://" not in text.replace("http://www.w3.org/2000/svg", "")
        assert "https://" not in text


@pytest.mark.parametrize("name", ["index.html", "nope.js", "..%2Fendpoints.py"])
def test_other_dashboard_files_are_not_found(client: TestClient, name: str) -> None:
    r = client.get(f"/dashboard/{name}")
    assert r.status_code == 404
    assert r.json()["error"] == "not_found"


def test_the_page_routes_stay_out_of_the_openapi(client: TestClient) -> None:
    paths = client.get("/openapi.json").json()["paths"]
    assert "/v1/dashboard/fleet" in paths and "/v1/dashboard/hails" in paths
    assert not [p for p in paths if p.startswith("/dashboard")]


def test_the_fleet_shows_each_vehicle_with_its_order(client: TestClient) -> None:
    assert client.get("/v1/dashboard/fleet").json() == []
    unplaced, _ = register(client, "unplaced")
    placed, auth = register(client, "placed")
    node = client.get("/v1/network").json()["nodes"][4]["id"]
    _post(
        client,
        placed,
        auth,
        {
            "seq": 1,
            "event_time": 50.0,
            "status": {"node": node, "state": "free", "time": 50.0, "x": 1.5, "y": -2.5},
        },
    )
    order = client.get(f"/v1/vehicles/{placed}/assignment", headers=auth).json()

    fleet = {v["id"]: v for v in client.get("/v1/dashboard/fleet").json()}
    assert set(fleet) == {unplaced, placed}
    assert fleet[unplaced]["kind"] == "idle"
    assert fleet[unplaced]["node"] is None and fleet[unplaced]["route"] == []
    mine = fleet[placed]
    assert (mine["name"], mine["state"], mine["node"]) == ("placed", "free", node)
    assert (mine["x"], mine["y"], mine["state_time"]) == (1.5, -2.5, 50.0)
    assert mine["kind"] == order["kind"]
    assert mine["route"] == order["route"]
    assert mine["target"] == order["node"]
    assert (mine["horizon"], mine["version"]) == (order["horizon"], order["version"])


def test_a_vehicle_driving_a_route_shows_the_route(client: TestClient) -> None:
    net = client.get("/v1/network").json()
    nodes = [n["id"] for n in net["nodes"]]
    vehicles = [register(client, f"s{i}") for i in range(4)]
    # An hour on every link with nobody seen: few customers expected, so vehicles explore.
    quiet = [
        {"link": link["id"], "pedestrians": 0, "window_s": 3600.0, "time": 1.0}
        for link in net["links"]
    ]
    _post(client, *vehicles[0], {"seq": 99, "event_time": 2.0, "link_counts": quiet})
    for i, (vid, auth) in enumerate(vehicles):
        _post(
            client,
            vid,
            auth,
            {
                "seq": 1,
                "event_time": 10.0 + i,
                "status": {"node": nodes[i], "state": "free", "time": 10.0 + i},
            },
        )
    orders = {
        vid: client.get(f"/v1/vehicles/{vid}/assignment", headers=auth).json()
        for vid, auth in vehicles
    }
    fleet = {v["id"]: v for v in client.get("/v1/dashboard/fleet").json()}
    for vid, order in orders.items():
        assert (fleet[vid]["kind"], fleet[vid]["route"]) == (order["kind"], order["route"])
    routes = [v for v in fleet.values() if v["kind"] == "route"]
    assert routes, "with few customers expected, some vehicle explores"
    links = {link["id"] for link in net["links"]}
    assert all(routes[0]["route"]) and set(routes[0]["route"]) <= links


def test_hails_are_summed_per_horizon(client: TestClient) -> None:
    assert client.get("/v1/dashboard/hails").json() == []
    vid, auth = register(client)
    a, b = (n["id"] for n in client.get("/v1/network").json()["nodes"][:2])
    _post(
        client,
        vid,
        auth,
        {
            "seq": 1,
            "event_time": 20.0,
            "pickups": [{"node": a, "time": 10.0}, {"node": b, "time": 15.0}],
        },
    )
    _post(
        client, vid, auth, {"seq": 2, "event_time": 950.0, "pickups": [{"node": a, "time": 940.0}]}
    )
    assert client.get("/v1/dashboard/hails").json() == [
        {"horizon": 0, "horizon_start": 0.0, "served": 2},
        {"horizon": 3, "horizon_start": 900.0, "served": 1},
    ]
    assert client.get("/v1/dashboard/hails", params={"limit": 1}).json() == [
        {"horizon": 3, "horizon_start": 900.0, "served": 1},
    ]
    assert client.get("/v1/dashboard/hails", params={"limit": 0}).status_code == 422


@pytest.mark.parametrize("limit", [0, -1, 1.5, True, "3"])
def test_hails_per_horizon_names_a_bad_limit(limit: Any) -> None:
    with pytest.raises(ValueError, match="limit"):
        service.hails_per_horizon(None, None, limit=limit)  # type: ignore[arg-type]
