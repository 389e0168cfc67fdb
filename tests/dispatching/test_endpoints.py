"""The dispatcher's reads: plan, posteriors, forecasts, counters; and who may read them."""

from __future__ import annotations

from collections.abc import Iterator
from typing import Any

import numpy as np
import pytest
from fastapi.testclient import TestClient

from app.engine import Beliefs, Network, Prior, arrival_cdf, arrival_pmf
from app.main import create_app
from app.settings import Settings
from tests.conftest import ADMIN, ViewerClient, make_settings, register

READS = [
    "/v1/network",
    "/v1/vehicles",
    "/v1/plan",
    "/v1/posteriors/links",
    "/v1/posteriors/nodes",
    "/v1/nodes/n00/forecast",
    "/v1/counters",
]


def _net(client: TestClient) -> dict[str, Any]:
    net: dict[str, Any] = client.get("/v1/network").json()
    return net


def _post(client: TestClient, vid: str, auth: dict[str, str], body: dict[str, Any]) -> None:
    r = client.post(f"/v1/vehicles/{vid}/observations", json=body, headers=auth)
    assert r.status_code == 200, r.text


def _status(seq: int, node: str, time: float, **extra: Any) -> dict[str, Any]:
    return {
        "seq": seq,
        "event_time": time,
        "status": {"node": node, "state": "free", "time": time},
        **extra,
    }


def _observed(client: TestClient) -> tuple[dict[str, Any], str, str]:
    """Some pedestrians on the links out of node 0 and a pickup there."""
    net = _net(client)
    node = net["nodes"][0]["id"]
    out = [link["id"] for link in net["links"] if link["origin"] == node]
    vid, auth = register(client)
    counts = [
        {"link": link, "pedestrians": 2 + i, "window_s": 40.0, "time": 10.0}
        for i, link in enumerate(out)
    ]
    _post(
        client,
        vid,
        auth,
        _status(
            1,
            node,
            10.0,
            link_counts=counts,
            node_observations=[{"node": node, "non_customers": 6, "window_s": 10.0, "time": 10}],
            pickups=[{"node": node, "time": 10.0}],
        ),
    )
    return net, node, out[0]


# -- the plan -------------------------------------------------------------------------


def test_the_first_plan_has_nobody_to_place(client: TestClient) -> None:
    r = client.get("/v1/plan")
    assert r.status_code == 200
    plan = r.json()
    assert (plan["horizon"], plan["horizon_start"], plan["horizon_end"]) == (0, 0.0, 300.0)
    assert (plan["planner"], plan["eta"], plan["vehicles"]) == ("chance_constrained", 0.9, {})
    assert plan["compute_ms"] >= 0


def test_the_plan_places_the_free_vehicles(client: TestClient) -> None:
    nodes = [n["id"] for n in _net(client)["nodes"]]
    for i, node in enumerate((nodes[2], nodes[9])):
        vid, auth = register(client, f"v{i}")
        _post(client, vid, auth, _status(1, node, 10.0))
    plan = client.get("/v1/plan").json()
    assert plan["horizon"] == 0
    assert sum(plan["vehicles"].values()) == 2
    assert set(plan["vehicles"]) <= set(nodes)
    assert all(count >= 1 for count in plan["vehicles"].values())


def test_the_plan_follows_the_next_horizon(client: TestClient) -> None:
    node = _net(client)["nodes"][4]["id"]
    vid, auth = register(client)
    _post(client, vid, auth, _status(1, node, 10.0))
    assert client.get("/v1/plan").json()["horizon"] == 0
    _post(client, vid, auth, _status(2, node, 610.0))
    plan = client.get("/v1/plan").json()
    assert (plan["horizon"], plan["horizon_start"], plan["horizon_end"]) == (2, 600.0, 900.0)
    assert sum(plan["vehicles"].values()) == 1
    order = client.get(f"/v1/vehicles/{vid}/assignment", headers=auth).json()
    assert (order["horizon"], order["horizon_start"]) == (2, 600.0)


