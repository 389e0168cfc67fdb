"""The dashboard's page, its static files and its two reads (no browser)."""

from __future__ import annotations

from typing import Any

import pytest
from fastapi.testclient import TestClient

from app.dashboard import service
from app.dashboard.endpoints import ASSETS
from app.engine.network import grid_network
from app.main import create_app
from app.store import OrderRow
from tests.conftest import ViewerClient, make_settings, register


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
    assert (fleet[unplaced]["activity"], fleet[unplaced]["activity_node"]) == ("idle", None)
    mine = fleet[placed]
    assert (mine["name"], mine["state"], mine["node"]) == ("placed", "free", node)
    assert (mine["x"], mine["y"], mine["state_time"]) == (1.5, -2.5, 50.0)
    assert mine["kind"] == order["kind"]
    assert mine["route"] == order["route"]
    assert mine["target"] == order["node"]
    assert (mine["horizon"], mine["version"]) == (order["horizon"], order["version"])
    if order["kind"] == "wait":
        want = "waiting" if order["node"] == node else "driving"
        assert (mine["activity"], mine["activity_node"]) == (want, order["node"])


def test_a_vehicle_told_to_wait_is_driving_until_it_reports_from_the_node(
    client: TestClient,
) -> None:
    nodes = [n["id"] for n in client.get("/v1/network").json()["nodes"]]
    vid, auth = register(client, "driver")
    status = {"node": nodes[0], "state": "free", "time": 10.0}
    _post(client, vid, auth, {"seq": 1, "event_time": 10.0, "status": status})
    order = client.get(f"/v1/vehicles/{vid}/assignment", headers=auth).json()
    assert order["kind"] == "wait", "under the flat prior every node is worth a waiting vehicle"
    target = order["node"]
    elsewhere = next(n for n in nodes if n != target)

    def mine() -> dict[str, Any]:
        fleet: list[dict[str, Any]] = client.get("/v1/dashboard/fleet").json()
        return next(v for v in fleet if v["id"] == vid)

    _post(
        client, vid, auth, {"seq": 2, "event_time": 20.0, "status": {**status, "node": elsewhere}}
    )
    assert (mine()["kind"], mine()["target"]) == ("wait", target)
    assert (mine()["activity"], mine()["activity_node"]) == ("driving", target)
    _post(client, vid, auth, {"seq": 3, "event_time": 30.0, "status": {**status, "node": target}})
    assert (mine()["activity"], mine()["activity_node"]) == ("waiting", target)
    serving = {**status, "node": target, "state": "serving", "time": 40.0}
    _post(client, vid, auth, {"seq": 4, "event_time": 40.0, "status": serving})
    assert (mine()["activity"], mine()["activity_node"]) == ("serving", None)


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
    # None has driven a link yet: the whole route is ahead, to its last link's destination.
    destination = {link["id"]: link["destination"] for link in net["links"]}
    for v in routes:
        assert (v["activity"], v["route_ahead"]) == ("exploring", v["route"])
        assert v["activity_node"] == destination[v["route"][-1]]


def _order(kind: Any, node: int | None = None, route: tuple[int, ...] = ()) -> OrderRow:
    return OrderRow("v", 0, kind, node, route, 1)


def test_the_activity_of_each_report_and_order() -> None:
    net = grid_network(2, 2)
    dest = net.link_destination
    # A route of two links from node 0: the link out of 0, then one out of its destination.
    first = next(i for i in range(net.n_links) if int(net.link_origin[i]) == 0)
    second = next(
        i
        for i in range(net.n_links)
        if int(net.link_origin[i]) == int(dest[first]) and int(dest[i]) != 0
    )
    route = _order("route", route=(first, second))
    end = int(dest[second])
    assert service.activity("free", 0, route, None, net) == ("exploring", end, (first, second))
    assert service.activity("free", int(dest[first]), route, first, net) == (
        "exploring",
        end,
        (second,),
    )
    assert service.activity("free", end, route, second, net) == ("idle", None, ())
    assert service.activity("free", 2, _order("wait", 1), None, net) == ("driving", 1, ())
    assert service.activity("free", 1, _order("wait", 1), None, net) == ("waiting", 1, ())
    assert service.activity("serving", 1, _order("wait", 1), None, net) == ("serving", None, ())
    assert service.activity("serving", 1, _order("serve"), None, net) == ("serving", None, ())
    # Dropped off (free again) with the serve order still stored: nothing to carry out.
    assert service.activity("free", 1, _order("serve"), None, net) == ("idle", None, ())
    assert service.activity("free", 1, _order("idle"), None, net) == ("idle", None, ())
    assert service.activity("free", None, _order("wait", 1), None, net) == ("idle", None, ())
    assert service.activity("free", 1, None, None, net) == ("idle", None, ())


