"""``/v1/network``: reading and (admin only) replacing the network."""

from __future__ import annotations

from typing import Any

import pytest
from fastapi.testclient import TestClient

from app.engine import grid_network
from app.scenarios import paper_campus_network_data
from tests.conftest import VIEW, register


def _ring(n: int = 3) -> dict[str, Any]:
    return {
        "name": "ring",
        "nodes": [{"id": f"r{i}", "x": 50.0 * i, "y": 0.0} for i in range(n)],
        "links": [
            {"origin": f"r{i}", "destination": f"r{(i + 1) % n}", "length": 60.0, "kind": "street"}
            for i in range(n)
        ],
    }


def _batch(seq: int, link: str, node: str, time: float) -> dict[str, Any]:
    return {
        "seq": seq,
        "event_time": time,
        "link_counts": [{"link": link, "pedestrians": 4, "window_s": 20.0, "time": time}],
        "node_observations": [{"node": node, "non_customers": 3, "window_s": 30.0, "time": time}],
        "pickups": [{"node": node, "time": time}],
        "status": {"node": node, "state": "free", "time": time},
    }


def test_the_default_network_is_the_paper_campus(client: TestClient) -> None:
    r = client.get("/v1/network")
    assert r.status_code == 200
    net = r.json()
    expected = paper_campus_network_data(2017)
    assert (net["id"], net["name"], net["n_nodes"], net["n_links"]) == (1, "paper-campus", 33, 106)
    assert [n["id"] for n in net["nodes"]] == [str(n["id"]) for n in expected["nodes"]]
    assert len(net["links"]) == 106
    assert len({link["id"] for link in net["links"]}) == 106


def test_the_admin_replaces_the_network(client: TestClient, admin: dict[str, str]) -> None:
    r = client.put("/v1/network", json=_ring(), headers=admin)
    assert r.status_code == 200, r.text
    body = r.json()
    assert (body["id"], body["name"], body["n_nodes"], body["n_links"]) == (2, "ring", 3, 3)
    assert [link["id"] for link in body["links"]] == ["r0->r1", "r1->r2", "r2->r0"]
    assert client.get("/v1/network").json() == body
    grid = client.put("/v1/network", json=grid_network(3, 3).to_dict(), headers=admin).json()
    assert (grid["id"], grid["name"], grid["n_nodes"]) == (3, "network", 9)


@pytest.mark.parametrize(
    ("headers", "status"),
    [({}, 401), ({"Authorization": "Bearer wrong"}, 401), ("vehicle", 403), (VIEW, 403)],
    ids=["none", "wrong", "vehicle-token", "viewer-token"],
)
def test_only_the_admin_replaces_the_network(
    client: TestClient, headers: dict[str, str] | str, status: int
) -> None:
    if headers == "vehicle":
        headers = register(client)[1]
    assert isinstance(headers, dict)
    r = client.put("/v1/network", json=_ring(), headers=headers)
    assert r.status_code == status
    assert r.json()["error"] == {401: "unauthorized", 403: "forbidden"}[status]
    assert client.get("/v1/network").json()["id"] == 1


def _broken(change: str) -> dict[str, Any]:
    net = _ring()
    if change == "unknown-node":
        net["links"][0]["destination"] = "nowhere"
    elif change == "duplicate-node":
        net["nodes"][1]["id"] = "r0"
    elif change == "self-loop":
        net["links"][1]["destination"] = "r1"
    elif change == "not-strongly-connected":
        net["links"] = net["links"][:2]
    elif change == "duplicate-link":
        net["links"].append(dict(net["links"][0]))
    elif change == "negative-length":
        net["links"][2]["length"] = -1.0
    elif change == "unknown-kind":
        net["links"][2]["kind"] = "canal"
    elif change == "one-node":
        net["nodes"] = net["nodes"][:1]
    elif change == "extra-field":
        net["nodes"][0]["z"] = 1.0
    elif change == "nul-in-name":
        net["name"] = "ring\x00"
    return net


@pytest.mark.parametrize(
    ("change", "field", "named"),
    [
        ("unknown-node", "network", "unknown destination node 'nowhere'"),
        ("duplicate-node", "network", "duplicate node id 'r0' (nodes[1])"),
        ("self-loop", "network", "link 'r1->r1' is a self-loop"),
        ("not-strongly-connected", "network", "not strongly connected"),
        ("duplicate-link", "network", "duplicate link id 'r0->r1'"),
        ("negative-length", "links[2].length", "links[2].length"),
        ("unknown-kind", "links[2].kind", "links[2].kind"),
        ("one-node", "nodes", "nodes"),
        ("extra-field", "nodes[0].z", "nodes[0].z"),
        ("nul-in-name", "name", "name"),
    ],
)
def test_an_invalid_network_is_refused_naming_the_item(
    client: TestClient, admin: dict[str, str], change: str, field: str, named: str
) -> None:
    before = client.get("/v1/network").json()
    r = client.put("/v1/network", json=_broken(change), headers=admin)
    assert r.status_code == 422, r.text
    assert r.json()["error"] == "invalid"
    assert r.json()["field"] == field
    assert named in r.json()["message"]
    assert client.get("/v1/network").json() == before


