"""The world against a scripted dispatcher: determinism, bookkeeping, protocol and sensors."""

from __future__ import annotations

import dataclasses
import itertools
import math
from collections import defaultdict
from typing import Any

import numpy as np
import pytest

from app.observations.schemas import BatchCreate
from sim_client.scenarios import scenario
from sim_client.transports.inprocess import InProcessTransport
from sim_client.world import World, constant_profile, paper_campus_scenario, step_profile
from tests.sim_client.world.fakes import ScriptedTransport

SCENARIO = paper_campus_scenario()
ORIGINS = [r.origin for r in SCENARIO.routes if r.customer_fraction > 0]


def _episode(
    seed: int, *, until: float | None = None, scenario: Any = SCENARIO, **fake: Any
) -> tuple[World, ScriptedTransport, Any]:
    world = World(scenario, rng=np.random.default_rng(seed))
    transport = ScriptedTransport(world.network, **fake)
    result = world.run(transport, until=until)
    return world, transport, result


def _by_vehicle(transport: ScriptedTransport) -> dict[str, list[dict[str, Any]]]:
    out: dict[str, list[dict[str, Any]]] = defaultdict(list)
    for vid, batch in transport.batches:
        out[vid].append(batch)
    return out


SURPRISES = {
    1: {
        1: {"kind": "route", "route": ["n00->n01", "n01->n02"]},
        2: {"kind": "serve"},
        3: {"kind": "idle"},
        4: {"kind": "wait", "node": "n32"},
    },
    2: {0: {"kind": "route", "route": []}},
}


def test_same_seed_and_answers_give_the_identical_trace() -> None:
    runs = [_episode(7, waits={0: ORIGINS[0]}, surprises=SURPRISES) for _ in range(2)]
    (w1, t1, r1), (w2, t2, r2) = runs
    assert len(w1.trace) > 1000
    assert w1.trace == w2.trace
    assert t1.batches == t2.batches
    assert t1.calls == t2.calls
    assert r1 == r2
    w3, _, _ = _episode(8, waits={0: ORIGINS[0]}, surprises=SURPRISES)
    assert w3.trace != w1.trace


def test_pedestrians_do_not_depend_on_the_dispatcher() -> None:
    a = World(SCENARIO, rng=np.random.default_rng(3))
    b = World(SCENARIO, rng=np.random.default_rng(3))
    b.run(ScriptedTransport(b.network, waits={0: ORIGINS[1]}))
    assert [a.true_customer_counts(h) for h in range(12)] == [
        b.true_customer_counts(h) for h in range(12)
    ]
    assert a.start_nodes == b.start_nodes


@pytest.mark.parametrize("seed", [0, 1, 2, 3])
def test_every_customer_is_served_or_walked(seed: int) -> None:
    waits = {0: ORIGINS[0], 1: ORIGINS[1], 2: ORIGINS[2]}
    world, _, result = _episode(seed, waits=waits)
    assert result.customers == world.n_customers > 0
    assert result.served + result.walked == result.customers
    assert result.served > 0 and result.walked > 0
    assert result.served_fraction == pytest.approx(result.served / result.customers)
    assert result.dropoffs <= result.served
    short_world, _, short = _episode(seed, until=450.0, waits=waits)
    arrived = sum(c.time < 450.0 for c in short_world._field.customers)
    assert short.customers == arrived
    assert short.served + short.walked == arrived
    assert short.mse_times_s == tuple(60.0 * k for k in range(1, 8))
    assert len(short.horizon_costs) == 2


def test_batches_are_valid_numbered_and_in_time_order() -> None:
    world, transport, result = _episode(5, waits={0: ORIGINS[0]}, surprises=SURPRISES)
    times = [batch["event_time"] for _, batch in transport.batches]
    assert times == sorted(times)
    assert times[-1] <= world.end_time
    assert result.reports == len(transport.batches)
    for vid, batches in _by_vehicle(transport).items():
        assert [b["seq"] for b in batches] == list(range(1, len(batches) + 1)), vid
        for b in batches:
            BatchCreate.model_validate(b)
            if "status" in b:
                assert b["status"]["time"] == b["event_time"]
            for key in ("link_counts", "node_observations", "pickups", "dropoffs"):
                assert all(item["time"] == b["event_time"] for item in b[key])
    first = [batches[0] for batches in _by_vehicle(transport).values()]
    assert [b["event_time"] for b in first] == [0.0] * 5
    assert [b["status"]["node"] for b in first] == list(world.start_nodes)
    assert len(set(world.start_nodes)) == 5
    assert all(b["status"]["state"] == "free" for b in first)


