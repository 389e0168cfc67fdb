"""The batch parts are the API's schemas; the sensors read the pedestrians as documented."""

from __future__ import annotations

from types import UnionType
from typing import Any, Union, get_args, get_origin, get_type_hints

import numpy as np
import pytest
from pydantic import BaseModel

from app.engine import grid_network
from app.observations.schemas import (
    BatchCreate,
    DropoffIn,
    LinkCountIn,
    NodeObservationIn,
    PickupIn,
    StatusIn,
)
from sim_client.world import PedestrianRoute
from sim_client.world._pedestrians import PedestrianField
from sim_client.world._sensors import (
    Batch,
    Dropoff,
    LinkCount,
    NodeObservation,
    Pickup,
    Sensors,
    Status,
    batch,
    dropoff,
    link_count,
    node_observation,
    pickup,
    status,
)

NET = grid_network(2, 3)
PAIRS: list[tuple[Any, type[BaseModel]]] = [
    (LinkCount, LinkCountIn),
    (NodeObservation, NodeObservationIn),
    (Pickup, PickupIn),
    (Dropoff, DropoffIn),
    (Status, StatusIn),
    (Batch, BatchCreate),
]


PART_OF = {schema: part for part, schema in PAIRS}


def _as_part(annotation: Any) -> Any:
    """A schema field's type as the parts spell it: models as their part, ``X | None`` as X."""
    if get_origin(annotation) is list:
        return list[_as_part(get_args(annotation)[0])]  # type: ignore[misc]
    if get_origin(annotation) in (Union, UnionType):
        (inner,) = [a for a in get_args(annotation) if a is not type(None)]
        return _as_part(inner)
    return PART_OF.get(annotation, annotation)


@pytest.mark.parametrize(("part", "schema"), PAIRS, ids=[p.__name__ for p, _ in PAIRS])
def test_each_part_has_its_schemas_fields_in_order(part: Any, schema: type[BaseModel]) -> None:
    hints = get_type_hints(part)
    assert list(hints) == list(schema.model_fields)
    assert hints == {name: _as_part(f.annotation) for name, f in schema.model_fields.items()}
    # The API may leave out what the parts always carry, never the other way round.
    required = {name for name, f in schema.model_fields.items() if f.is_required()}
    assert required <= part.__required_keys__


def test_the_builders_give_valid_bodies_that_read_back_unchanged() -> None:
    full = batch(
        3,
        12.5,
        link_counts=[link_count("a->b", 2, 7.5, 12.5)],
        node_observations=[node_observation("b", 1, 30.0, 12.5)],
        pickups=[pickup("b", 12.5)],
        dropoffs=[dropoff("b", 12.5)],
        status=status("b", "serving", 12.5, x=1.0, y=-2.0),
    )
    assert BatchCreate.model_validate(full).model_dump() == full
    bare = batch(4, 13.0)
    assert "status" not in bare
    assert BatchCreate.model_validate(bare).model_dump(exclude_none=True) == bare
    assert status("b", "free", 1.0) == {"node": "b", "state": "free", "time": 1.0}
    assert list(status("b", "free", 1.0, x=0.0, y=0.0)) == ["node", "state", "x", "y", "time"]


def _field() -> PedestrianField:
    """Pedestrians on a 2 x 3 grid; sorted entries, so counts can be checked by hand."""
    routes = [PedestrianRoute("r0c0", "r1c2", gamma=0.2), PedestrianRoute("r1c2", "r0c0", 0.1)]
    rngs = np.random.default_rng(3).spawn(len(routes))
    return PedestrianField(NET, routes, duration_s=600.0, wait_s=60.0, rngs=rngs)


def test_a_traversal_counts_the_pedestrians_who_entered_the_link() -> None:
    field = _field()
    sensors = Sensors(NET, field)
    link = max(range(NET.n_links), key=lambda i: len(field.link_entries[i]))
    entries = field.link_entries[link]
    assert len(entries) > 20
    reading = sensors.traversal(link, 100.0, 250.0)
    assert reading == {
        "link": NET.link_ids[link],
        "pedestrians": sum(100.0 < e <= 250.0 for e in entries),
        "window_s": 150.0,
        "time": 250.0,
    }
    LinkCountIn.model_validate(reading)


def test_node_windows_are_clipped_so_each_arrival_counts_once() -> None:
    field = _field()
    sensors = Sensors(NET, field)
    node = NET.node_index("r0c0")
    arrivals = field.node_arrivals[node]
    first = sensors.node_window(node, 100.0, 200.0)
    assert first == [
        {
            "node": "r0c0",
            "non_customers": sum(100.0 < a <= 200.0 for a in arrivals),
            "window_s": 100.0,
            "time": 200.0,
        }
    ]
    assert first[0]["non_customers"] > 0
    assert sensors.observed_until[node] == 200.0
    # An overlapping window only counts its part after the last one reported.
    second = sensors.node_window(node, 150.0, 260.0)
    assert [(o["window_s"], o["time"]) for o in second] == [(60.0, 260.0)]
    assert second[0]["non_customers"] == sum(200.0 < a <= 260.0 for a in arrivals)
    assert sensors.node_window(node, 0.0, 260.0) == []
    assert sensors.node_window(NET.node_index("r1c1"), 0.0, 50.0)[0]["window_s"] == 50.0


def test_watched_links_are_reported_only_when_asked_for() -> None:
    field = _field()
    node = NET.node_index("r0c1")
    assert Sensors(NET, field).watched_links(node, 0.0, 300.0) == []
    sensors = Sensors(NET, field, waiting_link_counts=True)
    readings = sensors.watched_links(node, 0.0, 300.0)
    assert [r["link"] for r in readings] == [NET.link_ids[i] for i in NET.out_links(node)]
    assert readings == [sensors.traversal(int(i), 0.0, 300.0) for i in NET.out_links(node)]
    assert sensors.watched_links(node, 300.0, 300.0) == []


def test_status_pickup_and_dropoff_name_the_node() -> None:
    sensors = Sensors(NET, _field())
    node = NET.node_index("r1c2")
    x, y = NET.xy[node].tolist()
    assert sensors.status(node, True, 9.0) == {
        "node": "r1c2",
        "state": "serving",
        "x": x,
        "y": y,
        "time": 9.0,
    }
    assert sensors.status(node, False, 9.0)["state"] == "free"
    assert sensors.pickup(node, 9.0) == sensors.dropoff(node, 9.0) == {"node": "r1c2", "time": 9.0}
