"""Every operation of the OpenAPI, driven with generated input (schemathesis): never a 5xx.

One campaign on one fresh SQLite database, in-process over ASGI, with real credentials (the
admin token for admin operations, a registered vehicle's own token and id for vehicle ones):

* schemathesis' coverage cases (boundaries, missing and wrong-typed fields, odd media types and
  methods), positive and negative;
* Hypothesis cases from the schema, positive and negative; positive observation batches,
  forecasts and networks are partly *grounded* (their ids mapped to the current network's), so
  that many are accepted and the planner and posteriors see odd but valid data;
* then a second pass after the network is replaced.

Grounded link counts are kept below one pedestrian per 10 s: near a thousand expected
customers per node and horizon the engine's predictive distribution loses its mass above ~1000
counts and planning fails (a known engine bug, pinned by an ``xfail`` test in
``tests/dispatching/test_endpoints.py``); this campaign looks for everything else.

Every response must be below 500; every 4xx to a write must leave the database as it was; and
at the end the statistics replayed from the event log must equal the stored ones.
"""

from __future__ import annotations

import zlib
from collections import Counter
from collections.abc import Callable
from dataclasses import dataclass, field
from typing import Any

import pytest
import schemathesis
from fastapi import FastAPI
from fastapi.testclient import TestClient
from hypothesis import HealthCheck, Phase, given, settings
from schemathesis import Case, GenerationMode
from schemathesis.checks import not_a_server_error
from schemathesis.config._checks import NEGATIVE_DATA_REJECTION_EXPECTED_STATUSES
from schemathesis.core.parameters import ParameterLocation
from schemathesis.python import asgi
from schemathesis.specs.openapi.checks import (
    ignored_auth,
    negative_data_rejection,
    response_schema_conformance,
)
from sqlalchemy import func, select
from sqlalchemy.orm import Session

from app.engine import grid_network
from app.main import create_app
from app.models import (
    Batch,
    HailCount,
    LinkStat,
    NetworkRecord,
    NodeStat,
    ServiceState,
    Vehicle,
)
from app.observations.rebuild import rebuild
from app.runtime import Runtime
from app.store.log import LogStore
from tests.conftest import ADMIN, make_settings, register

# Hypothesis examples per operation and generation mode, in the first pass and the second.
EXAMPLES = 40
EXAMPLES_AFTER_REPLACE = 15
OBSERVATIONS = "POST /v1/vehicles/{vehicle_id}/observations"
CHECKS = [not_a_server_error, response_schema_conformance, negative_data_rejection, ignored_auth]
# A rejection of invalid input: schemathesis' defaults, and 413 for a body over a size limit.
REJECTIONS = [*NEGATIVE_DATA_REJECTION_EXPECTED_STATUSES, "413"]

_SETTINGS = settings(
    deadline=None,
    database=None,
    phases=[Phase.explicit, Phase.generate],
    suppress_health_check=list(HealthCheck),
)


def _pick(items: list[str], key: object) -> str:
    """A deterministic choice of `items` for a generated value."""
    return items[zlib.crc32(repr(key).encode()) % len(items)]


def _snapshot(session: Session) -> tuple[Any, ...]:
    """Everything a rejected write must leave alone."""

    def total(*columns: Any) -> tuple[Any, ...]:
        return tuple(
            session.execute(select(*(func.coalesce(func.sum(c), 0) for c in columns))).one()
        )

    state = session.get(ServiceState, 1)
    assert state is not None
    return (
        session.scalar(select(func.count()).select_from(Batch)),
        session.scalar(select(func.count()).select_from(NetworkRecord)),
        session.scalar(select(NetworkRecord.id).where(NetworkRecord.current)),
        tuple(
            session.execute(
                select(Vehicle.id, Vehicle.state, Vehicle.node_index, Vehicle.state_time).order_by(
                    Vehicle.id
                )
            ).all()
        ),
        total(LinkStat.pedestrians, LinkStat.window_us),
        total(NodeStat.customers, NodeStat.non_customers),
        total(HailCount.served),
        (state.clock, state.started, state.fleet_revision),
    )