def test_hails_are_summed_per_horizon(client: TestClient) -> None:
    # Before any report: the clock's first horizon, none served.
    assert client.get("/v1/dashboard/hails").json() == [
        {"horizon": 0, "horizon_start": 0.0, "served": 0}
    ]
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
    # Every horizon from the first to the current one (the clock's, 950 s), none served too.
    assert client.get("/v1/dashboard/hails").json() == [
        {"horizon": 0, "horizon_start": 0.0, "served": 2},
        {"horizon": 1, "horizon_start": 300.0, "served": 0},
        {"horizon": 2, "horizon_start": 600.0, "served": 0},
        {"horizon": 3, "horizon_start": 900.0, "served": 1},
    ]
    assert client.get("/v1/dashboard/hails", params={"limit": 2}).json() == [
        {"horizon": 2, "horizon_start": 600.0, "served": 0},
        {"horizon": 3, "horizon_start": 900.0, "served": 1},
    ]
    assert client.get("/v1/dashboard/hails", params={"limit": 0}).status_code == 422
    # The horizons with hails alone, as the store keeps them.
    with client.app.state.runtime.stores.read() as store:  # type: ignore[attr-defined]
        assert [h.model_dump() for h in service.hails_per_horizon(store, 300.0)] == [
            {"horizon": 0, "horizon_start": 0.0, "served": 2},
            {"horizon": 3, "horizon_start": 900.0, "served": 1},
        ]


def test_hails_start_at_the_first_horizon_the_clock_can_plan(sqlite_url: str) -> None:
    settings = make_settings(sqlite_url, clock_start_s=3000.0)
    with ViewerClient(create_app(settings, migrate_on_start=False)) as client:
        first = [{"horizon": 10, "horizon_start": 3000.0, "served": 0}]
        assert client.get("/v1/dashboard/hails").json() == first
        vid, auth = register(client)
        node = client.get("/v1/network").json()["nodes"][0]["id"]
        body = {"seq": 1, "event_time": 3650.0, "pickups": [{"node": node, "time": 3640.0}]}
        _post(client, vid, auth, body)
        assert client.get("/v1/dashboard/hails").json() == [
            *first,
            {"horizon": 11, "horizon_start": 3300.0, "served": 0},
            {"horizon": 12, "horizon_start": 3600.0, "served": 1},
        ]


@pytest.mark.parametrize("limit", [0, -1, 1.5, True, "3"])
def test_hails_per_horizon_names_a_bad_limit(limit: Any) -> None:
    with pytest.raises(ValueError, match="limit"):
        service.hails_per_horizon(None, None, limit=limit)  # type: ignore[arg-type]
    with pytest.raises(ValueError, match="limit"):
        service.hails_series(None, 300.0, limit=limit)  # type: ignore[arg-type]


@pytest.mark.parametrize(
    ("horizon_s", "clock_start_s", "name"),
    [(0.0, 0.0, "horizon_s"), (-1.0, 0.0, "horizon_s"), (300.0, float("inf"), "clock_start_s")],
)
def test_hails_series_names_a_bad_argument(
    horizon_s: float, clock_start_s: float, name: str
) -> None:
    with pytest.raises(ValueError, match=name):
        service.hails_series(None, horizon_s, clock_start_s=clock_start_s)  # type: ignore[arg-type]