def test_link_counts_and_node_observations_come_from_the_pedestrians() -> None:
    world, transport, result = _episode(6, waits={0: ORIGINS[0], 1: ORIGINS[1]})
    net = world.network
    field = world._field
    traversals = 0
    for batches in _by_vehicle(transport).values():
        node = batches[0]["status"]["node"]
        for b in batches:
            for lc in b["link_counts"]:
                traversals += 1
                link = net.link_index(lc["link"])
                assert net.node_ids[int(net.link_origin[link])] == node
                assert lc["window_s"] == pytest.approx(float(net.link_time[link]))
                t1, t0 = lc["time"], lc["time"] - lc["window_s"]
                entries = field.link_entries[link]
                assert lc["pedestrians"] == sum(t0 - 1e-9 <= e <= t1 for e in entries)
            for ob in b["node_observations"]:
                n = net.node_index(ob["node"])
                t1, t0 = ob["time"], ob["time"] - ob["window_s"]
                arrivals = field.node_arrivals[n]
                assert ob["non_customers"] == sum(t0 + 1e-9 < e <= t1 for e in arrivals)
            if "status" in b:
                node = b["status"]["node"]
    assert traversals == result.link_traversals > 100
    counted = sum(lc["pedestrians"] for _, b in transport.batches for lc in b["link_counts"])
    seen = sum(ob["non_customers"] for _, b in transport.batches for ob in b["node_observations"])
    assert counted > 0 and seen > 0


def test_waiting_vehicles_report_at_least_every_minute() -> None:
    _, transport, _ = _episode(2, waits={0: ORIGINS[0], 1: "n32"})
    for batches in _by_vehicle(transport).values():
        stamped = [b for b in batches if "status" in b]
        for before, after in itertools.pairwise(stamped):
            if not after["link_counts"]:
                assert after["event_time"] - before["event_time"] <= 60.0 + 1e-9
    waiting = [
        b
        for b in _by_vehicle(transport)["veh-1"]
        if b["node_observations"] and not b["link_counts"]
    ]
    assert len(waiting) > 20
    assert all(b["status"]["node"] == "n32" for b in waiting[5:])


def test_pickups_and_dropoffs_follow_the_customers() -> None:
    world, transport, result = _episode(4, waits={0: ORIGINS[0], 1: ORIGINS[1], 2: ORIGINS[2]})
    customers = world._field.customers
    net = world.network
    picked = {}
    for t, kind, vehicle, *rest in world.trace:
        if kind == "pickup":
            c = customers[rest[0]]
            assert c.time <= t < c.time + SCENARIO.wait_s
            assert c.outcome == "served" and c.vehicle == vehicle
            picked[vehicle] = c
        elif kind == "dropoff":
            assert picked.pop(vehicle).index == rest[0]
    assert result.served == sum(c.outcome == "served" for c in customers)
    for batches in _by_vehicle(transport).values():
        for b in batches:
            for p in b["pickups"]:
                assert p["node"] in ORIGINS
                assert b["status"]["state"] == "serving"
            if b["dropoffs"] and not b["pickups"]:
                assert b["status"]["state"] == "free"
    assert sum(len(b["pickups"]) for _, b in transport.batches) == result.served
    assert sum(len(b["dropoffs"]) for _, b in transport.batches) == result.dropoffs
    assert all(net.node_index(o) >= 0 for o in ORIGINS)


