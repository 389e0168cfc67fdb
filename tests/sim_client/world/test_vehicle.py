"""One vehicle's state machine: phases, stale events, orders and customers."""

from __future__ import annotations

import pytest

from sim_client.world._pedestrians import Customer
from sim_client.world._vehicle import Phase, Vehicle


def test_a_new_vehicle_is_transient_and_wants_an_order() -> None:
    v = Vehicle(2, node=7, vehicle_id="v3")
    assert (v.index, v.id, v.node) == (2, "v3", 7)
    assert v.phase is Phase.TRANSIENT and not v.driving and not v.waiting
    assert v.needs_order and not v.serving and v.applied is None
    assert v.anchor() == 7
    assert v.next_link() is None


def test_every_transition_that_leaves_a_wait_makes_its_events_stale() -> None:
    v = Vehicle(0, node=1, vehicle_id="v")
    heartbeat = v.wait(10.0)
    assert v.waiting and v.obs_start == 10.0 and v.is_current(heartbeat)
    assert v.hailable_at(1) and not v.hailable_at(2)
    v.leave()
    assert v.phase is Phase.TRANSIENT and not v.is_current(heartbeat)
    assert not v.hailable_at(1)

    again = v.wait(20.0)
    departure = v.cancel_pending()
    assert v.waiting and not v.is_current(again) and v.is_current(departure)

    v.drive(5, heading=4, t=30.0)
    assert v.driving and not v.is_current(departure)
    assert (v.link, v.heading, v.link_start) == (5, 4, 30.0)
    assert v.anchor() == 4 and v.node == 1  # the order starts where the link ends
    assert not v.hailable_at(1)
    assert v.arrive() == 4
    assert v.node == 4 and v.phase is Phase.TRANSIENT


def test_a_serving_vehicle_cannot_be_hailed() -> None:
    v = Vehicle(0, node=1, vehicle_id="v")
    c = Customer(index=0, route=0, node=1, destination=3, time=5.0)
    v.follow(4, [9], wait_node=None)
    v.board(c, (1, 2))
    assert v.serving and v.customer is c and list(v.path) == [1, 2]
    assert v.applied is None and v.wait_node is None and not v.needs_order
    v.wait(6.0)
    assert not v.hailable_at(1)
    assert v.drop_off() is c
    assert not v.serving and v.customer is None and v.needs_order
    with pytest.raises(RuntimeError, match="no customer"):
        v.drop_off()


def test_an_order_sets_the_path_and_the_wait() -> None:
    v = Vehicle(0, node=1, vehicle_id="v")
    v.follow(3, iter([4, 5]), wait_node=6)
    assert v.applied == 3 and not v.needs_order and v.wait_node == 6
    assert [v.next_link(), v.next_link(), v.next_link()] == [4, 5, None]
    assert [v.next_seq(), v.next_seq()] == [1, 2]


def test_phases_are_ints_for_arrays_and_traces() -> None:
    assert [int(p) for p in Phase] == [0, 1, 2]
    assert Phase.DRIVING == 2
