"""The event log and ``hailfleet db rebuild``: every posterior can be recomputed from the log.

After any sequence of accepted, retried and rejected batches the stored statistics are exactly
what replaying the log gives (and what the client-side sums of the accepted batches give, node
windows counted against their nodes' watermarks); ``rebuild --check`` reports a tampered
statistic or watermark and exits 1, ``rebuild`` repairs it.
"""

from __future__ import annotations

import itertools
import json
import random
from typing import Any

import pytest
from fastapi.testclient import TestClient
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st
from sqlalchemy import create_engine, delete, select, update

from app import cli
from app.db import create_db_engine, create_session_factory
from app.models import Batch, HailCount, LinkStat, NodeStat
from app.observations.rebuild import Rebuild, rebuild
from app.settings import Settings
from app.store.log import LogStore
from tests.conftest import register
from tests.e2e.server import Totals, logged_batches, random_batch, stored_totals
from tests.observations.reference import log_totals, replay, stored_watermarks, windows_of


def _ids(client: TestClient) -> tuple[list[str], list[str]]:
    net = client.get("/v1/network").json()
    return [n["id"] for n in net["nodes"]], [link["id"] for link in net["links"]]


def _rebuild(url: str, settings: Settings, *, fix: bool = False) -> Rebuild:
    engine = create_db_engine(url)
    try:
        with create_session_factory(engine).begin() as session:
            return rebuild(LogStore(session, settings.route_links), settings.horizon_s, fix=fix)
    finally:
        engine.dispose()


def _post(client: TestClient, vid: str, auth: dict[str, str], body: dict[str, Any]) -> Any:
    return client.post(f"/v1/vehicles/{vid}/observations", json=body, headers=auth)


def test_random_batches_rebuild_to_the_stored_posteriors(
    client: TestClient, settings: Settings, database_url: str
) -> None:
    """Seeded: 240 batches from 4 vehicles, with retries, conflicts and rejected batches."""
    rng = random.Random(20260214)
    nodes, links = _ids(client)
    fleet = [register(client, f"v{i}") for i in range(4)]
    seqs = {vid: itertools.count(1) for vid, _ in fleet}
    expected = Totals()
    marks: dict[str, int] = {}
    accepted: dict[tuple[str, int], dict[str, Any]] = {}
    t = 0.0
    for _ in range(240):
        t += rng.uniform(0.0, 15.0)
        vid, auth = rng.choice(fleet)
        seq = next(seqs[vid])
        body = random_batch(rng, seq, round(t, 3), links, nodes)
        kind = rng.random()
        if kind < 0.1:
            # A bad item anywhere rejects the whole batch; the seq stays free.
            bad = {"link": "no-such-link", "pedestrians": 1, "window_s": 1.0, "time": 0.0}
            r = _post(client, vid, auth, {**body, "link_counts": [*body["link_counts"], bad]})
            assert r.status_code == 422, r.text
        r = _post(client, vid, auth, body)
        assert r.status_code == 200, r.text
        assert r.json()["duplicate"] is False
        # Node windows: against the watermarks of the batches accepted before (the reference).
        expected.add({**body, "node_observations": []})
        counted, marks = replay(windows_of(body), marks, expected.node_window_us)
        expected.non_customers.update(counted)
        accepted[(vid, seq)] = body
        if kind > 0.85:
            again = _post(client, vid, auth, body)
            assert again.status_code == 200 and again.json()["duplicate"] is True
            changed = {**body, "event_time": body["event_time"] + 1.0}
            assert _post(client, vid, auth, changed).status_code == 409

    assert stored_totals(database_url) == expected
    assert stored_watermarks(database_url) == {n: m for n, m in marks.items() if m}
    log = logged_batches(database_url)
    assert set(log) == set(accepted)
    assert all(n == 1 for n, _body in log.values())
    result = _rebuild(database_url, settings)
    assert result.batches == len(accepted)
    assert result.differences == []
    # What `hailfleet db rebuild` shows its progress by: one call per batch, of the count.
    engine = create_db_engine(database_url)
    calls: list[None] = []
    try:
        with create_session_factory(engine).begin() as session:
            log_store = LogStore(session, settings.route_links)
            assert log_store.batch_count() == len(accepted)
            rebuild(log_store, settings.horizon_s, fix=False, progress=lambda: calls.append(None))
    finally:
        engine.dispose()
    assert len(calls) == len(accepted)