def test_horizons_plan_after_the_clock_moves_and_cost_the_plan() -> None:
    fixed = {ORIGINS[0]: 2, "n00": 1}
    world, transport, result = _episode(1, plan_vehicles=lambda h: dict(fixed))
    assert [c for c in transport.calls if c[0] == "plan"] == [("plan", h) for h in range(12)]
    assert result.plans == (fixed,) * 12
    expected = []
    for h in range(12):
        counts = world.true_customer_counts(h)
        expected.append(float(sum((c - fixed.get(n, 0)) ** 2 for n, c in counts.items())))
    assert result.horizon_costs == pytest.approx(expected)
    assert result.max_cost == max(expected)
    # Vehicles 0 and 1 at each horizon start: the clock is the second-latest event time.
    clock_batches = [(vid, b["event_time"]) for vid, b in transport.batches if "status" not in b]
    assert clock_batches == [(v, 300.0 * h) for h in range(1, 12) for v in transport.ids[:2]]


def test_true_customer_counts() -> None:
    world = World(SCENARIO, rng=np.random.default_rng(9))
    counts = [world.true_customer_counts(h) for h in range(12)]
    assert all(list(c) == list(world.network.node_ids) for c in counts)
    assert sum(sum(c.values()) for c in counts) == world.n_customers
    assert {n for c in counts for n, k in c.items() if k} <= set(ORIGINS)
    assert sum(world.true_customer_counts(12).values()) == 0
    assert 40 < world.n_customers < 150  # 90 expected
    with pytest.raises(ValueError, match="horizon"):
        world.true_customer_counts(-1)
    rates = world.true_customer_rates()
    assert sum(rates.values()) == pytest.approx(1.5)
    assert {n for n, r in rates.items() if r} == set(ORIGINS)


def test_estimation_error_against_the_true_rates() -> None:
    truth = World(SCENARIO, rng=np.random.default_rng(0)).true_customer_rates()
    _, _, exact = _episode(0, posterior=lambda n: (1.0, truth[n] / 60.0))
    assert exact.mse_times_s == tuple(60.0 * k for k in range(1, 61))
    assert exact.mse == pytest.approx([0.0] * 60)
    _, _, zero = _episode(0, posterior=lambda n: (0.5, 0.0))
    assert zero.mse == pytest.approx([3 * 0.25 / 33] * 60)
    stationary = exact.stationary_mse
    assert stationary == zero.stationary_mse
    assert stationary[-1] < stationary[0] / 20
    assert stationary[-1] < 0.01


def test_surprising_orders_are_followed() -> None:
    world, transport, _ = _episode(3, surprises=SURPRISES)
    net = world.network
    order_time = next(
        t for t, kind, v, *_ in world.trace if kind == "order" and v == 1 and t >= 300
    )
    links = [
        rest[0]
        for t, kind, v, *rest in world.trace
        if kind == "link" and v == 1 and t >= order_time
    ]
    target = [net.link_index("n00->n01"), net.link_index("n01->n02")]
    pos = next(i for i in range(len(links)) if links[i : i + 2] == target)
    for a, b in itertools.pairwise(links[: pos + 2]):
        assert net.link_destination[a] == net.link_origin[b]
    v4 = [
        b for b in _by_vehicle(transport)["veh-4"] if 300 < b["event_time"] < 600 and "status" in b
    ]
    assert v4[-1]["status"]["node"] == "n32"
    kinds = {(v, rest[0]) for t, kind, v, *rest in world.trace if kind == "order" and t == 300.0}
    assert {(2, "serve"), (3, "idle")} <= kinds
    assert max(b["event_time"] for b in _by_vehicle(transport)["veh-2"]) > 3000.0


def test_unknown_order_kinds_are_rejected() -> None:
    world = World(SCENARIO, rng=np.random.default_rng(0))
    transport = ScriptedTransport(world.network)
    transport.surprises = {1: {0: {"kind": "teleport"}}}
    with pytest.raises(ValueError, match=r"assignment\.kind"):
        world.run(transport)


class _OnTheLink(ScriptedTransport):
    """At each plan, sends every driving vehicle a route that begins with its current link."""

    world: World
    given: dict[int, tuple[int, int]]

    def plan(self) -> dict[str, Any]:
        out = super().plan()
        net = self.net
        fleet = self.world._fleet
        assert fleet is not None
        for v in fleet.vehicles:
            if v.driving and not v.serving:
                d = int(net.link_destination[v.link])
                nxt = int(net.out_links(d)[0])
                self.given[v.index] = (v.link, nxt)
                self._set(v.id, "route", route=[net.link_ids[v.link], net.link_ids[nxt]])
        return out


