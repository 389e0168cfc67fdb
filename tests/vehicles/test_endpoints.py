"""``/v1/vehicles``: registering shuttles (admin only, token shown once and stored hashed)."""

from __future__ import annotations

import asyncio
import hashlib

import httpx
import pytest
from fastapi.testclient import TestClient
from sqlalchemy import create_engine, select, text

from app.models import Vehicle
from tests.conftest import ADMIN, VIEW, register

_ADMIN = {"Authorization": f"Bearer {ADMIN}"}


def _stored(database_url: str) -> list[dict[str, object]]:
    """Every vehicle row as stored, every column."""
    engine = create_engine(database_url)
    try:
        with engine.connect() as conn:
            return [dict(row._mapping) for row in conn.execute(select(Vehicle.__table__))]
    finally:
        engine.dispose()


def test_registering_returns_an_id_and_a_token(client: TestClient, admin: dict[str, str]) -> None:
    r = client.post("/v1/vehicles", json={"name": "north shuttle"}, headers=admin)
    assert r.status_code == 201
    body = r.json()
    assert set(body) == {"id", "name", "token"}
    assert body["name"] == "north shuttle"
    assert body["id"].startswith("v") and len(body["id"]) == 13
    assert len(body["token"]) >= 40
    default = client.post("/v1/vehicles", json={}, headers=admin).json()
    assert default["name"] == "shuttle"
    assert default["id"] != body["id"] and default["token"] != body["token"]


@pytest.mark.parametrize(
    "headers",
    [
        {},
        {"Authorization": "Bearer not-the-admin-token"},
        {"Authorization": f"Basic {ADMIN}"},
        {"Authorization": f"Bearer {ADMIN}x"},
    ],
    ids=["none", "wrong", "not-bearer", "prefix"],
)
def test_only_the_admin_registers(client: TestClient, headers: dict[str, str]) -> None:
    r = client.post("/v1/vehicles", json={"name": "x"}, headers=headers)
    assert r.status_code == 401
    assert r.headers["www-authenticate"] == "Bearer"
    assert r.json()["error"] == "unauthorized"
    assert client.get("/v1/vehicles").json() == []


def test_a_vehicle_token_does_not_register_vehicles(client: TestClient) -> None:
    vid, auth = register(client)
    r = client.post("/v1/vehicles", json={"name": "x"}, headers=auth)
    assert r.status_code == 403 and r.json()["error"] == "forbidden"
    assert [v["id"] for v in client.get("/v1/vehicles").json()] == [vid]


def test_the_token_is_shown_once_and_stored_hashed(
    client: TestClient, database_url: str, admin: dict[str, str]
) -> None:
    created = client.post("/v1/vehicles", json={"name": "a"}, headers=admin).json()
    token = created["token"]
    listed = client.get("/v1/vehicles")
    assert token not in listed.text
    assert all("token" not in v for v in listed.json())
    (row,) = _stored(database_url)
    assert row["id"] == created["id"]
    assert row["token_hash"] == hashlib.sha256(token.encode()).hexdigest()
    assert all(token not in str(value) for value in row.values())


def test_the_token_authenticates_its_own_vehicle_only(
    client: TestClient, admin: dict[str, str]
) -> None:
    a, auth_a = register(client, "a")
    b, _auth_b = register(client, "b")
    assert client.get(f"/v1/vehicles/{a}/assignment", headers=auth_a).status_code == 200
    other = client.get(f"/v1/vehicles/{b}/assignment", headers=auth_a)
    assert other.status_code == 403 and other.json()["error"] == "forbidden"
    missing = client.get("/v1/vehicles/vnope/assignment", headers=admin)
    assert missing.status_code == 404 and missing.json()["field"] == "vehicle_id"
    assert client.get(f"/v1/vehicles/{a}/assignment", headers=admin).status_code == 403
    assert client.get(f"/v1/vehicles/{a}/assignment", headers=VIEW).status_code == 403
    assert (
        client.get(f"/v1/vehicles/{a}/assignment", headers={"Authorization": ""}).status_code == 401
    )
    wrong = client.get(f"/v1/vehicles/{a}/assignment", headers={"Authorization": "Bearer x"})
    assert wrong.status_code == 401


