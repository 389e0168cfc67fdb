"""Forgetting (``HAILFLEET_HALF_LIFE_S``): the service's weighted statistics are the formula.

An observation of event time t weighs ``2 ** -((clock - t) / half_life)``.  The stored
fixed-point sums read back the formula to 1e-9 whatever the times, half-lives and order
(checked against mpmath); through the service, the posteriors are the prior plus the weighted
sums of what was accepted (a reference computed from the bodies alone); the log replays to the
stored sums exactly, on SQLite and PostgreSQL; and a service started with another half-life
sums them again from the log.
"""

from __future__ import annotations

import math
import random
from collections import Counter
from typing import Any

import mpmath
import pytest
from fastapi.testclient import TestClient
from hypothesis import given, settings
from hypothesis import strategies as st
from sqlalchemy import update

from app.db import create_db_engine, create_session_factory
from app.main import create_app
from app.models import ForgettingSum
from app.observations.forgetting import FRACTION_BITS, Forgetting
from app.observations.rebuild import rebuild
from app.store.delta import split
from app.store.log import LogStore
from tests.conftest import ViewerClient, make_settings, register
from tests.e2e.server import random_batch
from tests.observations.reference import new_share

_times = st.floats(0.0, 1e12, allow_nan=False)


@settings(max_examples=300, deadline=None)
@given(
    half_life=st.floats(1e-3, 1e9),
    observations=st.lists(st.tuples(st.integers(0, 10**9), _times), min_size=1, max_size=20),
    ahead=st.floats(0.0, 1e7),
)
def test_stored_sums_read_back_the_formula(
    half_life: float, observations: list[tuple[int, float]], ahead: float
) -> None:
    f = Forgetting(half_life)
    sums: Counter[int] = Counter()
    for x, t in observations:
        epoch, w = f.term(t)
        assert 2**FRACTION_BITS <= w <= 2 ** (FRACTION_BITS + 8)
        sums[epoch] += x * w
    clock = max(t for _, t in observations) + ahead
    got = f.weighted(sums.items(), at=clock)
    with mpmath.workdps(40):
        want = mpmath.fsum(
            x * mpmath.power(2, -(mpmath.mpf(clock) - mpmath.mpf(t)) / mpmath.mpf(half_life))
            for x, t in observations
        )
        # Sums older than READ_EPOCHS epochs are not read: each weighs under 2 ** -120.
        assert abs(got - want) <= 1e-9 * want + 1e-25


@given(value=st.integers(0, 2**95 - 1))
def test_a_sum_splits_into_two_columns(value: int) -> None:
    hi, lo = split(value)
    assert hi * 2**32 + lo == value and 0 <= lo < 2**32 and hi < 2**63


def test_the_half_life_is_validated() -> None:
    for bad in (0.0, -1.0, math.inf, math.nan, True):
        with pytest.raises(ValueError, match="half_life_s"):
            Forgetting(bad)  # type: ignore[arg-type]


def test_the_setting_is_off_unless_a_positive_number(database_url: str) -> None:
    assert make_settings(database_url).half_life_s is None
    assert make_settings(database_url, half_life_s="off").half_life_s is None
    assert make_settings(database_url, half_life_s="600").half_life_s == 600.0
    with pytest.raises(ValueError, match="half_life_s"):
        make_settings(database_url, half_life_s=0)


def _post(client: TestClient, vid: str, auth: dict[str, str], body: dict[str, Any]) -> float:
    """Post an accepted batch; returns the service's clock after it."""
    r = client.post(f"/v1/vehicles/{vid}/observations", json=body, headers=auth)
    assert r.status_code == 200, r.text
    return float(r.json()["clock"])


