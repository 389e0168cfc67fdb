"""The WebSocket messages' JSON Schemas (docs/ws-schemas/): committed as generated, and true of
the messages a live ``hailfleet serve`` sends.

Regenerate them with ``.venv/bin/python -m app.streams.schemas``.
"""

from __future__ import annotations

import copy
import json
from pathlib import Path
from typing import Any

import httpx
import jsonschema_rs
import pytest
from websockets.sync.client import ClientConnection, connect

from app.dispatching.schemas import AssignmentPublic
from app.streams.schemas import (
    MESSAGES,
    AssignmentMessage,
    StreamMessage,
    json_schemas,
    main,
    schema_text,
)
from app.streams.service import DashboardMessage
from tests.conftest import ADMIN
from tests.e2e.server import Server

ROOT = Path(__file__).resolve().parents[2]
SCHEMAS = ROOT / "docs" / "ws-schemas"
TIMEOUT_S = 10.0
REGENERATE = "regenerate them: .venv/bin/python -m app.streams.schemas"


def _committed(name: str) -> dict[str, Any]:
    schema: dict[str, Any] = json.loads((SCHEMAS / name).read_text(encoding="utf-8"))
    return schema


def _strict(schema: dict[str, Any]) -> dict[str, Any]:
    """`schema` with no property allowed beyond those it names, at every level."""
    out = copy.deepcopy(schema)

    def close(node: Any) -> None:
        if isinstance(node, dict):
            if "properties" in node:
                node["additionalProperties"] = False
            for value in node.values():
                close(value)
        elif isinstance(node, list):
            for value in node:
                close(value)

    close(out)
    return out


def test_the_committed_schemas_are_the_generated_ones() -> None:
    generated = json_schemas()
    assert sorted(p.name for p in SCHEMAS.glob("*.json")) == sorted(generated), REGENERATE
    for name, schema in generated.items():
        assert (SCHEMAS / name).read_text(encoding="utf-8") == schema_text(schema), REGENERATE


def test_the_generator_writes_what_is_committed(tmp_path: Path) -> None:
    assert main([str(tmp_path)]) == 0
    for name in MESSAGES:
        assert (tmp_path / name).read_text() == (SCHEMAS / name).read_text()


def test_the_message_models_add_no_field_to_the_wire_models() -> None:
    assert list(AssignmentMessage.model_fields) == list(AssignmentPublic.model_fields)
    assert list(StreamMessage.model_fields) == list(DashboardMessage.model_fields)
    for name, model in MESSAGES.items():
        schema = _committed(name)
        assert schema["$schema"] == "https://json-schema.org/draft/2020-12/schema"
        assert schema["required"] == list(model.model_fields), "every field is always sent"
        assert all(p.get("description") for p in schema["properties"].values()), name


def test_the_examples_validate() -> None:
    for name in MESSAGES:
        schema = _committed(name)
        validator = jsonschema_rs.validator_for(_strict(schema))
        for example in schema.get("examples", []):
            validator.validate(example)


def _receive(ws: ClientConnection) -> dict[str, Any]:
    text = ws.recv(timeout=TIMEOUT_S)
    assert isinstance(text, str)
    message: dict[str, Any] = json.loads(text)
    return message


def _last(ws: ClientConnection, message: dict[str, Any]) -> dict[str, Any]:
    """The last message `ws` sends before it falls silent for a second (`message` if none)."""
    while True:
        try:
            text = ws.recv(timeout=1.0)
        except TimeoutError:
            return message
        assert isinstance(text, str)
        message = json.loads(text)


def _validate(name: str, message: dict[str, Any]) -> None:
    jsonschema_rs.validator_for(_committed(name)).validate(message)
    # Nothing the schema does not name: the schemas leave room for fields added later, the
    # service's own messages must not need it.
    jsonschema_rs.validator_for(_strict(_committed(name))).validate(message)


def _connect(server: Server, path: str, token: str) -> ClientConnection:
    return connect(
        f"ws://127.0.0.1:{server.port}{path}",
        additional_headers={"Authorization": f"Bearer {token}"},
        max_size=2**24,
        open_timeout=TIMEOUT_S,
        proxy=None,
    )


@pytest.mark.timeout(120)
def test_live_messages_validate_against_the_committed_schemas(tmp_path: Path) -> None:
    database = f"sqlite:///{tmp_path / 'hailfleet.db'}"
    with (
        Server(database, ADMIN, log_dir=tmp_path) as server,
        httpx.Client(base_url=server.url, timeout=TIMEOUT_S, trust_env=False) as client,
    ):
        created = client.post("/v1/vehicles", json={"name": "s"}, headers=server.admin).json()
        vid, auth = created["id"], {"Authorization": f"Bearer {created['token']}"}

        def report(body: dict[str, Any]) -> None:
            sent = client.post(f"/v1/vehicles/{vid}/observations", json=body, headers=auth)
            assert sent.status_code == 200, sent.text

        with (
            _connect(server, f"/v1/vehicles/{vid}/assignments", created["token"]) as orders,
            _connect(server, "/v1/stream", ADMIN) as stream,
        ):
            first, snapshot = _receive(orders), _receive(stream)
            assert (first["kind"], first["version"], snapshot["type"]) == ("idle", 1, "snapshot")
            report(
                {
                    "seq": 1,
                    "event_time": 120.0,
                    "link_counts": [
                        {"link": "n01->n00", "pedestrians": 3, "window_s": 21.5, "time": 118.5}
                    ],
                    "status": {"node": "n00", "state": "free", "time": 120.0},
                }
            )
            second, update = _receive(orders), _receive(stream)
            report({"seq": 2, "event_time": 150.0, "pickups": [{"node": "n00", "time": 150.0}]})
            third = _receive(orders)
            update = _last(stream, update)
            assert second["version"] == 2 and third["kind"] == "serve"
            assert update["type"] == "update" and update["clock"] == 150.0

            got = client.get(f"/v1/vehicles/{vid}/assignment", headers=auth).json()
            plan = client.get("/v1/plan", headers=auth).json()
            nodes = client.get("/v1/posteriors/nodes", headers=auth).json()
            links = client.get("/v1/posteriors/links", headers=auth).json()

    for message in (first, second, third):
        _validate("assignments.json", message)
    for message in (snapshot, update):
        _validate("stream.json", message)
    # The messages are the GETs' bodies, as documented.
    assert third == got
    assert (update["plan"], update["nodes"], update["links"]) == (plan, nodes, links)
