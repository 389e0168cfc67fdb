"""The transport protocol, and the check that the transports implement it."""

from __future__ import annotations

from typing import Any

from sim_client.transport import Transport
from tests.sim_client.transports.conformance import mismatches, protocol_members

Json = dict[str, Any]


class _Faithful:
    def network(self) -> Json:
        return {}

    def register(self, name: str) -> str:
        return name

    def report(self, vehicle_id: str, batch: Json, *, retries: int = 3) -> Json:
        return batch

    def assignment(self, vehicle_id: str) -> Json:
        return {}

    def pushed(self) -> list[Json]:
        return []

    def plan(self) -> Json:
        return {}

    def node_posteriors(self) -> list[Json]:
        return []

    def close(self) -> None:
        return None


class _Drifted(_Faithful):
    def register(self, name: str, fleet: str) -> str:  # a new required parameter
        return name

    def report(self, vid: str, batch: Json) -> Json:  # renamed
        return batch

    def plan(self) -> list[Json]:  # type: ignore[override]
        return []

    pushed = None  # type: ignore[assignment]


def test_the_protocol_has_the_documented_members() -> None:
    assert protocol_members(Transport) == [
        "assignment",
        "close",
        "network",
        "node_posteriors",
        "plan",
        "pushed",
        "register",
        "report",
    ]


def test_the_check_accepts_a_faithful_class_and_names_what_drifted() -> None:
    assert mismatches(_Faithful) == []
    problems = mismatches(_Drifted)
    assert [p.split(":")[0] for p in problems] == ["plan", "pushed", "register", "report"]
    assert "returns list" in problems[0]