_link_item = st.fixed_dictionaries(
    {
        "pedestrians": st.integers(0, 100_000),
        "window_s": st.floats(1e-6, 86_400.0, allow_nan=False, allow_infinity=False),
        "ago": st.floats(0.0, 100.0),
    }
)
_node_item = st.fixed_dictionaries({"non_customers": st.integers(0, 100_000)})
_batch_spec = st.fixed_dictionaries(
    {
        "dt": st.floats(0.0, 400.0),
        "links": st.lists(st.tuples(st.integers(0, 10_000), _link_item), max_size=8),
        "nodes": st.lists(st.tuples(st.integers(0, 10_000), _node_item), max_size=8),
        "pickups": st.lists(st.tuples(st.integers(0, 10_000), st.floats(0.0, 100.0)), max_size=3),
        "vehicle": st.integers(0, 2),
        "retry": st.booleans(),
    }
)


@settings(
    max_examples=25,
    deadline=None,
    derandomize=True,
    suppress_health_check=[HealthCheck.function_scoped_fixture, HealthCheck.too_slow],
)
@given(specs=st.lists(_batch_spec, min_size=1, max_size=6))
def test_any_batches_rebuild_without_difference(
    client: TestClient, settings: Settings, database_url: str, specs: list[dict[str, Any]]
) -> None:
    """Property: whatever was accepted so far, replaying the log gives the stored statistics.

    The database is shared between examples (the fixture is per test), so the property is
    checked on an ever-growing log, which is exactly what it claims.
    """
    state = client.app.state  # type: ignore[attr-defined]
    if not hasattr(state, "hyp"):
        nodes, links = _ids(client)
        fleet = [register(client, f"h{i}") for i in range(3)]
        state.hyp = {"nodes": nodes, "links": links, "fleet": fleet, "seq": 0, "t": 0.0}
    hyp = state.hyp
    nodes, links = hyp["nodes"], hyp["links"]
    for spec in specs:
        hyp["seq"] += 1
        hyp["t"] += spec["dt"]
        t = hyp["t"]
        body = {
            "seq": hyp["seq"],
            "event_time": t,
            "link_counts": [
                {
                    "link": links[i % len(links)],
                    "pedestrians": item["pedestrians"],
                    "window_s": item["window_s"],
                    "time": max(0.0, t - item["ago"]),
                }
                for i, item in spec["links"]
            ],
            "node_observations": [
                {
                    "node": nodes[i % len(nodes)],
                    "non_customers": item["non_customers"],
                    "window_s": 1.0,
                    "time": t,
                }
                for i, item in spec["nodes"]
            ],
            "pickups": [
                {"node": nodes[i % len(nodes)], "time": max(0.0, t - ago)}
                for i, ago in spec["pickups"]
            ],
        }
        vid, auth = hyp["fleet"][spec["vehicle"]]
        for _ in range(2 if spec["retry"] else 1):
            r = _post(client, vid, auth, body)
            assert r.status_code == 200, r.text
    result = _rebuild(database_url, settings)
    assert result.differences == []
    assert result.batches == hyp["seq"]


def _some_batches(client: TestClient) -> tuple[list[str], list[str]]:
    rng = random.Random(7)
    nodes, links = _ids(client)
    vid, auth = register(client)
    for seq in range(1, 21):
        body = random_batch(rng, seq, 10.0 * seq, links, nodes)
        body["link_counts"].append(
            {"link": links[0], "pedestrians": 2, "window_s": 5.0, "time": 10.0 * seq}
        )
        body["pickups"].append({"node": nodes[0], "time": 10.0 * seq})
        assert _post(client, vid, auth, body).status_code == 200
    return nodes, links