def test_the_configured_planner_is_reported(sqlite_url: str) -> None:
    settings = make_settings(sqlite_url, planner="expected_value", horizon_s=120.0)
    with ViewerClient(create_app(settings, migrate_on_start=False)) as client:
        plan = client.get("/v1/plan").json()
    assert (plan["planner"], plan["eta"], plan["horizon_end"]) == ("expected_value", None, 120.0)


# -- posteriors -----------------------------------------------------------------------


def test_link_posteriors_start_at_the_prior(client: TestClient) -> None:
    net = _net(client)
    rows = client.get("/v1/posteriors/links").json()
    assert [r["link"] for r in rows] == [link["id"] for link in net["links"]]
    for r in rows:
        assert (r["alpha"], r["beta"], r["pedestrians"], r["observed_s"]) == (1.0, 60.0, 0, 0.0)
        assert r["mean"] == pytest.approx(1 / 60, rel=1e-12)
        assert r["variance"] == pytest.approx(1 / 3600, rel=1e-12)


def test_link_posteriors_add_the_counts(client: TestClient) -> None:
    _, _, link = _observed(client)
    row = next(r for r in client.get("/v1/posteriors/links").json() if r["link"] == link)
    assert (row["alpha"], row["beta"], row["pedestrians"], row["observed_s"]) == (
        3.0,
        100.0,
        2,
        40.0,
    )
    assert row["mean"] == pytest.approx(0.03, rel=1e-12)
    assert row["variance"] == pytest.approx(3.0 / 100.0**2, rel=1e-12)


def test_node_posteriors_are_the_engines(client: TestClient) -> None:
    net, node, _link = _observed(client)
    links = client.get("/v1/posteriors/links").json()
    rows = client.get("/v1/posteriors/nodes").json()
    assert [r["node"] for r in rows] == [n["id"] for n in net["nodes"]]
    engine_net = Network.from_dict(net)
    beliefs = Beliefs(
        link_alpha=np.array([r["alpha"] for r in links]),
        link_beta=np.array([r["beta"] for r in links]),
        node_a=np.array([r["a"] for r in rows]),
        node_b=np.array([r["b"] for r in rows]),
    )
    # The paper's planner (the client's): node rates from the links alone.
    alpha, beta = beliefs.node_rates(engine_net.link_origin)
    np.testing.assert_allclose([r["alpha"] for r in rows], alpha, rtol=1e-12)
    np.testing.assert_allclose([r["beta"] for r in rows], beta, rtol=1e-12)
    for r in rows:
        assert r["rate_mean"] == pytest.approx(r["alpha"] / r["beta"], rel=1e-12)
        assert r["rate_variance"] == pytest.approx(r["alpha"] / r["beta"] ** 2, rel=1e-12)
        assert r["fraction_mean"] == pytest.approx(r["a"] / (r["a"] + r["b"]), rel=1e-12)
        expected = r["fraction_mean"] * r["rate_mean"] * 300.0
        assert r["expected_customers"] == pytest.approx(expected, rel=1e-12)
    seen = next(r for r in rows if r["node"] == node)
    assert (seen["a"], seen["b"], seen["customers"], seen["non_customers"]) == (2.0, 7.0, 1, 6)
    assert seen["observed_s"] == 10.0  # its one window
    assert {r["observed_s"] for r in rows if r["node"] != node} == {0.0}
    quiet = next(r for r in rows if r["node"] != node and r["customers"] == 0)
    assert (quiet["a"], quiet["b"]) == (1.0, 1.0)


