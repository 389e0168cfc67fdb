"""Accepting observation batches: applied whole, counted once, bad input changes nothing."""

from __future__ import annotations

from typing import Any

from fastapi.testclient import TestClient

from tests.conftest import register


def _ids(client: TestClient) -> tuple[list[str], list[str]]:
    net = client.get("/v1/network").json()
    return [n["id"] for n in net["nodes"]], [link["id"] for link in net["links"]]


def _batch(seq: int, link: str, node: str, **extra: Any) -> dict[str, Any]:
    body: dict[str, Any] = {
        "seq": seq,
        "event_time": 10.0 * seq,
        "link_counts": [{"link": link, "pedestrians": 3, "window_s": 12.5, "time": 10.0 * seq}],
        "node_observations": [
            {"node": node, "non_customers": 2, "window_s": 30.0, "time": 10.0 * seq}
        ],
        "status": {"node": node, "state": "free", "time": 10.0 * seq},
    }
    body.update(extra)
    return body


def _link_post(client: TestClient, link: str) -> dict[str, Any]:
    rows = client.get("/v1/posteriors/links").json()
    return next(r for r in rows if r["link"] == link)


def _node_post(client: TestClient, node: str) -> dict[str, Any]:
    rows = client.get("/v1/posteriors/nodes").json()
    return next(r for r in rows if r["node"] == node)


def test_a_batch_updates_the_posteriors_by_the_papers_formulas(client: TestClient) -> None:
    nodes, links = _ids(client)
    vid, auth = register(client)
    r = client.post(
        f"/v1/vehicles/{vid}/observations", json=_batch(1, links[0], nodes[0]), headers=auth
    )
    assert r.status_code == 200, r.text
    assert r.json() == {"seq": 1, "duplicate": False, "observations": 3, "clock": 10.0}
    post = _link_post(client, links[0])
    # Gamma(1, 60 s) prior: alpha = 1 + m, beta = 60 + t.
    assert (post["alpha"], post["beta"]) == (4.0, 72.5)
    node = _node_post(client, nodes[0])
    assert (node["a"], node["b"]) == (1.0, 3.0)


def test_a_retry_is_acknowledged_and_counted_once(client: TestClient) -> None:
    nodes, links = _ids(client)
    vid, auth = register(client)
    body = _batch(1, links[0], nodes[0])
    first = client.post(f"/v1/vehicles/{vid}/observations", json=body, headers=auth)
    again = client.post(f"/v1/vehicles/{vid}/observations", json=body, headers=auth)
    assert first.status_code == again.status_code == 200
    assert again.json()["duplicate"] is True
    assert _link_post(client, links[0])["pedestrians"] == 3
    changed = {**body, "event_time": 11.0}
    conflict = client.post(f"/v1/vehicles/{vid}/observations", json=changed, headers=auth)
    assert conflict.status_code == 409
    assert conflict.json()["field"] == "seq"
    assert _link_post(client, links[0])["pedestrians"] == 3


def test_a_bad_item_rejects_the_whole_batch(client: TestClient) -> None:
    nodes, links = _ids(client)
    vid, auth = register(client)
    body = _batch(1, links[0], nodes[0])
    body["link_counts"].append(
        {"link": "no-such-link", "pedestrians": 1, "window_s": 1.0, "time": 1.0}
    )
    r = client.post(f"/v1/vehicles/{vid}/observations", json=body, headers=auth)
    assert r.status_code == 422
    assert r.json()["field"] == "link_counts[1].link"
    assert _link_post(client, links[0])["pedestrians"] == 0
    assert _node_post(client, nodes[0])["non_customers"] == 0
    # The rejected sequence number is still free.
    ok = client.post(
        f"/v1/vehicles/{vid}/observations", json=_batch(1, links[0], nodes[0]), headers=auth
    )
    assert ok.status_code == 200 and ok.json()["duplicate"] is False


def test_invalid_values_name_the_field(client: TestClient) -> None:
    nodes, links = _ids(client)
    vid, auth = register(client)
    cases = [
        (
            {"link_counts": [{"link": links[0], "pedestrians": -1, "window_s": 1, "time": 1}]},
            "link_counts[0].pedestrians",
        ),
        (
            {"link_counts": [{"link": links[0], "pedestrians": 1, "window_s": 0, "time": 1}]},
            "link_counts[0].window_s",
        ),
        (
            {
                "node_observations": [
                    {"node": "nowhere", "non_customers": 1, "window_s": 1, "time": 1}
                ]
            },
            "node_observations[0].node",
        ),
        ({"pickups": [{"node": nodes[0], "time": 99.0}]}, "pickups[0].time"),
        ({"event_time": -5.0}, "event_time"),
    ]
    for extra, field in cases:
        r = client.post(
            f"/v1/vehicles/{vid}/observations",
            json=_batch(1, links[0], nodes[0], **extra),
            headers=auth,
        )
        assert r.status_code == 422, (extra, r.text)
        assert r.json()["field"] == field, r.json()
    nan = '{"seq": 1, "event_time": NaN}'
    r = client.post(
        f"/v1/vehicles/{vid}/observations",
        content=nan,
        headers={**auth, "content-type": "application/json"},
    )
    assert r.status_code == 422
    r = client.post(
        f"/v1/vehicles/{vid}/observations",
        content=b"{not json",
        headers={**auth, "content-type": "application/json"},
    )
    assert r.status_code == 422 and r.json()["field"] == "body"
    assert _link_post(client, links[0])["pedestrians"] == 0