def test_a_route_starting_with_the_current_link_needs_no_detour() -> None:
    world = World(SCENARIO, rng=np.random.default_rng(2))
    transport = _OnTheLink(world.network)
    transport.world = world
    transport.given = {}
    world.start(transport)
    world.step_until(299.0)
    world.step_until(300.0)
    given = dict(transport.given)
    assert given
    world.step_until(world.end_time)
    for index, (_, nxt) in given.items():
        after = [r[0] for t, k, v, *r in world.trace if k == "link" and v == index and t > 300.0]
        assert after[0] == nxt


def test_step_until_in_pieces_equals_run() -> None:
    whole, _, r1 = _episode(11, waits={0: ORIGINS[0]})
    world = World(SCENARIO, rng=np.random.default_rng(11))
    world.start(ScriptedTransport(world.network, waits={0: ORIGINS[0]}))
    t = 0.0
    while not world.finished:
        t += 7.3
        world.step_until(t)
        assert world.now == min(t, world.end_time)
    assert world.next_event_time() is None
    assert world.trace == whole.trace
    assert world.result() == r1


def test_lifecycle_and_argument_checks() -> None:
    world = World(SCENARIO, rng=np.random.default_rng(0))
    with pytest.raises(RuntimeError, match="start"):
        world.step_until(1.0)
    with pytest.raises(RuntimeError, match="finished"):
        world.result()
    transport = ScriptedTransport(world.network)
    with pytest.raises(ValueError, match="until"):
        world.start(transport, until=4000.0)
    with pytest.raises(ValueError, match="until"):
        world.start(transport, until=0.0)
    world.run(transport, until=120.0)
    with pytest.raises(RuntimeError, match="already started"):
        world.run(transport)
    with pytest.raises(ValueError, match="rng"):
        World(SCENARIO, rng=0)  # type: ignore[arg-type]
    with pytest.raises(ValueError, match="scenario"):
        World(None, rng=np.random.default_rng(0))  # type: ignore[arg-type]
    other = World(
        dataclasses.replace(
            SCENARIO, network_data=paper_campus_scenario(network_seed=5).network_data, routes=()
        ),
        rng=np.random.default_rng(0),
    )
    with pytest.raises(ValueError, match="transport: the dispatcher's network has no"):
        other.start(ScriptedTransport(world.network))


def test_result_to_dict_is_plain_json() -> None:
    import json

    _, _, result = _episode(0, until=300.0)
    data = json.loads(json.dumps(result.to_dict()))
    assert data["customers"] == result.customers
    assert data["mse_times_s"] == [60.0, 120.0, 180.0, 240.0, 300.0]
    assert isinstance(data["horizon_costs"], list) and not math.isnan(data["max_cost"])


def _watching(transport: ScriptedTransport, node: str, out: set[str]) -> list[dict[str, Any]]:
    """vehicle 0's reports while waiting at `node` (a node observation of its own node)."""
    return [
        b
        for b in _by_vehicle(transport)["veh-0"]
        if any(o["node"] == node for o in b["node_observations"])
        and not ({c["link"] for c in b["link_counts"]} - out)
        and b["status"]["node"] == node
    ]


def test_waiting_link_counts_are_the_pedestrians_entering_each_outgoing_link() -> None:
    node = ORIGINS[0]
    world = World(SCENARIO, rng=np.random.default_rng(11), waiting_link_counts=True)
    transport = ScriptedTransport(world.network, waits={0: node})
    world.run(transport)
    net = world.network
    out = {net.link_ids[i] for i in net.out_links(net.node_index(node))}
    watched = [b for b in _watching(transport, node, out) if b["link_counts"]]
    assert len(watched) >= 5
    seen = 0
    for b in watched:
        assert {c["link"] for c in b["link_counts"]} == out
        for c in b["link_counts"]:
            t0 = c["time"] - c["window_s"]
            link = net.link_index(c["link"])
            assert c["pedestrians"] == world._field.link_count(link, t0, c["time"])
            seen += c["pedestrians"]
    assert seen > 0
    # Off by default: the same waiting reports carry no link counts.
    _world, plain, _ = _episode(11, waits={0: node})
    heartbeats = _watching(plain, node, out)
    assert len(heartbeats) >= 5
    assert not any(b["link_counts"] for b in heartbeats)