@pytest.mark.parametrize(
    ("planner", "setting", "informed"),
    [
        ("served", True, True),
        ("served", False, False),
        ("chance_constrained", True, False),
    ],
    ids=["beyond-the-paper", "setting-off", "the-papers-planner"],
)
def test_an_empty_wait_lowers_the_node_rate(
    sqlite_url: str, planner: str, setting: bool, informed: bool
) -> None:
    """Ten minutes watched at a node with nobody seen: its pedestrian rate is its links'
    ``Gamma(alpha_n, beta_n)`` updated with 0 arrivals in 600 s, ``Gamma(alpha_n, beta_n +
    600)``, far below the links' one a minute; with HAILFLEET_NODE_WINDOW_RATES off, and for the
    paper's planners, the links' belief alone.  Other nodes keep their links' belief."""
    settings = make_settings(sqlite_url, planner=planner, node_window_rates=setting)
    with ViewerClient(create_app(settings, migrate_on_start=False)) as client:
        net = _net(client)
        node = net["nodes"][0]["id"]
        vid, auth = register(client)
        window = {"node": node, "non_customers": 0, "window_s": 600.0, "time": 600.0}
        _post(client, vid, auth, _status(1, node, 600.0, node_observations=[window]))
        rows = {r["node"]: r for r in client.get("/v1/posteriors/nodes").json()}
    watched, other = rows[node], rows[net["nodes"][1]["id"]]
    links = Beliefs.initial(len(net["links"]), len(net["nodes"]), prior=Prior(1.0, 60.0))
    alpha, beta = links.node_rates(Network.from_dict(net).link_origin)
    assert watched["observed_s"] == 600.0
    if informed:
        assert (watched["alpha"], watched["beta"]) == pytest.approx((alpha[0], beta[0] + 600.0))
        assert watched["rate_mean"] < alpha[0] / beta[0] / 5
    else:
        assert (watched["alpha"], watched["beta"]) == pytest.approx((alpha[0], beta[0]))
    assert (other["alpha"], other["beta"]) == pytest.approx((alpha[1], beta[1]))


# -- forecasts ------------------------------------------------------------------------


def test_a_forecast_is_the_engines_predictive_distribution(client: TestClient) -> None:
    _, node, _ = _observed(client)
    post = next(r for r in client.get("/v1/posteriors/nodes").json() if r["node"] == node)
    r = client.get(f"/v1/nodes/{node}/forecast", params={"max_count": 40})
    assert r.status_code == 200
    fc = r.json()
    assert (fc["node"], fc["horizon_s"]) == (node, 300.0)
    pmf, cdf = np.array(fc["pmf"]), np.array(fc["cdf"])
    assert pmf.shape == cdf.shape == (41,)
    args = (post["alpha"], post["beta"], post["a"], post["b"], 300.0, 40)
    np.testing.assert_allclose(pmf, arrival_pmf(*args), rtol=1e-12, atol=1e-300)
    np.testing.assert_allclose(cdf, arrival_cdf(*args), rtol=1e-12, atol=1e-300)
    assert np.all(pmf >= 0)
    assert np.all(np.diff(cdf) >= 0)
    np.testing.assert_allclose(cdf, np.cumsum(pmf), rtol=1e-9, atol=1e-15)
    assert cdf[-1] <= 1.0 + 1e-12


def test_a_forecast_far_enough_holds_all_the_mass(client: TestClient) -> None:
    fc = client.get("/v1/nodes/n05/forecast", params={"max_count": 1000}).json()
    assert len(fc["pmf"]) == 1001
    assert sum(fc["pmf"]) == pytest.approx(1.0, abs=1e-9)
    assert fc["cdf"][-1] == pytest.approx(1.0, abs=1e-9)
    short = client.get("/v1/nodes/n05/forecast").json()  # the default: counts 0..20
    assert len(short["pmf"]) == 21
    assert short["cdf"][-1] < 1.0 - 1e-6
    np.testing.assert_allclose(short["pmf"], fc["pmf"][:21], rtol=1e-9)


def test_a_forecast_of_an_unknown_node_is_404(client: TestClient) -> None:
    r = client.get("/v1/nodes/nowhere/forecast")
    assert r.status_code == 404
    assert r.json() == {"error": "not_found", "message": "no node 'nowhere'", "field": "node_id"}