def test_the_worked_example(database_url: str) -> None:
    """Half-life 600 s: 8 pedestrians in 20 s at t = 100 s weigh 4 in 10 s at clock 700 s."""
    s = make_settings(database_url, half_life_s=600.0)
    with ViewerClient(create_app(s, migrate_on_start=False)) as client:
        vid, auth = register(client)
        first = client.get("/v1/network").json()["links"][0]
        link, origin = first["id"], first["origin"]
        count = {"link": link, "pedestrians": 8, "window_s": 20.0, "time": 100.0}
        _post(client, vid, auth, {"seq": 1, "event_time": 100.0, "link_counts": [count]})
        _post(client, vid, auth, {"seq": 2, "event_time": 700.0})
        post = next(p for p in client.get("/v1/posteriors/links").json() if p["link"] == link)
        assert post["pedestrians"] == pytest.approx(4.0, rel=1e-9)
        assert post["observed_s"] == pytest.approx(10.0, rel=1e-9)
        # On the anchor: the prior's weight (60 s) at the long-run mean (1 + 8) / (60 + 20).
        assert post["alpha"] == pytest.approx(60.0 * 9.0 / 80.0 + 4.0, rel=1e-9)
        assert post["beta"] == pytest.approx(60.0 + 10.0, rel=1e-9)
        assert post["last_count_time"] == 100.0
        assert client.get("/v1/plan").json()["half_life_s"] == 600.0
        # The link's origin learned from it, 600 s ago.
        forecast = client.get(f"/v1/nodes/{origin}/forecast").json()
        assert forecast["evidence_age_s"] == pytest.approx(600.0)
        assert forecast["half_life_s"] == 600.0
        node = next(p for p in client.get("/v1/posteriors/nodes").json() if p["node"] == origin)
        assert node["evidence_time"] == 100.0 and node["evidence_age_s"] == pytest.approx(600.0)


def _reference(
    bodies: list[dict[str, Any]], half_life: float, clock: float
) -> tuple[dict[str, list[float]], dict[str, list[float]]]:
    """The weighted statistics of accepted `bodies`, from the bodies alone: per link
    [pedestrians, seconds], per node [customers, non-customers], each observation weighed by
    the formula; node windows counted against watermarks in log order (their share after the
    watermark, rounded half to even) and weighed at their end."""
    links: dict[str, list[float]] = {}
    nodes: dict[str, list[float]] = {}
    marks: dict[str, int] = {}

    def w(t: float) -> float:
        return float(2.0 ** (-(clock - t) / half_life))

    for body in bodies:
        for lc in body.get("link_counts", []):
            acc = links.setdefault(lc["link"], [0.0, 0.0])
            acc[0] += lc["pedestrians"] * w(lc["time"])
            acc[1] += max(1, round(lc["window_s"] * 1e6)) / 1e6 * w(lc["time"])
        for pu in body.get("pickups", []):
            nodes.setdefault(pu["node"], [0.0, 0.0])[0] += w(pu["time"])
        windows = sorted(
            enumerate(body.get("node_observations", [])), key=lambda x: (x[1]["time"], x[0])
        )
        for _, no in windows:
            end = round(no["time"] * 1e6)
            start = end - max(1, round(no["window_s"] * 1e6))
            mark = marks.get(no["node"], 0)
            counted = round(no["non_customers"] * new_share(start, end, mark))
            marks[no["node"]] = max(mark, end)
            nodes.setdefault(no["node"], [0.0, 0.0])[1] += counted * w(end / 1e6)
    return links, nodes


def _rebuild(url: str, half_life: float | None, *, fix: bool = False) -> list[str]:
    engine = create_db_engine(url)
    try:
        with create_session_factory(engine).begin() as session:
            return rebuild(LogStore(session, 5), 300.0, fix=fix, half_life_s=half_life).differences
    finally:
        engine.dispose()


def _posteriors(client: TestClient) -> tuple[dict[str, Any], dict[str, Any]]:
    links = {p["link"]: p for p in client.get("/v1/posteriors/links").json()}
    nodes = {p["node"]: p for p in client.get("/v1/posteriors/nodes").json()}
    return links, nodes


def _assert_weighed_by_the_formula(
    client: TestClient, bodies: list[dict[str, Any]], half_life: float, clock: float
) -> tuple[dict[str, Any], dict[str, Any]]:
    links, nodes = _posteriors(client)
    want_links, want_nodes = _reference(bodies, half_life, clock)
    for link_id, post in links.items():
        ped, sec = want_links.get(link_id, [0.0, 0.0])
        assert post["pedestrians"] == pytest.approx(ped, rel=1e-9, abs=1e-12), link_id
        assert post["observed_s"] == pytest.approx(sec, rel=1e-9, abs=1e-12), link_id
    for node_id, post in nodes.items():
        cus, non = want_nodes.get(node_id, [0.0, 0.0])
        assert post["customers"] == pytest.approx(cus, rel=1e-9, abs=1e-12), node_id
        assert post["non_customers"] == pytest.approx(non, rel=1e-9, abs=1e-12), node_id
    return links, nodes