def test_the_fleet_lists_every_vehicles_last_state(client: TestClient) -> None:
    assert client.get("/v1/vehicles").json() == []
    a, auth_a = register(client, "a")
    b, _ = register(client, "b")
    node = client.get("/v1/network").json()["nodes"][3]["id"]
    status = {"node": node, "state": "serving", "x": 12.5, "y": -3.0, "time": 40.0}
    r = client.post(
        f"/v1/vehicles/{a}/observations",
        json={"seq": 1, "event_time": 40.0, "status": status},
        headers=auth_a,
    )
    assert r.status_code == 200, r.text
    fleet = client.get("/v1/vehicles").json()
    assert fleet == sorted(
        [
            {
                "id": a,
                "name": "a",
                "state": "serving",
                "node": node,
                "x": 12.5,
                "y": -3.0,
                "state_time": 40.0,
            },
            {
                "id": b,
                "name": "b",
                "state": "free",
                "node": None,
                "x": None,
                "y": None,
                "state_time": None,
            },
        ],
        key=lambda v: str(v["id"]),
    )


@pytest.mark.parametrize(
    ("body", "field"),
    [
        ({"name": ""}, "name"),
        ({"name": "x" * 201}, "name"),
        ({"name": 7}, "name"),
        ({"name": "a\x00b"}, "name"),
        ({"name": "a", "token": "mine"}, "token"),
        ([], "body"),
    ],
    ids=["empty", "long", "number", "nul", "extra", "array"],
)
def test_an_invalid_registration_names_the_field_and_registers_nothing(
    client: TestClient, admin: dict[str, str], body: object, field: str
) -> None:
    r = client.post("/v1/vehicles", json=body, headers=admin)
    assert r.status_code == 422, r.text
    assert r.json()["error"] == "invalid"
    assert r.json()["field"] == field
    assert field in r.json()["message"]
    assert client.get("/v1/vehicles").json() == []


def test_odd_vehicle_ids_in_the_path_are_client_errors(
    client: TestClient, admin: dict[str, str], database_url: str
) -> None:
    _vid, auth = register(client)
    for vid in ("a%00b", "%00", "x" * 300, "%E2%98%83"):
        r = client.get(f"/v1/vehicles/{vid}/assignment", headers=admin)
        assert r.status_code == 404, (vid, r.text)
        r = client.get(f"/v1/vehicles/{vid}/assignment", headers=auth)
        assert r.status_code == 403, (vid, r.text)
    engine = create_engine(database_url)
    try:
        with engine.connect() as conn:
            assert conn.execute(text("SELECT count(*) FROM vehicles")).scalar() == 1
    finally:
        engine.dispose()


def test_registrations_that_arrive_together_share_a_commit(sqlite_url: str) -> None:
    """A burst of registrations (a fleet brought up at once) is committed in groups, not one
    transaction each; every vehicle still gets its own id and token."""
    from sqlalchemy import event

    from app.main import create_app
    from tests.conftest import make_settings

    app = create_app(make_settings(sqlite_url), migrate_on_start=False)
    runtime = app.state.runtime
    commits: list[int] = []
    event.listen(runtime.stores.engine, "commit", lambda conn: commits.append(1))
    burst = 24

    async def main() -> list[httpx.Response]:
        transport = httpx.ASGITransport(app=app)
        async with httpx.AsyncClient(transport=transport, base_url="http://t") as c:
            async with runtime.write_gate.turn():  # the writer busy while the burst arrives
                sent = [
                    asyncio.create_task(
                        c.post("/v1/vehicles", json={"name": f"s{i}"}, headers=_ADMIN)
                    )
                    for i in range(burst)
                ]
                await asyncio.sleep(0.2)
            return await asyncio.gather(*sent)

    try:
        responses = asyncio.run(main())
    finally:
        runtime.stores.dispose()
    assert [r.status_code for r in responses] == [201] * burst
    assert len({r.json()["token"] for r in responses}) == burst
    assert len(_stored(sqlite_url)) == burst
    assert 1 <= len(commits) < burst / 4