# -- a time-varying world (RateProfile) ------------------------------------------------------

STEP = dataclasses.replace(SCENARIO, profile=step_profile(SCENARIO.duration_s))


def test_a_constant_profile_plays_the_identical_episode() -> None:
    w1, t1, r1 = _episode(7, waits={0: ORIGINS[0]}, surprises=SURPRISES)
    constant = dataclasses.replace(SCENARIO, profile=constant_profile())
    w2, t2, r2 = _episode(7, scenario=constant, waits={0: ORIGINS[0]}, surprises=SURPRISES)
    assert w1.trace == w2.trace and t1.batches == t2.batches and r1 == r2
    assert (
        w2.true_customer_rates(at=1234.0) == w2.true_customer_rates() == (w1.true_customer_rates())
    )


def test_true_customer_rates_follow_the_profile() -> None:
    world = World(STEP, rng=np.random.default_rng(0))
    mean = world.true_customer_rates()
    assert mean == pytest.approx(
        World(SCENARIO, rng=np.random.default_rng(0)).true_customer_rates()
    )
    node_of = {r: route.origin for r, route in enumerate(STEP.routes) if route.customer_fraction}
    for t, even, odd in ((0.0, 1.5, 0.5), (1799.0, 1.5, 0.5), (1800.0, 0.5, 1.5), (9e9, 0.5, 1.5)):
        now = world.true_customer_rates(at=t)
        assert sum(now.values()) == pytest.approx(
            sum(mean[n] * (odd if r % 2 else even) for r, n in node_of.items())
        )
        for r, node in node_of.items():
            assert now[node] == pytest.approx(mean[node] * (odd if r % 2 else even))
    with pytest.raises(ValueError, match="at"):
        world.true_customer_rates(at=math.nan)


def test_the_estimation_error_compares_with_the_rates_at_the_sample_time() -> None:
    world = World(STEP, rng=np.random.default_rng(0))
    tracking = ScriptedTransport(
        world.network, posterior=lambda n: (1.0, world.true_customer_rates(at=world.now)[n] / 60)
    )
    result = world.run(tracking)
    assert result.mse == pytest.approx([0.0] * 60)
    # An estimate of the episode's average rates is wrong by a factor 1.5 or 0.5 throughout.
    other = World(STEP, rng=np.random.default_rng(0))
    mean = other.true_customer_rates()
    result = other.run(ScriptedTransport(other.network, posterior=lambda n: (1.0, mean[n] / 60)))
    expected = sum((0.5 * r) ** 2 for r in mean.values()) / len(mean)
    assert result.mse == pytest.approx([expected] * 60)
    assert expected == pytest.approx(3 * 0.25**2 / 33)  # three customer routes at 0.5 ped/min


def test_a_step_world_runs_against_the_service_in_process() -> None:
    sc = scenario("paper-campus", profile="step", duration_s=1200.0)
    assert sc.profile is not None and sc.profile.breaks_s == (0.0, 600.0)
    world = World(sc, rng=np.random.default_rng(4))
    service = InProcessTransport(
        sc.network_data,
        planner="expected_value",
        horizon_s=sc.horizon_s,
        route_links=sc.route_links,
    )
    result = world.run(service)
    assert world.finished and result.duration_s == 1200.0
    assert result.customers == result.served + result.walked == world.n_customers > 0
    assert len(result.mse) == 20 and all(math.isfinite(x) for x in result.mse)
    # Demand moved: even customer routes brought their customers before the step, odd after.
    before = {r: 0 for r in range(len(sc.routes))}
    after = dict(before)
    for c in world._field.customers:
        (before if c.time < 600.0 else after)[c.route] += 1
    even = [r for r, route in enumerate(sc.routes) if route.customer_fraction and r % 2 == 0]
    odd = [r for r, route in enumerate(sc.routes) if route.customer_fraction and r % 2 == 1]
    if even:
        assert sum(before[r] for r in even) > sum(after[r] for r in even)
    if odd:
        assert sum(before[r] for r in odd) < sum(after[r] for r in odd)