def test_event_times_far_ahead_of_the_clock_are_rejected(client: TestClient) -> None:
    nodes, links = _ids(client)
    vid, auth = register(client)
    assert (
        client.post(
            f"/v1/vehicles/{vid}/observations", json=_batch(1, links[0], nodes[0]), headers=auth
        ).status_code
        == 200
    )
    far = _batch(2, links[0], nodes[0])
    for key in ("event_time",):
        far[key] = 1e9
    for item in far["link_counts"] + far["node_observations"]:
        item["time"] = 1e9
    far["status"]["time"] = 1e9
    r = client.post(f"/v1/vehicles/{vid}/observations", json=far, headers=auth)
    assert r.status_code == 422 and r.json()["field"] == "event_time"


def test_oversized_batches_are_refused(client: TestClient) -> None:
    _nodes, links = _ids(client)
    vid, auth = register(client)
    item = {"link": links[0], "pedestrians": 1, "window_s": 1.0, "time": 1.0}
    body = {"seq": 1, "event_time": 1.0, "link_counts": [item] * 1001}
    r = client.post(f"/v1/vehicles/{vid}/observations", json=body, headers=auth)
    assert r.status_code == 413
    assert _link_post(client, links[0])["pedestrians"] == 0
    huge = b'{"seq": 1, "event_time": 1.0, "link_counts": [' + b" " * 3_000_000 + b"]}"
    r = client.post(
        f"/v1/vehicles/{vid}/observations",
        content=huge,
        headers={**auth, "content-type": "application/json"},
    )
    assert r.status_code == 413


def test_tokens_guard_every_write(client: TestClient, admin: dict[str, str]) -> None:
    nodes, links = _ids(client)
    vid, auth = register(client, "a")
    _other, other_auth = register(client, "b")
    body = _batch(1, links[0], nodes[0])
    url = f"/v1/vehicles/{vid}/observations"
    assert client.post(url, json=body).status_code == 401
    assert client.post(url, json=body, headers={"Authorization": "Bearer nope"}).status_code == 401
    assert client.post(url, json=body, headers=other_auth).status_code == 403
    assert client.post(url, json=body, headers=admin).status_code == 401
    assert client.post("/v1/vehicles", json={"name": "x"}).status_code == 401
    assert client.post("/v1/vehicles", json={"name": "x"}, headers=auth).status_code == 401
    assert (
        client.put("/v1/network", json={"nodes": [], "links": []}, headers=auth).status_code == 401
    )
    assert _link_post(client, links[0])["pedestrians"] == 0


def test_pickups_count_hails_and_free_slots_are_refilled(client: TestClient) -> None:
    nodes, _links = _ids(client)
    a, auth_a = register(client, "a")
    b, auth_b = register(client, "b")
    for vid, auth, node in ((a, auth_a, nodes[0]), (b, auth_b, nodes[5])):
        body = {"seq": 1, "event_time": 1.0, "status": {"node": node, "state": "free", "time": 1.0}}
        assert (
            client.post(f"/v1/vehicles/{vid}/observations", json=body, headers=auth).status_code
            == 200
        )
    first = client.get(f"/v1/vehicles/{a}/assignment", headers=auth_a).json()
    assert first["kind"] in ("wait", "route")
    pickup = {"seq": 2, "event_time": 5.0, "pickups": [{"node": nodes[0], "time": 4.0}]}
    assert (
        client.post(f"/v1/vehicles/{a}/observations", json=pickup, headers=auth_a).status_code
        == 200
    )
    served = client.get(f"/v1/vehicles/{a}/assignment", headers=auth_a).json()
    assert served["kind"] == "serve" and served["version"] > first["version"]
    assert client.get("/v1/counters").json() == [{"node": nodes[0], "horizon": 0, "served": 1}]
    assert _node_post(client, nodes[0])["customers"] == 1
    plan = client.get("/v1/plan").json()
    other = client.get(f"/v1/vehicles/{b}/assignment", headers=auth_b).json()
    if plan["vehicles"]:
        assert other["kind"] == "wait" and other["node"] in plan["vehicles"]


def test_the_ingest_counter_counts_each_committed_observation_once(client: TestClient) -> None:
    nodes, links = _ids(client)
    vid, auth = register(client)
    registry = client.app.state.runtime.metrics.registry  # type: ignore[attr-defined]

    def counted() -> float:
        return registry.get_sample_value("hailfleet_observations_ingested_total") or 0.0

    url = f"/v1/vehicles/{vid}/observations"
    assert client.post(url, json=_batch(1, links[0], nodes[0]), headers=auth).status_code == 200
    assert counted() == 3  # a link count, a node observation, a status
    assert client.post(url, json=_batch(1, links[0], nodes[0]), headers=auth).json()["duplicate"]
    bad = _batch(2, "nowhere", nodes[0])
    assert client.post(url, json=bad, headers=auth).status_code == 422
    assert counted() == 3
