"""Accepting observation batches: applied whole, counted once, bad input changes nothing; the
pedestrians at a node count once however many shuttles report them."""

from __future__ import annotations

import re
import time
from collections.abc import Callable
from typing import Any

import anyio
import pytest
from fastapi.testclient import TestClient
from sqlalchemy import event

from app.db import IDLE_PING_S, create_db_engine, writer_slots
from app.group_commit import GroupCommit
from app.main import create_app
from app.observations.schemas import BatchAck, BatchCreate
from app.observations.service import ingest
from app.store import _driver
from app.store.sql import SqlStore, SqlStores
from app.write_gate import WriteGate
from tests.conftest import ADMIN, VIEW, ViewerClient, make_settings, register
from tests.e2e.server import stored_totals
from tests.observations.reference import stored_watermarks


def _ids(client: TestClient) -> tuple[list[str], list[str]]:
    net = client.get("/v1/network").json()
    return [n["id"] for n in net["nodes"]], [link["id"] for link in net["links"]]


def _batch(seq: int, link: str, node: str, **extra: Any) -> dict[str, Any]:
    body: dict[str, Any] = {
        "seq": seq,
        "event_time": 10.0 * seq,
        "link_counts": [{"link": link, "pedestrians": 3, "window_s": 12.5, "time": 10.0 * seq}],
        # The 10 s since the previous batch (windows reaching back before time 0, the nodes'
        # first watermark, would count only their part after it).
        "node_observations": [
            {"node": node, "non_customers": 2, "window_s": 10.0, "time": 10.0 * seq}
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


def _statement(sql: str) -> str:
    """A statement's verb and the tables it names, sorted: ``SELECT networks service_state``."""
    verb = sql.split(None, 1)[0].upper()
    tables = re.findall(
        r"\b(?:FROM|JOIN|INTO|UPDATE)\s+(?!OF\b)([a-z_]+)", sql, flags=re.IGNORECASE
    )
    return " ".join([verb, *sorted({t for t in tables if t != "unnest"})])


def test_a_position_report_is_six_statements(
    client: TestClient, monkeypatch: pytest.MonkeyPatch
) -> None:
    """The hot write, a link count and a status: the token check, the clock and the network
    in one read; the vehicle row and its order in another; no lock of a single statistics
    row ahead of its update; on PostgreSQL no ping of a connection in steady use."""
    nodes, links = _ids(client)
    vid, auth = register(client)
    body = _batch(1, links[0], nodes[0])
    del body["node_observations"]
    first = client.post(f"/v1/vehicles/{vid}/observations", json=body, headers=auth)
    idle_since = time.monotonic()  # its connection is back in the pool
    assert first.status_code == 200, first.text
    statements: list[str] = []
    run_sql = _driver.run_sql

    def counted(conn: Any, sql: str, args: Any, *, many: bool) -> Any:
        statements.append(_statement(sql))
        return run_sql(conn, sql, args, many=many)

    def executed(*args: Any) -> None:
        statements.append(_statement(args[2]))

    monkeypatch.setattr(_driver, "run_sql", counted)
    stores = client.app.state.runtime.stores  # type: ignore[attr-defined]
    pings: list[int] = []
    ping = stores.engine.dialect.do_ping
    monkeypatch.setattr(stores.engine.dialect, "do_ping", lambda c: pings.append(1) or ping(c))
    event.listen(stores.engine, "before_cursor_execute", executed)
    try:
        r = client.post(f"/v1/vehicles/{vid}/observations", json={**body, "seq": 2}, headers=auth)
    finally:
        event.remove(stores.engine, "before_cursor_execute", executed)
    assert r.status_code == 200, r.text
    assert statements == [
        "SELECT networks service_state vehicles",
        "INSERT batches",
        "UPDATE link_stats",
        "SELECT assignments vehicles",
        "UPDATE vehicles",
        # The clock and revisions; on PostgreSQL with the vehicle's changed_revision in the
        # same statement (a CTE), set when the report can change assignments.
        "WITH advanced service_state vehicles"
        if stores.dialect == "postgresql"
        else "UPDATE service_state vehicles",
    ]
    if time.monotonic() - idle_since < IDLE_PING_S:  # else it idled long enough for a ping
        assert pings == []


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


def _status(seq: int, node: str, t: float) -> dict[str, Any]:
    return {"seq": seq, "event_time": t, "status": {"node": node, "state": "free", "time": t}}


def _post(client: TestClient, vehicle: tuple[str, dict[str, str]], body: dict[str, Any]) -> Any:
    vid, auth = vehicle
    return client.post(f"/v1/vehicles/{vid}/observations", json=body, headers=auth)


def _refused_ahead(r: Any) -> str:
    assert r.status_code == 422, r.text
    assert (r.json()["error"], r.json()["field"]) == ("invalid", "event_time")
    return str(r.json()["message"])


def test_a_far_future_first_batch_is_refused_on_a_fresh_database(client: TestClient) -> None:
    nodes, _links = _ids(client)
    rogue = register(client, "rogue")
    message = _refused_ahead(_post(client, rogue, _status(1, nodes[0], 9.9e11)))
    assert "service clock 0.0" in message and "has not started" in message
    assert "HAILFLEET_CLOCK_START_S" in message
    # Nothing was kept (its seq is free), and the tolerance is inclusive.
    assert _refused_ahead(_post(client, rogue, _status(1, nodes[0], 3600.5)))
    r = _post(client, rogue, _status(1, nodes[0], 3600.0))
    assert r.status_code == 200 and r.json()["clock"] == 3600.0  # a one-shuttle fleet


def test_one_shuttle_among_two_cannot_drag_the_clock(client: TestClient) -> None:
    nodes, _links = _ids(client)
    honest, rogue = register(client, "honest"), register(client, "rogue")
    # Ten batches, each just inside the tolerance, from the rogue alone: the clock stays.
    for seq in range(1, 11):
        r = _post(client, rogue, _status(seq, nodes[1], 3599.0 + seq / 10))
        assert r.status_code == 200 and r.json()["clock"] == 0.0, r.text
    assert "has not started" in _refused_ahead(_post(client, rogue, _status(11, nodes[1], 3601)))
    # The clock is the second-latest event time: the honest shuttle's, never the rogue's.
    honest_times = [120.0, 60.0, 400.0]
    for seq, t in enumerate(honest_times, start=1):
        r = _post(client, honest, _status(seq, nodes[0], t))
        assert r.status_code == 200 and r.json()["clock"] == max(honest_times[:seq]), r.text
        ahead = _post(client, rogue, _status(10 + 2 * seq, nodes[1], r.json()["clock"] + 3599))
        assert ahead.status_code == 200 and ahead.json()["clock"] == max(honest_times[:seq])
        far = _post(client, rogue, _status(11 + 2 * seq, nodes[1], 9.9e11))
        message = _refused_ahead(far)
        assert f"service clock {max(honest_times[:seq])}" in message
        assert "second-latest" in message and "HAILFLEET_CLOCK_START_S" in message
    # Plans follow the honest clock's horizon; a retry is acknowledged with the clock too.
    assert client.get("/v1/plan", headers=honest[1]).json()["horizon"] == 1
    again = _post(client, honest, _status(3, nodes[0], 400.0))
    assert again.json()["duplicate"] is True and again.json()["clock"] == 400.0


def test_a_one_shuttle_fleet_drives_the_clock_until_a_second_registers(client: TestClient) -> None:
    nodes, _links = _ids(client)
    only = register(client, "only")
    for seq in range(1, 4):
        r = _post(client, only, _status(seq, nodes[0], 3000.0 * seq))
        assert r.status_code == 200 and r.json()["clock"] == 3000.0 * seq
    other = register(client, "other")
    assert _post(client, only, _status(4, nodes[0], 12_000.0)).json()["clock"] == 9000.0
    assert _post(client, other, _status(1, nodes[1], 9500.0)).json()["clock"] == 9500.0


def test_the_clock_starts_at_hailfleet_clock_start_s(database_url: str) -> None:
    unix = 1_780_000_000.0
    with ViewerClient(
        create_app(make_settings(database_url, clock_start_s=unix), migrate_on_start=False)
    ) as client:
        net = client.get("/v1/network", headers={"Authorization": f"Bearer {ADMIN}"}).json()
        nodes = [n["id"] for n in net["nodes"]]
        a, b = register(client, "a"), register(client, "b")
        # The first batch of Unix time is accepted, and the clock starts there.
        r = _post(client, a, _status(1, nodes[0], unix + 30.0))
        assert r.status_code == 200 and r.json()["clock"] == unix
        assert _post(client, b, _status(1, nodes[1], unix + 20.0)).json()["clock"] == unix + 20
        message = _refused_ahead(_post(client, a, _status(2, nodes[0], unix + 3700.0)))
        assert f"service clock {unix + 20}" in message
        assert client.get("/v1/plan", headers=b[1]).json()["horizon"] == (unix + 20) // 300
    # After a long outage every shuttle is far ahead: the operator raises the start.
    later = unix + 86_400.0
    with ViewerClient(
        create_app(make_settings(database_url, clock_start_s=later), migrate_on_start=False)
    ) as client:
        r = _post(client, a, _status(3, nodes[0], later + 10.0))
        assert r.status_code == 200 and r.json()["clock"] == later
        assert _post(client, b, _status(2, nodes[1], later + 5.0)).json()["clock"] == later + 5
    # Lowering it again moves nothing back.
    with ViewerClient(create_app(make_settings(database_url), migrate_on_start=False)) as client:
        again = _post(client, b, _status(2, nodes[1], later + 5.0))
        assert again.json() == {"seq": 2, "duplicate": True, "observations": 1, "clock": later + 5}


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
    assert client.post(url, json=body, headers=admin).status_code == 403
    assert client.post(url, json=body, headers=VIEW).status_code == 403
    assert client.post("/v1/vehicles", json={"name": "x"}).status_code == 401
    assert client.post("/v1/vehicles", json={"name": "x"}, headers=auth).status_code == 403
    assert (
        client.put("/v1/network", json={"nodes": [], "links": []}, headers=auth).status_code == 403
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


def _nodes_seen(client: TestClient, node: str) -> int:
    return int(_node_post(client, node)["non_customers"])


def _watch(node: str, n: int, window_s: float, time: float) -> dict[str, Any]:
    return {"node": node, "non_customers": n, "window_s": window_s, "time": time}


def test_co_located_shuttles_count_a_node_s_pedestrians_once(client: TestClient) -> None:
    nodes, _links = _ids(client)
    node = nodes[3]
    fleet = [register(client, f"at-{i}") for i in range(3)]

    def report(i: int, seq: int, *watches: dict[str, Any]) -> None:
        vid, auth = fleet[i]
        t = max(w["time"] for w in watches)
        body = {"seq": seq, "event_time": t, "node_observations": list(watches)}
        r = client.post(f"/v1/vehicles/{vid}/observations", json=body, headers=auth)
        assert r.status_code == 200, r.text

    # Two shuttles wait at the node for the same 30 s and see the same 4 pedestrians.
    report(0, 1, _watch(node, 4, 30.0, 100.0))
    report(1, 1, _watch(node, 4, 30.0, 100.0))
    assert _nodes_seen(client, node) == 4
    # A third arrives 10 s later: the 20 s it shares are counted already, its last 10 s are
    # new (6 seen in 30 s: 2 of them counted).
    report(2, 1, _watch(node, 6, 30.0, 110.0))
    assert _nodes_seen(client, node) == 6
    # A late window ending before the watermark counts nothing; one after it counts whole.
    report(0, 2, _watch(node, 9, 5.0, 105.0))
    assert _nodes_seen(client, node) == 6
    report(1, 2, _watch(node, 3, 10.0, 120.0))
    assert _nodes_seen(client, node) == 9
    # Inside one batch by time, whatever the order listed: (120, 130] new, then (125, 135]
    # with its last 5 s new (4 of 8: 4).
    report(2, 2, _watch(node, 8, 10.0, 135.0), _watch(node, 1, 10.0, 130.0))
    assert _nodes_seen(client, node) == 14
    # Other nodes and pickups are not affected.
    assert _nodes_seen(client, nodes[4]) == 0
    vid, auth = fleet[0]
    pickup = {
        "seq": 3,
        "event_time": 140.0,
        "pickups": [{"node": node, "time": 140.0}],
        "node_observations": [_watch(node, 0, 5.0, 140.0)],
    }
    assert client.post(f"/v1/vehicles/{vid}/observations", json=pickup, headers=auth).is_success
    assert (_node_post(client, node)["customers"], _nodes_seen(client, node)) == (1, 14)


def test_a_window_before_time_zero_counts_its_part_after_it(client: TestClient) -> None:
    nodes, _links = _ids(client)
    vid, auth = register(client)
    body = {"seq": 1, "event_time": 10.0, "node_observations": [_watch(nodes[0], 6, 30.0, 10.0)]}
    assert client.post(f"/v1/vehicles/{vid}/observations", json=body, headers=auth).is_success
    assert _nodes_seen(client, nodes[0]) == 2  # (-20, 10]: the last third is after 0


def test_in_a_group_commit_a_later_batch_sees_the_earlier_one_s_watermark(
    sqlite_url: str,
) -> None:
    """Batches that share one SQLite transaction (each in its savepoint) count in queue order."""
    settings = make_settings(sqlite_url)
    with ViewerClient(create_app(settings, migrate_on_start=False)) as client:
        nodes, _links = _ids(client)
        fleet = [register(client, f"g{i}")[0] for i in range(4)]
        runtime = client.app.state.runtime  # type: ignore[attr-defined]
    engine = create_db_engine(sqlite_url)
    gc = GroupCommit(
        WriteGate(writer_slots(engine), timeout=5.0),
        SqlStores(engine, engine, route_links=settings.route_links),
        max_group=8,
    )
    stores: list[int] = []

    def job(vid: str, watch: dict[str, Any], *, fail: bool = False) -> Callable[[SqlStore], Any]:
        batch = BatchCreate.model_validate(
            {"seq": 1, "event_time": watch["time"], "node_observations": [watch]}
        )

        def run(store: SqlStore) -> BatchAck:
            stores.append(id(store))
            ack = ingest(store, runtime, vid, batch)
            if fail:
                raise RuntimeError("undone")
            return ack

        return run

    jobs = [
        job(fleet[0], _watch(nodes[2], 4, 30.0, 100.0)),
        job(fleet[1], _watch(nodes[2], 4, 30.0, 100.0)),
        # Undone with its savepoint: its watermark (130 s) must not stay behind.
        job(fleet[2], _watch(nodes[2], 7, 30.0, 130.0), fail=True),
        job(fleet[3], _watch(nodes[2], 6, 30.0, 110.0)),
    ]

    async def together() -> list[bool]:
        done = [False] * len(jobs)

        async def one(i: int) -> None:
            try:
                await gc.run(jobs[i])
                done[i] = True
            except RuntimeError:
                pass

        async with anyio.create_task_group() as tg, gc.gate.turn():
            for i in range(len(jobs)):
                tg.start_soon(one, i)
            await anyio.wait_all_tasks_blocked()
        return done

    assert anyio.run(together) == [True, True, False, True]
    assert len(set(stores)) == 1, "the batches did not share a transaction"
    engine.dispose()
    assert stored_totals(sqlite_url).non_customers[nodes[2]] == 4 + 0 + 2
    assert stored_watermarks(sqlite_url) == {nodes[2]: 110_000_000}
