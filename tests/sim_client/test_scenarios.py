"""The named scenarios, over other durations, fleets and rate profiles; network files."""

from __future__ import annotations

import json
from pathlib import Path

import pytest

from app.engine import Network
from app.network.schemas import NetworkCreate
from app.scenarios import mit_tech_square_network_data
from sim_client.scenarios import SCENARIOS, network_file_scenario, read_network_file, scenario
from sim_client.world import (
    diurnal_profile,
    paper_campus_scenario,
    random_routes_scenario,
    step_profile,
)


def test_the_defaults_are_the_papers_world() -> None:
    assert scenario("paper-campus") == paper_campus_scenario()
    assert scenario("paper-campus", profile="constant").profile is None
    for name in SCENARIOS:
        assert scenario(name).profile is None and scenario(name).duration_s == 3600.0


def test_a_profile_is_built_for_the_final_duration() -> None:
    s = scenario("paper-campus", profile="diurnal", duration_s=4 * 3600.0, seed=3)
    assert s.duration_s == 4 * 3600.0 and s.profile == diurnal_profile(4 * 3600.0)
    assert s.routes == paper_campus_scenario(seed=3).routes
    m = scenario("mit-tech-square", profile="step", customer_fraction=1.0)
    assert m.profile == step_profile(3600.0)
    assert max(r.customer_fraction for r in m.routes) == 1.0
    longer = scenario("paper-campus", duration_s=7200.0)
    assert longer.duration_s == 7200.0 and longer.profile is None


def test_bad_names_and_durations_are_rejected() -> None:
    with pytest.raises(ValueError, match=r"one of \('constant', 'diurnal', 'step'\)"):
        scenario("paper-campus", profile="weekly")
    with pytest.raises(ValueError, match="scenario must be one of"):
        scenario("campus")
    with pytest.raises(ValueError, match="duration_s"):
        scenario("paper-campus", duration_s=0.0)


def test_the_fleet_size_can_change_up_to_the_nodes() -> None:
    assert scenario("paper-campus", n_vehicles=1).n_vehicles == 1
    assert scenario("paper-campus", n_vehicles=33).n_vehicles == 33
    with pytest.raises(ValueError, match=r"exceeds the 33 nodes of paper-campus.*33 or fewer"):
        scenario("paper-campus", n_vehicles=34)
    for bad in (0, -1, 2.0, True):
        with pytest.raises(ValueError, match=r"n_vehicles \(--vehicles\) must be an integer"):
            scenario("paper-campus", n_vehicles=bad)  # type: ignore[arg-type]
    for bad_s in (0.0, -5.0, float("nan"), float("inf")):
        with pytest.raises(ValueError, match=r"duration_s \(--duration\)"):
            scenario("paper-campus", duration_s=bad_s)


def _write(path: Path, data: object) -> Path:
    path.write_text(json.dumps(data), encoding="utf-8")
    return path


def test_a_network_file_plays_with_the_scenarios_demand_rule(tmp_path: Path) -> None:
    data = {"name": "Tech Square (OSM)", **mit_tech_square_network_data()}
    path = _write(tmp_path / "tech-square.json", data)
    s = network_file_scenario(path, seed=11, customer_fraction=0.25, n_vehicles=8)
    rule = random_routes_scenario(
        {"nodes": data["nodes"], "links": data["links"]},
        seed=11,
        customer_fraction=0.25,
    )
    assert s.routes == rule.routes and len(s.routes) == 10
    assert s.name == "Tech Square (OSM)"
    assert (s.n_vehicles, s.duration_s, s.horizon_s) == (8, 3600.0, 300.0)
    assert s.network().n_nodes == 46
    # Without a name in the file the scenario is named after the file.
    unnamed = _write(tmp_path / "square.json", {"nodes": data["nodes"], "links": data["links"]})
    assert network_file_scenario(unnamed, duration_s=900.0).name == "square"
    assert network_file_scenario(unnamed, duration_s=900.0).duration_s == 900.0


def test_a_network_file_is_read_as_put_v1_network_takes_it(tmp_path: Path) -> None:
    data = mit_tech_square_network_data()
    body = read_network_file(_write(tmp_path / "n.json", data))
    # What the service's own schema accepts, and the engine too.
    assert NetworkCreate.model_validate(body).model_dump(exclude_none=True) == body
    assert Network.from_dict(body).n_links == 97


@pytest.mark.parametrize(
    ("content", "message"),
    [
        (None, "no such file"),
        ("{", "is not JSON"),
        ("[1, 2]", "is not a network: a JSON object"),
        ('{"nodes": []}', "is not a network: nodes: List should have at least 2 items"),
        ("INT_IDS", "is not a network: nodes.0.id: Input should be a valid string"),
        ("EXTRA", "is not a network: colour: Extra inputs are not permitted"),
        ("DISCONNECTED", "is not a valid network: network is not strongly connected"),
        ("SMALL", "has 4 nodes; the demand rule draws ten routes"),
    ],
)
def test_a_bad_network_file_is_one_line_naming_it(
    tmp_path: Path, content: str | None, message: str
) -> None:
    data = mit_tech_square_network_data()
    path = tmp_path / "net.json"
    nodes = [{"id": f"n{i}", "x": 10.0 * i, "y": 0.0} for i in range(4)]
    ring = [
        {"origin": f"n{i}", "destination": f"n{(i + step) % 4}", "length": 10.0, "kind": "path"}
        for i in range(4)
        for step in (1, 3)
    ]
    special: dict[str, object] = {
        "INT_IDS": {**data, "nodes": [{**n, "id": i} for i, n in enumerate(data["nodes"])]},
        "EXTRA": {**data, "colour": "blue"},
        "DISCONNECTED": {**data, "links": [link for link in data["links"][:10]]},
        "SMALL": {"nodes": nodes, "links": ring},
    }
    if content in special:
        _write(path, special[content])
    elif content is not None:
        path.write_text(content)
    with pytest.raises(ValueError) as raised:
        network_file_scenario(path)
    text = str(raised.value)
    assert message in text and str(path) in text
    assert "\n" not in text