def test_check_reports_tampering_and_rebuild_repairs_it(
    client: TestClient,
    database_url: str,
    monkeypatch: pytest.MonkeyPatch,
    capsys: pytest.CaptureFixture[str],
) -> None:
    nodes, links = _some_batches(client)
    monkeypatch.setenv("HAILFLEET_DATABASE_URL", database_url)
    assert cli.main(["db", "rebuild", "--check"]) == 0
    assert "replayed 20 batches; 0 statistics differ" in capsys.readouterr().out
    good = stored_totals(database_url)

    engine = create_engine(database_url)
    with engine.begin() as conn:
        conn.execute(
            update(LinkStat)
            .where(LinkStat.link_index == 0)
            .values(pedestrians=LinkStat.pedestrians + 1)
        )
        conn.execute(
            update(NodeStat)
            .where(NodeStat.node_index == 0)
            .values(customers=NodeStat.customers - 1)
        )
        conn.execute(update(HailCount).values(served=HailCount.served + 5))
    tampered = stored_totals(database_url)
    assert tampered != good

    assert cli.main(["db", "rebuild", "--check"]) == 1
    out = capsys.readouterr().out
    assert f"link {links[0]}: stored" in out
    assert f"node {nodes[0]}: stored" in out
    assert "hail counters differ" in out
    assert "3 statistics differ from the log" in out
    assert stored_totals(database_url) == tampered  # --check changes nothing

    assert cli.main(["db", "rebuild"]) == 0
    assert "3 statistics were rewritten from the log" in capsys.readouterr().out
    assert stored_totals(database_url) == good
    assert cli.main(["db", "rebuild", "--check"]) == 0
    assert "0 statistics differ" in capsys.readouterr().out

    # A statistic row that disappeared is a difference too (ingest would silently skip it).
    with engine.begin() as conn:
        conn.execute(delete(LinkStat).where(LinkStat.link_index == 0))
        conn.execute(delete(HailCount))
    assert cli.main(["db", "rebuild", "--check"]) == 1
    out = capsys.readouterr().out
    assert f"link {links[0]}: missing" in out
    assert cli.main(["db", "rebuild"]) == 0
    capsys.readouterr()
    assert stored_totals(database_url) == good
    assert cli.main(["db", "rebuild", "--check"]) == 0
    with engine.connect() as conn:
        rows = conn.execute(select(LinkStat.link_index).order_by(LinkStat.link_index)).scalars()
        assert list(rows) == list(range(len(links)))
    engine.dispose()

    # The repaired statistics keep accepting batches.
    vid, auth = register(client, "after")
    body = {
        "seq": 1,
        "event_time": 500.0,
        "link_counts": [{"link": links[0], "pedestrians": 4, "window_s": 1.0, "time": 500.0}],
    }
    assert _post(client, vid, auth, body).status_code == 200
    assert stored_totals(database_url).pedestrians[links[0]] == good.pedestrians[links[0]] + 4
    assert cli.main(["db", "rebuild", "--check"]) == 0


def test_bodies_are_logged_as_sent_and_rebuild_however_they_were_spelled(
    client: TestClient, settings: Settings, database_url: str
) -> None:
    nodes, links = _ids(client)
    vid, auth = register(client)
    headers = {**auth, "content-type": "application/json"}
    item = {"link": links[0], "pedestrians": 3, "window_s": 2.0, "time": 1.0}
    sent = [
        json.dumps({"seq": 1, "event_time": 1.0, "link_counts": [item]}, indent=2).encode(),
        # Only json.loads takes a byte order mark: accepted the way FastAPI accepts it.
        b"\xef\xbb\xbf" + json.dumps({"seq": 2, "event_time": 2.0, "link_counts": [item]}).encode(),
        json.dumps(
            {"event_time": 3.0, "seq": 3, "pickups": [{"node": nodes[1], "time": 3}]}
        ).encode(),
    ]
    for body in sent:
        r = client.post(f"/v1/vehicles/{vid}/observations", content=body, headers=headers)
        assert r.status_code == 200, r.text
    # A retry spelled differently is the same batch; a different body under its seq is not.
    respelled = json.dumps({"seq": 1, "link_counts": [item], "event_time": 1}).encode()
    r = client.post(f"/v1/vehicles/{vid}/observations", content=respelled, headers=headers)
    assert r.status_code == 200 and r.json()["duplicate"], r.text
    changed = json.dumps({"seq": 1, "event_time": 1.0}).encode()
    r = client.post(f"/v1/vehicles/{vid}/observations", content=changed, headers=headers)
    assert r.status_code == 409, r.text
    engine = create_engine(database_url)
    with engine.connect() as conn:
        logged = conn.execute(select(Batch.body).order_by(Batch.id)).scalars().all()
    engine.dispose()
    assert [body.encode() for body in logged] == sent
    report = _rebuild(database_url, settings)
    assert report.batches == 3 and report.differences == []