def test_the_service_forgets_by_the_formula_and_rebuilds_exactly(database_url: str) -> None:
    """Seeded: 120 batches from 3 vehicles over 40 minutes, half-life 300 s."""
    half_life = 300.0
    s = make_settings(database_url, half_life_s=half_life)
    rng = random.Random(20261217)
    with ViewerClient(create_app(s, migrate_on_start=False)) as client:
        net = client.get("/v1/network").json()
        node_ids = [n["id"] for n in net["nodes"]]
        link_ids = [link["id"] for link in net["links"]]
        fleet = [register(client, f"v{i}") for i in range(3)]
        bodies = []
        t = clock = 0.0
        for seq in range(1, 41):
            for vid, auth in fleet:
                t += rng.uniform(0.0, 20.0)
                body = random_batch(rng, seq, round(t, 3), link_ids, node_ids)
                clock = _post(client, vid, auth, body)
                bodies.append(body)
        # The clock is the second-latest vehicle's time: the last batch is ahead of it, and
        # weighs by the formula all the same.
        assert clock == bodies[-2]["event_time"] < bodies[-1]["event_time"]
        _assert_weighed_by_the_formula(client, bodies, half_life, clock)
        # Every vehicle reports once more (an empty batch): the clock is then the latest.
        for vid, auth in fleet:
            clock = _post(client, vid, auth, {"seq": 41, "event_time": round(t + 1.0, 3)})
        assert clock == round(t + 1.0, 3)
        links, nodes = _assert_weighed_by_the_formula(client, bodies, half_life, clock)
        # Something was forgotten: the oldest evidence weighs little by now.
        assert sum(p["pedestrians"] for p in links.values()) < 0.5 * sum(
            lc["pedestrians"] for b in bodies for lc in b["link_counts"]
        )
        aged = [p for p in nodes.values() if p["evidence_age_s"] is not None]
        assert aged and all(p["evidence_age_s"] >= 0.0 for p in aged)
    assert _rebuild(database_url, half_life) == []
    # A tampered sum is reported, and repaired.
    engine = create_db_engine(database_url)
    with create_session_factory(engine).begin() as session:
        session.execute(update(ForgettingSum).values(lo=ForgettingSum.lo + 1))
    engine.dispose()
    differences = _rebuild(database_url, half_life)
    assert len(differences) == 1 and "forgetting sums differ from the log" in differences[0]
    assert _rebuild(database_url, half_life, fix=True) != []
    assert _rebuild(database_url, half_life) == []
    # Checked against another half-life (or none), the sums are someone else's.
    assert any("half-life 300.0" in d for d in _rebuild(database_url, 600.0))
    assert any("half-life 300.0" in d for d in _rebuild(database_url, None))


def test_a_service_started_with_another_half_life_sums_the_log_again(database_url: str) -> None:
    rng = random.Random(5)
    with ViewerClient(create_app(make_settings(database_url), migrate_on_start=False)) as client:
        net = client.get("/v1/network").json()
        node_ids = [n["id"] for n in net["nodes"]]
        link_ids = [link["id"] for link in net["links"]]
        vid, auth = register(client)
        for seq in range(1, 31):
            _post(client, vid, auth, random_batch(rng, seq, 10.0 * seq, link_ids, node_ids))
        before = _posteriors(client)
    assert _rebuild(database_url, None) == []
    for half_life in (120.0, 600.0, None):
        s = make_settings(database_url, half_life_s=half_life)
        with ViewerClient(create_app(s, migrate_on_start=False)) as client:
            links, nodes = _posteriors(client)
            assert _rebuild(database_url, half_life) == []
        if half_life is None:  # back to the exact counts
            assert (links, nodes) == before
        else:
            total = sum(p["pedestrians"] for p in links.values())
            assert 0 < total < sum(p["pedestrians"] for p in before[0].values())