@pytest.mark.parametrize("max_count", ["-1", "1001", "1.5", "many", ""])
def test_max_count_out_of_bounds_is_422(client: TestClient, max_count: str) -> None:
    r = client.get(f"/v1/nodes/n00/forecast?max_count={max_count}")
    assert r.status_code == 422
    assert r.json()["field"] == "max_count"
    assert "max_count" in r.json()["message"]


@pytest.mark.parametrize("max_count", [0, 1000])
def test_max_count_bounds_are_inclusive(client: TestClient, max_count: int) -> None:
    fc = client.get("/v1/nodes/n00/forecast", params={"max_count": max_count}).json()
    assert len(fc["pmf"]) == len(fc["cdf"]) == max_count + 1
    assert fc["pmf"][0] == fc["cdf"][0] > 0


# -- counters -------------------------------------------------------------------------


def test_counters_count_hails_per_node_and_horizon(client: TestClient) -> None:
    assert client.get("/v1/counters").json() == []
    nodes = [n["id"] for n in _net(client)["nodes"]]
    vid, auth = register(client)
    a, b = nodes[0], nodes[5]
    _post(client, vid, auth, _status(1, a, 20.0, pickups=[{"node": a, "time": 10.0}]))
    _post(client, vid, auth, _status(2, b, 40.0, pickups=[{"node": b, "time": 40.0}]))
    _post(
        client,
        vid,
        auth,
        _status(3, a, 320.0, pickups=[{"node": a, "time": 310.0}, {"node": a, "time": 320.0}]),
    )
    assert client.get("/v1/counters").json() == [
        {"node": a, "horizon": 0, "served": 1},
        {"node": b, "horizon": 0, "served": 1},
        {"node": a, "horizon": 1, "served": 2},
    ]


# -- who may read ---------------------------------------------------------------------


@pytest.fixture
def closed(database_url: str) -> Iterator[TestClient]:
    """The service with ``open_reads`` off."""
    settings = make_settings(database_url, open_reads=False)
    with TestClient(create_app(settings, migrate_on_start=False)) as c:
        yield c


@pytest.mark.parametrize("path", READS)
def test_reads_are_open_by_default(client: TestClient, path: str) -> None:
    assert client.get(path).status_code == 200


@pytest.mark.parametrize("path", READS)
def test_closed_reads_need_a_token(closed: TestClient, path: str) -> None:
    r = closed.get(path)
    assert r.status_code == 401
    assert r.headers["www-authenticate"] == "Bearer"
    assert r.json()["error"] == "unauthorized"
    assert closed.get(path, headers={"Authorization": "Bearer wrong"}).status_code == 401
    assert closed.get(path, headers={"Authorization": f"Bearer {ADMIN}"}).status_code == 200
    _vid, auth = register(closed)
    assert closed.get(path, headers=auth).status_code == 200


def test_closed_reads_leave_liveness_open(closed: TestClient) -> None:
    assert closed.get("/healthz").json() == {"status": "ok"}


# -- known bugs -----------------------------------------------------------------------


def test_a_plan_for_a_busy_node_is_served(sqlite_url: str) -> None:
    settings: Settings = make_settings(sqlite_url)
    with ViewerClient(
        create_app(settings, migrate_on_start=False), raise_server_exceptions=False
    ) as c:
        net = _net(c)
        node = net["nodes"][0]["id"]
        out = [link["id"] for link in net["links"] if link["origin"] == node]
        vid, auth = register(c)
        # About 6.7 pedestrians a second leave node 0 (a busy campus corner), seen for 1000 s.
        per_link = round(6.667 * 1060 / len(out))
        counts = [
            {"link": link, "pedestrians": per_link, "window_s": 1000.0, "time": 10.0}
            for link in out
        ]
        _post(c, vid, auth, _status(1, node, 10.0, link_counts=counts))
        busy = next(r for r in c.get("/v1/posteriors/nodes").json() if r["node"] == node)
        assert 900 < busy["expected_customers"] < 1100
        r = c.get("/v1/plan")
        assert r.status_code == 200, r.text