@dataclass
class _Campaign:
    app: FastAPI
    client: TestClient
    runtime: Runtime
    vehicle_id: str
    vehicle_auth: dict[str, str]
    schema: Any = None
    nodes: list[str] = field(default_factory=list)
    links: list[str] = field(default_factory=list)
    statuses: Counter[tuple[str, int]] = field(default_factory=Counter)
    failures: list[str] = field(default_factory=list)
    next_seq: int = 1_000_000

    def __post_init__(self) -> None:
        self.session = asgi.get_client(self.app)  # not entered: the TestClient owns the lifespan
        self.refresh_ids()

    def refresh_ids(self) -> None:
        net = self.client.get("/v1/network", headers={"Authorization": f"Bearer {ADMIN}"}).json()
        self.nodes = [n["id"] for n in net["nodes"]]
        self.links = [link["id"] for link in net["links"]]

    # -- grounding: generated values mapped onto the current network --------------------

    def ground(self, case: Case) -> None:
        body = case.body
        if case.operation.label == OBSERVATIONS and isinstance(body, dict):
            if zlib.crc32(repr(body.get("seq")).encode()) % 4 == 0:
                return  # a quarter keep their generated ids
            event_time = body["event_time"]
            if zlib.crc32(repr(event_time).encode()) % 2:
                event_time = body["event_time"] = event_time % 3000.0
            for key, ids, name in (
                ("link_counts", self.links, "link"),
                ("node_observations", self.nodes, "node"),
                ("pickups", self.nodes, "node"),
                ("dropoffs", self.nodes, "node"),
            ):
                for item in body.get(key, []):
                    item[name] = _pick(ids, item[name])
                    item["time"] = min(item["time"], event_time)
                    if "pedestrians" in item:
                        # At most one pedestrian per 10 s: see the module docstring.
                        item["pedestrians"] = min(item["pedestrians"], int(item["window_s"] / 10))
            if isinstance(body.get("status"), dict):
                body["status"]["node"] = _pick(self.nodes, body["status"]["node"])
                body["status"]["time"] = min(body["status"]["time"], event_time)
        elif case.operation.label == "GET /v1/nodes/{node_id}/forecast":
            if zlib.crc32(repr(case.query).encode()) % 2:
                case.path_parameters["node_id"] = _pick(self.nodes, case.path_parameters)
        elif case.operation.label == "PUT /v1/network" and isinstance(body, dict):
            # A ring through the first nodes (strongly connected), then chords; unique ids.
            n = min(len(body["nodes"]), len(body["links"]))
            body["nodes"] = body["nodes"][:n]
            ids = [f"{node['id'][:50]}#{i}" for i, node in enumerate(body["nodes"])]
            for node, node_id in zip(body["nodes"], ids, strict=True):
                node["id"] = node_id
            for i, link in enumerate(body["links"]):
                o = i if i < n else zlib.crc32(repr(link["origin"]).encode()) % n
                link["origin"], link["destination"] = ids[o], ids[(o + 1) % n]
                if link.get("id") is not None:
                    link["id"] = f"{link['id'][:100]}#{i}"

    # -- sending ----------------------------------------------------------------------

    def headers(self, case: Case) -> dict[str, str]:
        if case.meta is not None and case.meta.is_negative_at(ParameterLocation.HEADER):
            # The case negates its headers (the Authorization header missing or wrong): sent
            # as generated, or the credentials would undo what it tests.
            return {}
        if "{vehicle_id}" in case.operation.path:
            return self.vehicle_auth
        return {"Authorization": f"Bearer {ADMIN}"}

    def send(self, case: Case) -> None:
        label = case.operation.label
        write = case.operation.method.upper() != "GET"
        before = self._snapshot() if write else None
        try:
            response = case.call_and_validate(
                session=self.session, headers=self.headers(case), checks=CHECKS
            )
        except Exception as exc:  # a failed check or an exception raised through the app
            self.statuses[(label, 500)] += 1
            self.failures.append(f"{label}: {exc!r}"[:3000])
            return
        status = response.status_code
        self.statuses[(label, status)] += 1
        if write and status >= 400 and self._snapshot() != before:
            self.failures.append(f"{label}: {status} changed the database: {case!r}"[:3000])
        if label == "PUT /v1/network" and status == 200:
            self.refresh_ids()

    def _snapshot(self) -> tuple[Any, ...]:
        with self.runtime.stores.read_factory() as session:
            return _snapshot(session)

    # -- the phases -------------------------------------------------------------------

    def coverage(self, operation: Any) -> None:
        config = self.schema.config.generation_for(operation=operation)
        modes = [GenerationMode.POSITIVE, GenerationMode.NEGATIVE]
        for case in self.schema.iter_coverage_cases(
            operation, generation_modes=modes, generation_config=config
        ):
            self.send(case)
            if "vehicle_id" in case.path_parameters:
                # Once more as the authenticated vehicle with an unused `seq`, so that what is
                # tested is the body, not the token or a retry.
                case.path_parameters["vehicle_id"] = self.vehicle_id
                seq = case.body.get("seq") if isinstance(case.body, dict) else None
                if type(seq) is int and 1 <= seq <= 2**53:
                    self.next_seq += 1
                    case.body["seq"] = self.next_seq
                self.send(case)

    def generated(self, operation: Any, mode: GenerationMode, examples: int) -> None:
        fixed = {"vehicle_id": self.vehicle_id} if "{vehicle_id}" in operation.path else None
        strategy = operation.as_strategy(generation_mode=mode, path_parameters=fixed)

        @settings(_SETTINGS, max_examples=examples)
        @given(case=strategy)
        def run(case: Case) -> None:
            if mode is GenerationMode.POSITIVE:
                self.ground(case)
            self.send(case)

        run()


