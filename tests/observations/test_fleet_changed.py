"""When a report changes the fleet as assignments see it (and so makes them recomputed)."""

from __future__ import annotations

import pytest

from app.engine import grid_network
from app.observations.service import fleet_changed
from app.store import OrderRow, VehicleRow

NET = grid_network(3, 3)
DEST = NET.link_destination
ROUTE = tuple(NET.link_index(i) for i in ("r0c0->r0c1", "r0c1->r0c2", "r0c2->r1c2", "r1c2->r1c1"))


def _v(state: str, node: str | None, last: str | None = None) -> VehicleRow:
    return VehicleRow(
        "v",
        state,
        None if node is None else NET.node_index(node),
        1.0,
        None if last is None else NET.link_index(last),
    )


def _order(kind: str, route: tuple[int, ...] = (), node: int | None = None) -> OrderRow:
    return OrderRow("v", 0, kind, node, route, 1)


@pytest.mark.parametrize(
    ("old", "new", "order", "changed"),
    [
        # First placement, and every change of state.
        (_v("free", None), _v("free", "r0c0"), None, True),
        (_v("free", "r0c0"), _v("serving", "r0c0"), None, True),
        (_v("serving", "r0c1"), _v("free", "r0c2"), _order("serve"), True),
        # Same node, same state: nothing.
        (_v("free", "r0c0"), _v("free", "r0c0"), _order("route", ROUTE), False),
        # A serving vehicle moving: it has no order to change.
        (_v("serving", "r0c0"), _v("serving", "r0c1", "r0c0->r0c1"), _order("serve"), False),
        # An explorer along its route, then at its end.
        (_v("free", "r0c0"), _v("free", "r0c1", "r0c0->r0c1"), _order("route", ROUTE), False),
        (
            _v("free", "r1c2", "r0c2->r1c2"),
            _v("free", "r1c1", "r1c2->r1c1"),
            _order("route", ROUTE),
            True,
        ),
        # Driving to its slot, or moved while waiting.
        (_v("free", "r0c0"), _v("free", "r0c1"), _order("wait", node=8), False),
        # No order yet, or an idle one: a new position matters.
        (_v("free", "r0c0"), _v("free", "r0c1"), None, True),
        (_v("free", "r0c0"), _v("free", "r0c1"), _order("idle"), True),
    ],
)
def test_fleet_changed(
    old: VehicleRow, new: VehicleRow, order: OrderRow | None, changed: bool
) -> None:
    assert fleet_changed(old, new, order, DEST) is changed
