"""The in-memory store behaves as the SQL store: the same service calls give the same answers.

A scripted fleet (fixed ids, random but seeded reports, the vehicles' clocks apart and their
batches out of order) drives ``ingest`` and the ``Dispatcher`` on both stores; every
assignment, plan, posterior and the event-time clock must agree exactly.  A write transaction
that raises leaves the in-memory tables as they were.
"""

from __future__ import annotations

import dataclasses
import random
from typing import Any

import pytest
from sqlalchemy import select

from app.dashboard import service as dashboard_service
from app.dispatching import counters
from app.dispatching.service import Dispatcher
from app.engine import Network, grid_network
from app.errors import Conflict, Invalid
from app.main import create_app
from app.models import ServiceState
from app.observability import Metrics
from app.observations.schemas import BatchCreate
from app.observations.service import ingest
from app.scenarios import paper_campus_network_data
from app.settings import Settings
from app.store import AssignmentView, OrderRow
from app.store.memory import MemoryStores
from app.vehicles import service as vehicles_service
from tests.conftest import ViewerClient, make_settings
from tests.e2e.server import stored_totals

VEHICLES = ("va", "vb", "vc", "vd")
# How far ahead each vehicle's clock runs: vd leads by three horizons, alone.
SKEW_S = {"va": 0.0, "vb": 45.0, "vc": 0.0, "vd": 900.0}


class _Memory:
    def __init__(self, settings: Settings, net: Network) -> None:
        self.settings = settings
        self.metrics = Metrics()
        self.stores = MemoryStores(net, name="paper-campus")


def _script(net: Network, seed: int) -> list[tuple[str, dict[str, Any]]]:
    """Reports of a wandering fleet: moves, link counts, node sightings, pickups, drop-offs."""
    rng = random.Random(seed)
    out: list[tuple[str, dict[str, Any]]] = []
    seq = dict.fromkeys(VEHICLES, 0)
    node = {v: rng.randrange(net.n_nodes) for v in VEHICLES}
    serving = dict.fromkeys(VEHICLES, False)
    for k in range(160):
        v = VEHICLES[k % len(VEHICLES)]
        # Now and then a batch cut before the vehicle's previous one (it arrives late).
        t = max(0.0, 7.5 * k + SKEW_S[v] - rng.choice((0.0, 0.0, 0.0, 40.0)))
        seq[v] += 1
        body: dict[str, Any] = {"seq": seq[v], "event_time": t}
        if k >= len(VEHICLES):
            link = int(rng.choice(list(net.out_links(node[v]))))
            node[v] = int(net.link_destination[link])
            body["link_counts"] = [
                {
                    "link": net.link_ids[link],
                    "pedestrians": rng.randrange(4),
                    "window_s": 12.5,
                    "time": t,
                }
            ]
            body["node_observations"] = [
                {
                    "node": net.node_ids[node[v]],
                    "non_customers": rng.randrange(3),
                    "window_s": 3.0,
                    "time": t,
                },
                # And a hot node everyone watches: windows overlapping across vehicles and
                # batches, some late, some straddling the watermark.
                {
                    "node": net.node_ids[0],
                    "non_customers": rng.randrange(9),
                    "window_s": rng.choice((2.5, 10.0, 40.0)),
                    "time": t - rng.choice((0.0, 0.0, 5.0, 20.0)) if t >= 20.0 else t,
                },
            ]
            if serving[v] and rng.random() < 0.4:
                serving[v] = False
                body["dropoffs"] = [{"node": net.node_ids[node[v]], "time": t}]
            elif not serving[v] and rng.random() < 0.15:
                serving[v] = True
                body["pickups"] = [{"node": net.node_ids[node[v]], "time": t}]
        body["status"] = {
            "node": net.node_ids[node[v]],
            "state": "serving" if serving[v] else "free",
            "time": t,
        }
        out.append((v, body))
    return out


def _every_other_read(store: Any, settings: Settings, vehicle_id: str) -> list[Any]:
    """What the fleet, hails, network and token reads answer (ids of networks aside)."""
    network_id, _net = store.current_network()
    row = store.network_row()
    return [
        [v.model_dump() for v in vehicles_service.fleet(store)],
        [v.model_dump() for v in dashboard_service.fleet(store)],
        [c.model_dump() for c in counters.hails(store)],
        [h.model_dump() for h in dashboard_service.hails_per_horizon(store, 300.0, limit=3)],
        store.hails_per_horizon(network_id, limit=2),
        (row.name, row.nodes, row.links, store.has_network()),
        (store.token_hash(vehicle_id), store.token_hash("nobody"), store.token_hash("v\x00")),
        (store.token_owner(f"digest-{vehicle_id}"), store.token_owner("digest-nobody")),
        [_ingest_view(store, v, network_id) for v in (vehicle_id, "nobody", "v\x00")],
        # The revisions differ by the start-up network load, which only the service has.
        (store.state().clock, store.state().started),
    ]


