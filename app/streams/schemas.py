"""The WebSocket messages as pydantic models, and the JSON Schemas made from them.

WebSockets are not part of the OpenAPI document, so their messages are described here and
published as JSON Schemas (draft 2020-12) in ``docs/ws-schemas/``:

``assignments.json``
    :class:`AssignmentMessage`, every message of ``/v1/vehicles/{vehicle_id}/assignments``.
``stream.json``
    :class:`StreamMessage`, every message of ``/v1/stream``.

The models add only documentation (descriptions and an example) to the models the service
serializes its messages with, :class:`~app.dispatching.schemas.AssignmentPublic` and
:class:`~app.streams.service.DashboardMessage`: they have the same fields and types, so the
schemas describe the wire format exactly.  Every field is always sent (``null`` when it has no
value), so every property is required.  Regenerate the committed files with::

    .venv/bin/python -m app.streams.schemas            # writes docs/ws-schemas/*.json

(``tests/docs/test_ws_schemas.py`` fails when they differ from what this module generates, and
checks messages received from a live server against them.)
"""

from __future__ import annotations

import argparse
import json
from collections.abc import Callable, Mapping, Sequence
from pathlib import Path
from typing import Any

from pydantic import BaseModel, ConfigDict
from pydantic.json_schema import GenerateJsonSchema
from pydantic_core import core_schema

from app.dispatching.schemas import AssignmentPublic
from app.streams.service import DashboardMessage

__all__ = [
    "MESSAGES",
    "SCHEMA_DIR",
    "AssignmentMessage",
    "StreamMessage",
    "json_schemas",
    "main",
    "schema_text",
]

SCHEMA_DIR = Path("docs/ws-schemas")
"""Where the schemas are committed, relative to the repository's root."""

_DIALECT = "https://json-schema.org/draft/2020-12/schema"


def _described(
    descriptions: Mapping[str, str], examples: Sequence[Mapping[str, Any]] = ()
) -> Callable[[dict[str, Any], type[Any]], None]:
    """A ``json_schema_extra`` that adds `descriptions` to the model's properties (each must
    exist: a renamed field fails loudly) and `examples` to the model."""

    def extra(schema: dict[str, Any], _cls: type[Any]) -> None:
        properties = schema["properties"]
        for name, text in descriptions.items():
            if name not in properties:
                raise KeyError(f"no field {name!r} to describe")
            properties[name]["description"] = text
        if examples:
            schema["examples"] = [dict(e) for e in examples]

    return extra


class AssignmentMessage(AssignmentPublic):
    """A message of ``/v1/vehicles/{vehicle_id}/assignments``: the vehicle's order, exactly the
    body of ``GET /v1/vehicles/{vehicle_id}/assignment``.

    Sent on connect (the current order) and again whenever the order changes: a new
    ``version`` or ``horizon``, or anything after a new network was loaded.  The latest order
    received is the one to follow.
    """

    model_config = ConfigDict(
        title="AssignmentMessage",
        json_schema_extra=_described(
            {
                "vehicle_id": "the vehicle this order is for (the id its registration returned)",
                "horizon": "index of the planning horizon the order was made in: "
                "floor(event time / HAILFLEET_HORIZON_S); a route being driven keeps the "
                "horizon it was given in",
                "horizon_start": "that horizon's start, event-time seconds",
                "horizon_end": "that horizon's end, event-time seconds",
                "kind": "wait: drive to `node` and wait there for hails; route: drive the "
                "links of `route` in order; serve: carrying a customer, no order until the "
                "drop-off is reported; idle: the service does not know where the vehicle is, "
                "report a status",
                "node": "the node to wait at (kind wait); null otherwise",
                "route": "the link ids to drive, in order (kind route); empty otherwise",
                "version": "grows whenever the vehicle's order changes (tells a new order "
                "from a repeat); starts again from 1 when a new network is loaded",
            },
            [
                {
                    "vehicle_id": "va17f2a4b5a34",
                    "horizon": 0,
                    "horizon_start": 0.0,
                    "horizon_end": 300.0,
                    "kind": "wait",
                    "node": "n21",
                    "route": [],
                    "version": 2,
                }
            ],
        ),
    )


class StreamMessage(DashboardMessage):
    """A message of ``/v1/stream``: the plan and every posterior, as their GETs return them.

    The first message of a connection is a ``snapshot``; then an ``update``, with the same
    fields, whenever anything changed (an accepted batch, a new assignment, a new horizon's
    plan), at most one every 0.2 s.  Every message carries every node and link of the current
    network.
    """

    model_config = ConfigDict(
        title="StreamMessage",
        json_schema_extra=_described(
            {
                "type": "snapshot: the first message of a connection; update: every later one",
                "revision": "the service's revision this message reflects; grows with every "
                "change (accepted batches, assignment changes)",
                "clock": "the service's event-time clock, seconds",
                "plan": "the current horizon's plan, the body of GET /v1/plan",
                "nodes": "every node's posterior, the body of GET /v1/posteriors/nodes",
                "links": "every link's posterior, the body of GET /v1/posteriors/links",
            }
        ),
    )


MESSAGES: dict[str, type[BaseModel]] = {
    "assignments.json": AssignmentMessage,
    "stream.json": StreamMessage,
}
"""The schema files of ``docs/ws-schemas/`` and the models they are generated from."""


class _EveryFieldSent(GenerateJsonSchema):
    """Serialization schemas in which every field is required: the messages are
    ``model_dump_json()`` of the models, which writes every field, defaults included."""

    def field_is_required(
        self,
        field: core_schema.ModelField | core_schema.DataclassField | core_schema.TypedDictField,
        total: bool,
    ) -> bool:
        return True


def json_schemas() -> dict[str, dict[str, Any]]:
    """Every message's JSON Schema, by file name.

    >>> schema = json_schemas()["assignments.json"]
    >>> schema["title"], schema["required"][-1], schema["properties"]["kind"]["enum"]
    ('AssignmentMessage', 'version', ['wait', 'route', 'serve', 'idle'])
    """
    out = {}
    for name, model in MESSAGES.items():
        schema = model.model_json_schema(mode="serialization", schema_generator=_EveryFieldSent)
        out[name] = {"$schema": _DIALECT, **schema}
    return out


def schema_text(schema: Mapping[str, Any]) -> str:
    """A schema as it is committed: indented JSON, keys in the models' order, a final newline."""
    return json.dumps(schema, indent=2, ensure_ascii=False) + "\n"


def main(argv: Sequence[str] | None = None) -> int:
    """Write every schema into a directory (default ``docs/ws-schemas``)."""
    parser = argparse.ArgumentParser(
        prog="python -m app.streams.schemas", description="Write the WebSocket JSON Schemas."
    )
    parser.add_argument("directory", nargs="?", type=Path, default=SCHEMA_DIR)
    args = parser.parse_args(argv)
    directory: Path = args.directory
    directory.mkdir(parents=True, exist_ok=True)
    for name, schema in json_schemas().items():
        (directory / name).write_text(schema_text(schema), encoding="utf-8")
        print(directory / name)
    return 0


if __name__ == "__main__":  # pragma: no cover - the command line
    raise SystemExit(main())