def _has_inputs(operation: Any) -> bool:
    raw = operation.definition.raw
    return bool(raw.get("parameters") or raw.get("requestBody"))


def _each(schema: Any, keep: Callable[[Any], bool]) -> list[Any]:
    return [op for op in (r.ok() for r in schema.get_all_operations()) if keep(op)]


def test_no_generated_request_gets_a_server_error(sqlite_url: str) -> None:
    settings_ = make_settings(sqlite_url)
    app = create_app(settings_, migrate_on_start=False)
    with TestClient(app) as client:
        vehicle_id, auth = register(client)
        campaign = _Campaign(app, client, app.state.runtime, vehicle_id, auth)
        # Place the vehicle and give the posteriors something, so plans assign it.
        seed = {
            "seq": 777,
            "event_time": 10.0,
            "link_counts": [
                {"link": campaign.links[0], "pedestrians": 3, "window_s": 9.0, "time": 10.0}
            ],
            "pickups": [{"node": campaign.nodes[1], "time": 10.0}],
            "status": {"node": campaign.nodes[0], "state": "free", "time": 10.0},
        }
        r = client.post(f"/v1/vehicles/{vehicle_id}/observations", json=seed, headers=auth)
        assert r.status_code == 200, r.text

        config = schemathesis.Config()
        project = config.projects.get_default()
        project.generation.with_security_parameters = False
        project.checks.negative_data_rejection.expected_statuses = REJECTIONS
        # Each phase has its own copy of the defaults, which comes first when a case's checks
        # are configured: set there too, or a 413 in a phase still fails the check.
        for phase in ("examples", "coverage", "fuzzing", "stateful"):
            checks = project.phases.get_by_name(name=phase).checks
            checks.negative_data_rejection.expected_statuses = REJECTIONS
        schema = schemathesis.openapi.from_dict(client.get("/openapi.json").json(), config=config)
        schema.app = app
        schema.location = "/openapi.json"
        campaign.schema = schema

        operations = _each(schema, lambda _op: True)
        assert len(operations) >= 13
        for operation in operations:
            campaign.coverage(operation)
            campaign.generated(operation, GenerationMode.POSITIVE, EXAMPLES)
            if _has_inputs(operation):
                campaign.generated(operation, GenerationMode.NEGATIVE, EXAMPLES)

        # A second pass on a replaced network: old positions and posteriors must not leak.
        grid = {"name": "grid", **grid_network(3, 3).to_dict()}
        r = client.put("/v1/network", json=grid, headers={"Authorization": f"Bearer {ADMIN}"})
        assert r.status_code == 200, r.text
        campaign.refresh_ids()
        for operation in _each(schema, lambda op: op.label != "PUT /v1/network"):
            campaign.generated(operation, GenerationMode.POSITIVE, EXAMPLES_AFTER_REPLACE)

        assert campaign.failures == []
        # The campaign reached every operation's success path and every write's rejections.
        for operation in operations:
            ok = sum(
                n
                for (label, s), n in campaign.statuses.items()
                if label == operation.label and s < 300
            )
            if operation.label != "PUT /v1/network":
                assert ok > 0, (operation.label, campaign.statuses)
        for label in (OBSERVATIONS, "PUT /v1/network", "POST /v1/vehicles"):
            assert any(lab == label and 400 <= s < 500 for lab, s in campaign.statuses), label
        accepted = campaign.statuses[(OBSERVATIONS, 200)]
        assert accepted >= 5, campaign.statuses

        # `hailfleet db rebuild --check`: the stored statistics are what the log implies.
        runtime = app.state.runtime
        with runtime.stores.session_factory() as session:
            replay = rebuild(
                LogStore(session, settings_.route_links), settings_.horizon_s, fix=False
            )
            batches = session.scalar(select(func.count()).select_from(Batch))
            networks = session.scalar(select(func.count()).select_from(NetworkRecord))
        assert replay.differences == []
        assert replay.batches == batches >= 2
        assert networks is not None and networks >= 2