def test_a_nan_coordinate_is_refused(client: TestClient, admin: dict[str, str]) -> None:
    text = (
        '{"nodes": [{"id": "a", "x": NaN, "y": 0}, {"id": "b", "x": 0, "y": 1}], "links": ['
        '{"origin": "a", "destination": "b", "length": 1, "kind": "path"},'
        '{"origin": "b", "destination": "a", "length": 1, "kind": "path"}]}'
    )
    r = client.put(
        "/v1/network", content=text, headers={**admin, "content-type": "application/json"}
    )
    assert r.status_code == 422
    assert r.json()["field"] == "nodes[0].x"
    assert client.get("/v1/network").json()["id"] == 1


def test_after_a_replacement_the_posteriors_restart_from_the_prior(
    client: TestClient, admin: dict[str, str]
) -> None:
    campus = client.get("/v1/network").json()
    link, node = campus["links"][0]["id"], campus["nodes"][0]["id"]
    vid, auth = register(client)
    r = client.post(
        f"/v1/vehicles/{vid}/observations", json=_batch(1, link, node, 10.0), headers=auth
    )
    assert r.status_code == 200, r.text
    seen = next(p for p in client.get("/v1/posteriors/links").json() if p["link"] == link)
    assert (seen["alpha"], seen["beta"]) == (5.0, 80.0)
    assert client.get("/v1/counters").json() == [{"node": node, "horizon": 0, "served": 1}]

    # The same campus, loaded again, is a new network: it starts from the prior too.
    data = {"name": "campus again", **paper_campus_network_data(2017)}
    assert client.put("/v1/network", json=data, headers=admin).status_code == 200
    links = client.get("/v1/posteriors/links").json()
    assert len(links) == 106
    assert {(p["alpha"], p["beta"], p["pedestrians"], p["observed_s"]) for p in links} == {
        (1.0, 60.0, 0, 0.0)
    }
    nodes = client.get("/v1/posteriors/nodes").json()
    assert {(p["a"], p["b"], p["customers"], p["non_customers"]) for p in nodes} == {
        (1.0, 1.0, 0, 0)
    }
    assert client.get("/v1/counters").json() == []


def test_after_a_replacement_vehicles_are_unplaced_until_they_report(
    client: TestClient, admin: dict[str, str]
) -> None:
    campus = client.get("/v1/network").json()
    vid, auth = register(client)
    node = campus["nodes"][20]["id"]  # index 20: beyond the ring's three nodes
    r = client.post(
        f"/v1/vehicles/{vid}/observations",
        json=_batch(1, campus["links"][0]["id"], node, 10.0),
        headers=auth,
    )
    assert r.status_code == 200, r.text
    assert client.get("/v1/vehicles").json()[0]["node"] == node
    assert client.put("/v1/network", json=_ring(), headers=admin).status_code == 200

    assert client.get("/v1/vehicles").json()[0]["node"] is None
    order = client.get(f"/v1/vehicles/{vid}/assignment", headers=auth)
    assert order.status_code == 200
    assert (order.json()["kind"], order.json()["node"]) == ("idle", None)
    assert client.get("/v1/plan").json()["vehicles"] == {}
    # Observations naming the old network's ids are refused; the new ones place the vehicle.
    old = client.post(
        f"/v1/vehicles/{vid}/observations",
        json={"seq": 2, "event_time": 20.0, "status": {"node": node, "state": "free", "time": 20}},
        headers=auth,
    )
    assert old.status_code == 422 and old.json()["field"] == "status.node"
    new = client.post(
        f"/v1/vehicles/{vid}/observations",
        json={"seq": 2, "event_time": 20.0, "status": {"node": "r1", "state": "free", "time": 20}},
        headers=auth,
    )
    assert new.status_code == 200, new.text
    assert client.get("/v1/vehicles").json()[0]["node"] == "r1"
    # Placed on the ring: it waits at a ring node or drives a route starting where it is.
    order = client.get(f"/v1/vehicles/{vid}/assignment", headers=auth).json()
    assert order["kind"] in ("wait", "route"), order
    if order["kind"] == "wait":
        assert order["node"] in ("r0", "r1", "r2")
    else:
        assert order["route"][0] == "r1->r2"
