"""The write gate: turns at the database writer, waited for on the event loop, never twice."""

from __future__ import annotations

import threading
from collections.abc import Iterator
from typing import Annotated

import anyio
import anyio.to_thread
import pytest
import sqlalchemy.exc
from fastapi import Depends, FastAPI
from fastapi.testclient import TestClient

from app.db import create_db_engine, writer_slots
from app.deps import StoreDep, WriteGateDep, write_turn
from app.errors import RETRY_AFTER_S, Unavailable
from app.main import create_app
from app.write_gate import WriteGate
from tests.conftest import ViewerClient, make_settings

# The same dependency again, but not shared through the request's dependency cache.
UncachedTurn = Annotated[None, Depends(write_turn, scope="function", use_cache=False)]


@pytest.mark.parametrize(
    ("kwargs", "name"),
    [
        ({"slots": 0, "timeout": 1.0}, "slots"),
        ({"slots": True, "timeout": 1.0}, "slots"),
        ({"slots": 1, "timeout": 0.0}, "timeout"),
        ({"slots": 1, "timeout": float("inf")}, "timeout"),
    ],
)
def test_bad_arguments_are_named(kwargs: dict[str, float], name: str) -> None:
    with pytest.raises(ValueError, match=name):
        WriteGate(**kwargs)  # type: ignore[arg-type]


def test_writer_slots_follow_the_backend(tmp_path: object) -> None:
    engine = create_db_engine(f"sqlite:///{tmp_path}/gate.db")
    try:
        assert writer_slots(engine) == 1
    finally:
        engine.dispose()


def test_a_turn_waited_for_too_long_is_unavailable() -> None:
    gate = WriteGate(1, timeout=0.05)

    async def main() -> None:
        async with gate.turn():
            with pytest.raises(Unavailable):
                async with gate.turn():
                    pass
        async with gate.turn():  # given back, so free again
            pass

    anyio.run(main)


def test_waiting_for_a_turn_occupies_no_thread() -> None:
    """With one worker thread, the turn holder still gets it while many others wait."""
    gate = WriteGate(1, timeout=5.0)
    done: list[int] = []

    async def request(i: int) -> None:
        async with gate.turn():
            await anyio.to_thread.run_sync(done.append, i)

    async def main() -> None:
        anyio.to_thread.current_default_thread_limiter().total_tokens = 1
        with anyio.fail_after(5.0):
            async with anyio.create_task_group() as tg:
                for i in range(20):
                    tg.start_soon(request, i)

    anyio.run(main)
    assert sorted(done) == list(range(20))


@pytest.fixture
def gated_app(sqlite_url: str) -> Iterator[tuple[FastAPI, TestClient]]:
    app = create_app(make_settings(sqlite_url), migrate_on_start=False)
    # A short timeout: a request that waited for itself would fail fast with a 503.
    gate = app.state.runtime.write_gate = WriteGate(1, timeout=0.5)
    app.state.runtime.group_commit.gate = gate  # registrations and batches queue there too
    with ViewerClient(app) as client:
        yield app, client


def test_a_request_takes_one_turn_however_often_it_asks(
    gated_app: tuple[FastAPI, TestClient],
) -> None:
    app, client = gated_app

    @app.get("/twice")
    def twice(_a: WriteGateDep, store: StoreDep, _b: UncachedTurn) -> int:
        return 1 if store.state().revision >= 0 else 0

    for _ in range(3):  # and gives it back each time
        r = client.get("/twice")
        assert r.status_code == 200, r.text


def test_a_request_waits_for_the_turn_and_gets_a_503_when_it_does_not_come(
    gated_app: tuple[FastAPI, TestClient],
) -> None:
    app, client = gated_app
    entered, release = threading.Event(), threading.Event()

    @app.get("/hold")
    def hold(_turn: WriteGateDep) -> None:
        entered.set()
        release.wait(10.0)

    holder = threading.Thread(target=lambda: client.get("/hold"), daemon=True)
    holder.start()
    try:
        assert entered.wait(10.0)
        r = client.post("/v1/vehicles", json={"name": "late"}, headers={"Authorization": "x"})
        assert r.status_code == 401  # refused before it queues for the gate
        r = client.post(
            "/v1/vehicles", json={"name": "late"}, headers={"Authorization": "Bearer bad"}
        )
        assert r.status_code == 401
        admin = {
            "Authorization": f"Bearer {app.state.runtime.settings.admin_token.get_secret_value()}"
        }
        r = client.post("/v1/vehicles", json={"name": "late"}, headers=admin)
        assert r.status_code == 503, r.text
        assert r.json()["error"] == "unavailable"
        assert r.headers["Retry-After"] == str(RETRY_AFTER_S)
    finally:
        release.set()
        holder.join(10.0)
    assert client.get("/v1/vehicles").json() == []  # the refused registration did nothing
    r = client.post("/v1/vehicles", json={"name": "on time"}, headers=admin)
    assert r.status_code == 201, r.text


def test_a_pool_timeout_is_a_503(gated_app: tuple[FastAPI, TestClient]) -> None:
    app, client = gated_app

    @app.get("/starved")
    def starved() -> None:
        raise sqlalchemy.exc.TimeoutError("QueuePool limit of size 1 overflow 0 reached")

    r = client.get("/starved")
    assert r.status_code == 503
    assert r.json()["error"] == "unavailable"
    assert r.headers["Retry-After"] == str(RETRY_AFTER_S)