# -- hand-written malformed bodies, on every operation that takes one -------------------

_BODY_OPERATIONS = ["PUT /v1/network", "POST /v1/vehicles", OBSERVATIONS]


def _target(client: TestClient, label: str) -> tuple[str, str, dict[str, str]]:
    method, path = label.split(" ")
    if "{vehicle_id}" in path:
        vehicle_id, auth = register(client)
        return method, path.replace("{vehicle_id}", vehicle_id), auth
    return method, path, {"Authorization": f"Bearer {ADMIN}"}


def _db(client: TestClient) -> tuple[Any, ...]:
    runtime: Runtime = client.app.state.runtime  # type: ignore[attr-defined]
    with runtime.stores.read_factory() as session:
        return _snapshot(session)


@pytest.mark.parametrize("label", _BODY_OPERATIONS)
@pytest.mark.parametrize(
    ("content", "status"),
    [
        (b"{not json", 422),
        (b'{"a": 1,}', 422),
        (b"\xc9\x16", 400),  # not UTF-8
        (b"", 422),
        (b"[]", 422),
        (b'"text"', 422),
        (b"null", 422),
    ],
    ids=["malformed", "trailing-comma", "not-utf8", "empty", "array", "string", "null"],
)
def test_a_malformed_body_is_a_client_error_naming_the_body(
    client: TestClient, label: str, content: bytes, status: int
) -> None:
    method, path, auth = _target(client, label)
    before = _db(client)
    r = client.request(
        method, path, content=content, headers={**auth, "content-type": "application/json"}
    )
    assert r.status_code == status, r.text
    assert r.json()["field"] == "body"
    assert r.json()["error"] in ("invalid", "bad_request")
    assert r.json()["message"]
    assert _db(client) == before


@pytest.mark.parametrize(
    ("label", "content", "field"),
    [
        ("POST /v1/vehicles", b'{"name": NaN}', "name"),
        (OBSERVATIONS, b'{"seq": 1, "event_time": NaN}', "event_time"),
        (OBSERVATIONS, b'{"seq": 1, "event_time": Infinity}', "event_time"),
        (OBSERVATIONS, b'{"seq": NaN, "event_time": 1}', "seq"),
    ],
)
def test_non_finite_numbers_are_refused_naming_the_field(
    client: TestClient, label: str, content: bytes, field: str
) -> None:
    method, path, auth = _target(client, label)
    before = _db(client)
    r = client.request(
        method, path, content=content, headers={**auth, "content-type": "application/json"}
    )
    assert r.status_code == 422, r.text
    assert r.json()["field"] == field
    assert _db(client) == before


def _requests_counted(client: TestClient, method: str, route: str, status: int) -> float:
    for line in client.get("/metrics").text.splitlines():
        if line.startswith(
            f'hailfleet_requests_total{{method="{method}",route="{route}",status="{status}"}}'
        ):
            return float(line.rsplit(" ", 1)[1])
    return 0.0


@pytest.mark.parametrize("chunked", [False, True], ids=["content-length", "chunked"])
@pytest.mark.parametrize("label", _BODY_OPERATIONS)
def test_a_body_over_the_limit_is_413_and_counted_as_413(
    sqlite_url: str, label: str, chunked: bool
) -> None:
    app = create_app(make_settings(sqlite_url, max_body_bytes=1024), migrate_on_start=False)
    with TestClient(app) as client:
        method, path, auth = _target(client, label)
        before = _db(client)
        big = b'{"name": "' + b"x" * 2000 + b'"}'
        content: Any = iter([big[:600], big[600:]]) if chunked else big
        r = client.request(
            method, path, content=content, headers={**auth, "content-type": "application/json"}
        )
        assert ("transfer-encoding" in r.request.headers) == chunked
        assert r.status_code == 413
        assert r.json() == {
            "error": "too_large",
            "message": "request body over 1024 bytes",
            "field": "body",
        }
        assert _db(client) == before
        route = label.split(" ")[1]
        assert _requests_counted(client, method, route, 413) == 1
        assert _requests_counted(client, method, route, 500) == 0


def test_unknown_paths_and_methods_answer_in_the_error_shape(client: TestClient) -> None:
    r = client.get("/v1/nowhere")
    assert r.status_code == 404
    assert r.json() == {"error": "not_found", "message": "Not Found", "field": None}
    r = client.delete("/v1/network")
    assert r.status_code == 405
    assert r.json()["error"] == "method_not_allowed"
    assert "GET" in r.headers["allow"]