def _ingest_view(store: Any, vehicle_id: str, network_id: int) -> tuple[Any, ...]:
    """A vehicle's ingest view, its network as whether it is the current one."""
    view = store.ingest_view(vehicle_id)
    return (view.clock, view.network_id == network_id, view.token_hash)


def _view(view: AssignmentView) -> tuple[Any, ...]:
    """A vehicle's assignment view, revisions as whether they agree (the service's start-up
    network load bumps them once more) and without the network's id."""
    state = view.state
    return (
        (state.clock, state.started, state.assigned_horizon),
        state.assigned_revision == state.fleet_revision,
        view.token_hash,
        view.order,
        (view.plan_status, view.plan_vehicles, view.placed),
    )


def _run(ctx: Any, script: list[tuple[str, dict[str, Any]]]) -> list[Any]:
    with ctx.stores.write() as store:
        for v in VEHICLES:
            store.add_vehicle(v, f"shuttle {v}", f"digest-{v}")
            store.bump_fleet()
    dispatcher = Dispatcher(ctx)
    seen: list[Any] = []
    for v, body in script:
        with ctx.stores.write() as store:
            ack = ingest(store, ctx, v, BatchCreate.model_validate(body))
        seen.append(ack.model_dump())
        with ctx.stores.read() as store:
            view = store.assignment_view(v)
            seen.append(_view(view))
            quick = dispatcher.assignment_if_current(store, view, v)
            seen.append(None if quick is None else quick.model_dump())
        current = dispatcher.refresh()
        with ctx.stores.read() as store:
            slow = dispatcher.assignment(store, current, v)
            # Brought up to date: the one-snapshot read answers as the long way does.
            assert dispatcher.assignment_if_current(store, store.assignment_view(v), v) == slow
            seen.append(slow.model_dump())
        if body["seq"] % 5 == 0:
            with ctx.stores.write() as store:  # it locks the row: in a write transaction
                found = [store.vehicle_and_order(u) for u in (v, "nobody")]
                assert found[0] == (store.vehicle(v), store.order(v))
                seen.append(found)
            with ctx.stores.read() as store:
                seen.append([a.model_dump() for a in dispatcher.assignments(store, current)])
                plan = dispatcher.plan(store, dispatcher.refresh(assign=False))
                seen.append(plan.model_dump(exclude={"compute_ms"}))
                seen.append([n.model_dump() for n in dispatcher.node_posteriors(store)])
                seen.append([n.model_dump() for n in dispatcher.link_posteriors(store)])
                seen.append(_every_other_read(store, ctx.settings, v))
    with ctx.stores.write() as store:
        network_id, net = store.current_network()
        seen.append(store.node_watermarks(network_id, range(net.n_nodes)))
    seen.append(_clock_row(ctx.stores))
    return seen


def _clock_row(stores: Any) -> tuple[Any, ...]:
    """The clock and the two latest event times it is kept by."""
    if isinstance(stores, MemoryStores):
        t = stores._tables
        return (t.clock, t.clock_lead_vehicle, t.clock_lead, t.clock_second)
    with stores.read() as store:
        query = select(
            ServiceState.clock,
            ServiceState.clock_lead_vehicle,
            ServiceState.clock_lead,
            ServiceState.clock_second,
        )
        return tuple(store.session.execute(query).one())


