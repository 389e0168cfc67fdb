"""The in-process transport: the service's rules, without HTTP."""

from __future__ import annotations

import pytest

from app.errors import Conflict, Invalid
from app.scenarios import paper_campus_network_data
from sim_client.transports.inprocess import InProcessTransport
from tests.sim_client.transports.conformance import mismatches

DATA = paper_campus_network_data()


def _status(seq: int, t: float, node: str = "n00", **extra: object) -> dict[str, object]:
    return {
        "seq": seq,
        "event_time": t,
        "status": {"node": node, "state": "free", "time": t},
        **extra,
    }


def test_it_is_a_transport() -> None:
    assert mismatches(InProcessTransport) == []


def test_reports_are_validated_idempotent_and_pushed() -> None:
    t = InProcessTransport(DATA, planner="expected_value")
    a, b = t.register("a"), t.register("b")
    assert {x["vehicle_id"] for x in t.pushed()} == {a, b}
    assert t.pushed() == []
    ack = t.report(a, _status(1, 0.0))
    assert not ack["duplicate"]
    assert t.report(a, _status(1, 0.0))["duplicate"]
    with pytest.raises(Conflict):
        t.report(a, _status(1, 5.0))
    with pytest.raises(Invalid, match=r"status\.node"):
        t.report(a, _status(2, 1.0, node="nowhere"))
    assert [x["vehicle_id"] for x in t.pushed()] == [a]
    assert t.assignment(a)["kind"] in {"wait", "route"}
    assert t.assignment(b)["kind"] == "idle"
    assert t.network()["n_nodes"] == len(DATA["nodes"])
    assert len(t.node_posteriors()) == len(DATA["nodes"])


def test_the_oracle_plans_with_the_true_counts() -> None:
    with pytest.raises(ValueError, match="true_counts"):
        InProcessTransport(DATA, planner="oracle")
    with pytest.raises(ValueError, match="true_counts"):
        InProcessTransport(DATA, planner="sensing", true_counts=lambda h: {})
    with pytest.raises(ValueError, match="planner"):
        InProcessTransport(DATA, planner="greedy")
    asked: list[int] = []

    def counts(h: int) -> dict[str, int]:
        asked.append(h)
        return {"n07": 3}

    t = InProcessTransport(DATA, planner="oracle", true_counts=counts)
    for i in range(3):
        v = t.register(f"s{i}")
        t.report(v, _status(1, 10.0, node="n00"))
    plan = t.plan()
    assert plan["planner"] == "oracle"
    assert plan["vehicles"] == {"n07": 3}
    assert asked and asked[-1] == 0