def test_a_body_in_utf16_is_logged_as_its_canonical_json(
    client: TestClient, settings: Settings, database_url: str
) -> None:
    _nodes, links = _ids(client)
    vid, auth = register(client)
    item = {"link": links[0], "pedestrians": 3, "window_s": 2.0, "time": 1.0}
    body = json.dumps({"seq": 1, "event_time": 1.0, "link_counts": [item]})
    r = client.post(
        f"/v1/vehicles/{vid}/observations",
        content=body.encode("utf-16-le"),  # no byte order mark: NUL bytes that decode as UTF-8
        headers={**auth, "content-type": "application/json"},
    )
    assert r.status_code == 200, r.text
    engine = create_engine(database_url)
    with engine.connect() as conn:
        logged = conn.execute(select(Batch.body)).scalar_one()
    engine.dispose()
    assert "\x00" not in logged and json.loads(logged)["link_counts"][0]["link"] == links[0]
    assert _rebuild(database_url, settings).differences == []


def test_overlapping_node_windows_rebuild_with_their_watermarks(
    client: TestClient, settings: Settings, database_url: str
) -> None:
    """Shuttles at the same nodes at once, windows overlapping, late, straddling, in one batch
    and across batches and vehicles: the replay counts them as ingest did, watermarks too."""
    nodes, _links = _ids(client)
    fleet = [register(client, f"o{i}") for i in range(3)]
    rng = random.Random(11)
    seqs = {vid: itertools.count(1) for vid, _ in fleet}
    t = 0.0
    for _ in range(60):
        t += rng.choice((0.0, 1.0, 4.0, 12.5))
        vid, auth = rng.choice(fleet)
        watches = [
            {
                "node": rng.choice(nodes[:3]),
                "non_customers": rng.randint(0, 12),
                "window_s": rng.choice((0.5, 3.0, 10.0, 45.0)),
                "time": round(max(0.0, t - rng.choice((0.0, 0.0, 2.0, 30.0))), 3),
            }
            for _ in range(rng.randint(1, 4))
        ]
        body = {"seq": next(seqs[vid]), "event_time": t, "node_observations": watches}
        if rng.random() < 0.3:
            body["pickups"] = [{"node": rng.choice(nodes[:4]), "time": t}]
        assert _post(client, vid, auth, body).status_code == 200
    expected, marks = log_totals(database_url)
    stored = stored_totals(database_url)
    assert stored == expected
    assert stored_watermarks(database_url) == marks
    summed = Totals()
    for _n, body in logged_batches(database_url).values():
        summed.add(body)
    assert all(stored.non_customers[n] < summed.non_customers[n] for n in nodes[:3])
    assert _rebuild(database_url, settings).differences == []

    # A watermark that differs from the log is a difference too, and is repaired.
    engine = create_engine(database_url)
    with engine.begin() as conn:
        conn.execute(
            update(NodeStat)
            .where(NodeStat.node_index == 1)
            .values(observed_until_us=NodeStat.observed_until_us - 1)
        )
    report = _rebuild(database_url, settings)
    assert len(report.differences) == 1 and f"node {nodes[1]}: stored" in report.differences[0]
    assert _rebuild(database_url, settings, fix=True).differences == report.differences
    assert stored_watermarks(database_url) == marks
    assert _rebuild(database_url, settings).differences == []
    engine.dispose()