@pytest.mark.parametrize(
    ("planner", "half_life"),
    [
        ("chance_constrained", None),
        ("expected_value", None),
        ("sensing", None),
        # Forgetting: the weighted posteriors from both stores' sums agree to the last bit.
        ("pooled_served", 120.0),
    ],
)
def test_memory_store_answers_as_the_sql_store(
    database_url: str, planner: str, half_life: float | None
) -> None:
    settings = make_settings(database_url, planner=planner, half_life_s=half_life)
    with ViewerClient(create_app(settings, migrate_on_start=False)) as client:
        runtime = client.app.state.runtime  # type: ignore[attr-defined]
        with runtime.stores.read() as store:
            _id, net = store.current_network()
        script = _script(net, seed=7)
        sql = _run(runtime, script)
    memory = _run(_Memory(settings, net), script)
    assert len(sql) == len(memory)
    for i, (a, b) in enumerate(zip(sql, memory, strict=True)):
        assert a == b, f"step {i} differs"
    hot = [
        o
        for _v, body in script
        for o in body.get("node_observations", [])
        if o["node"] == net.node_ids[0]
    ]
    # The hot node's watermark is the latest end of its windows; it counted fewer pedestrians
    # than were reported.  (The counts as stored: with forgetting, the last node posteriors,
    # five answers back, weigh vd's observations, ahead of the clock, more than one each.)
    assert memory[-2][0] == round(max(o["time"] for o in hot) * 1e6)
    counted = stored_totals(database_url).non_customers[net.node_ids[0]]
    assert 0 < counted < sum(o["non_customers"] for o in hot)
    assert memory[-5][0]["node"] == net.node_ids[0] and memory[-5][0]["non_customers"] > 0
    # The clock is the second-latest of the vehicles' latest event times, never vd's.
    latest = {v: max(b["event_time"] for u, b in script if u == v) for v in VEHICLES}
    second = sorted(latest.values())[-2]
    assert memory[-1] == (second, "vd", latest["vd"], second)
    assert second < latest["vd"] - 800


def _tables(stores: MemoryStores) -> Any:
    """Every table and counter, copied."""
    t = stores._tables
    return {
        f.name: (dict(v) if isinstance(v := getattr(t, f.name), dict) else v)
        for f in dataclasses.fields(t)
    }


def test_a_failed_write_changes_nothing() -> None:
    net = Network.from_dict(paper_campus_network_data(), route_links=5)
    ctx = _Memory(Settings(database_url="sqlite://", admin_token="x"), net)
    with ctx.stores.write() as store:
        store.add_vehicle("va", "va", "-")
        store.bump_fleet()
    script = _script(net, seed=3)
    for v, body in script[:12]:
        if v == "va":
            with ctx.stores.write() as store:
                ingest(store, ctx, v, BatchCreate.model_validate(body))
    Dispatcher(ctx).refresh()
    before = _tables(ctx.stores)
    body = {
        "seq": 99,
        "event_time": 500.0,
        "link_counts": [
            {"link": net.link_ids[0], "pedestrians": 3, "window_s": 5.0, "time": 500.0}
        ],
        "node_observations": [
            {"node": net.node_ids[2], "non_customers": 4, "window_s": 30.0, "time": 500.0}
        ],
        "pickups": [{"node": net.node_ids[0], "time": 500.0}],
        "status": {"node": net.node_ids[1], "state": "serving", "time": 500.0},
    }
    with pytest.raises(RuntimeError), ctx.stores.write() as store:
        ingest(store, ctx, "va", BatchCreate.model_validate(body))
        store.put_orders([OrderRow("va", 9, "wait", 0, (), 99)])
        raise RuntimeError("fails after every write")
    assert _tables(ctx.stores) == before
    # The same batch then goes through whole, and a retry with another body is a conflict.
    with ctx.stores.write() as store:
        assert not ingest(store, ctx, "va", BatchCreate.model_validate(body)).duplicate
    assert _tables(ctx.stores) != before
    with pytest.raises(Conflict), ctx.stores.write() as store:
        ingest(store, ctx, "va", BatchCreate.model_validate({**body, "event_time": 501.0}))
    bad = {**body, "seq": 100, "pickups": [{"node": "nowhere", "time": 500.0}]}
    after = _tables(ctx.stores)
    with pytest.raises(Invalid, match=r"pickups\[0\]\.node"), ctx.stores.write() as store:
        ingest(store, ctx, "va", BatchCreate.model_validate(bad))
    assert _tables(ctx.stores) == after


def test_a_new_network_starts_every_statistic_at_zero() -> None:
    """The watched time too: a smaller network next must not inherit (or index past) the old
    one's rows, as the SQL store's new rows start at 0."""
    net = Network.from_dict(paper_campus_network_data(), route_links=5)
    ctx = _Memory(Settings(database_url="sqlite://", admin_token="x"), net)
    with ctx.stores.write() as store:
        store.add_vehicle("va", "va", "-")
        window = {"node": net.node_ids[-1], "non_customers": 2, "window_s": 10.0, "time": 10.0}
        body = {"seq": 1, "event_time": 10.0, "node_observations": [window]}
        ingest(store, ctx, "va", BatchCreate.model_validate(body))
        nid, _ = store.current_network()
        assert store.stats(nid, net).node_window_s[-1] == 10.0
        small = grid_network(2, 2)
        store.add_network("small", small)
        nid, _ = store.current_network()
        stats = store.stats(nid, small)
    assert stats.node_window_s.tolist() == [0.0] * small.n_nodes
    assert stats.non_customers.tolist() == [0.0] * small.n_nodes
