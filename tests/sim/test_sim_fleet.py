"""Starting fleets: the seeded generator and the JSON fleet file reader."""

from __future__ import annotations

import json

import pytest

from app.domain.layout import Layout
from app.domain.model import WorkerKind
from app.domain.params import BASELINE, PRESETS, Scenario
from app.domain.warehouse import Warehouse
from sim_client.fleet import FleetError, generate_fleet, load_fleets

WH = Warehouse.from_scenario(BASELINE)


def _file(tmp_path, data, name: str = "fleet.json"):
    p = tmp_path / name
    p.write_text(data if isinstance(data, str) else json.dumps(data))
    return p


def test_generated_fleet_is_deterministic() -> None:
    """The same (seed, day) gives the same fleet; another day gives another one."""
    assert generate_fleet(WH, 3, 0) == generate_fleet(WH, 3, 0)
    assert generate_fleet(WH, 3, 0) != generate_fleet(WH, 3, 1)
    assert generate_fleet(WH, 3, 0) != generate_fleet(WH, 4, 0)


@pytest.mark.parametrize("preset", ["baseline", "workers-0h-10a", "capacity-a3-h2", "speed-h0.5-a1", "corridors"])
def test_generated_fleet_matches_the_scenario(preset: str) -> None:
    """Humans then AGVs on shelf nodes, with the scenario's capacities, AGVs able to reach a charger."""
    wh = Warehouse.from_scenario(PRESETS[preset])
    sc = wh.scenario
    shelves = set(wh.layout.shelf_nodes)
    for day in range(10):
        fleet = generate_fleet(wh, 11, day)
        assert [w.id for w in fleet] == [f"h{i}" for i in range(sc.humans)] + [f"a{i}" for i in range(sc.agvs)]
        for w in fleet:
            assert w.node in shelves and w.idle and w.to_next == 0.0
            if w.kind is WorkerKind.AGV:
                assert w.capacity == sc.agv_capacity
                assert wh.battery_to_charger(w.node) <= w.battery <= 100.0
                assert float(w.battery).is_integer()
            else:
                assert w.capacity == sc.human_capacity and w.battery == 100.0


def test_load_fleets_reads_the_documented_format(tmp_path) -> None:
    """A fleet file with days of workers (type robot, start_node, capacity, battery) reads as AGV workers."""
    data = {"days": [{"workers": [{"id": 0, "type": "robot", "start_node": 26, "capacity": 2, "battery": 88.0}]}]}
    fleets = load_fleets(_file(tmp_path, data), WH)
    assert len(fleets) == 1 and len(fleets[0]) == 1
    w = fleets[0][0]
    assert (w.id, w.kind, w.node, w.capacity, w.battery) == ("0", WorkerKind.AGV, 26, 2, 88.0)


def test_load_fleets_single_day_and_defaults(tmp_path) -> None:
    """A single {"workers": [...]} object is one day; capacity defaults to the scenario's and humans get 100 %."""
    data = {
        "workers": [
            {"id": "h", "kind": "human", "node": 11, "battery": 12.0},
            {"id": "a", "kind": "AGV", "node": 12},
        ]
    }
    (fleet,) = load_fleets(_file(tmp_path, data), WH)
    h, a = fleet
    assert h.kind is WorkerKind.HUMAN and h.capacity == 2 and h.battery == 100.0
    assert a.kind is WorkerKind.AGV and a.battery == 100.0


@pytest.mark.parametrize(
    ("data", "needle"),
    [
        ("{nope", "not valid JSON"),
        ([1, 2], "expected an object with 'days' or 'workers'"),
        ({"fleet": []}, "expected an object with 'days' or 'workers'"),
        ({"days": []}, "no days"),
        ({"days": [{"workers": []}]}, "day entry 0 has no workers"),
        ({"workers": [{"id": 1, "kind": "drone", "node": 11}]}, "kind must be human or agv/robot"),
        ({"workers": [{"id": 1, "node": 11}]}, "kind must be"),
        ({"workers": [{"id": 1, "kind": "agv", "node": 100}]}, "unknown node 100"),
        ({"workers": [{"id": 1, "kind": "agv", "node": -1}]}, "unknown node -1"),
        ({"workers": [{"id": 1, "kind": "agv"}]}, "malformed worker"),
        ({"workers": [{"kind": "agv", "node": 11}]}, "malformed worker"),
        ({"workers": [{"id": 1, "kind": "agv", "node": 11, "battery": 101}]}, "battery 101.0 outside 0..100"),
        ({"workers": [{"id": 1, "kind": "agv", "node": 11, "battery": -1}]}, "outside 0..100"),
        ({"workers": [{"id": 1, "kind": "agv", "node": 11, "battery": "full"}]}, "malformed worker"),
        ({"workers": [{"id": 1, "kind": "agv", "node": 11, "capacity": 0}]}, "capacity 0"),
        (
            {"workers": [{"id": 1, "kind": "agv", "node": 11}, {"id": 1, "kind": "human", "node": 12}]},
            "repeats a worker id",
        ),
    ],
)
def test_load_fleets_rejects_bad_files(tmp_path, data, needle: str) -> None:
    """Each bad fleet file raises FleetError with a message naming the problem."""
    with pytest.raises(FleetError, match=needle):
        load_fleets(_file(tmp_path, data), WH)


def test_missing_fleet_file(tmp_path) -> None:
    """A missing fleet file raises FleetError."""
    with pytest.raises(FleetError, match="cannot be read"):
        load_fleets(tmp_path / "none.json", WH)


@pytest.mark.parametrize("data", [{"days": [1]}, {"days": "ab"}, {"workers": [1]}, {"days": [{"workers": ["x"]}]}])
def test_load_fleets_rejects_non_object_entries(tmp_path, data) -> None:
    """Day entries and worker entries that are not JSON objects raise FleetError, not AttributeError."""
    with pytest.raises(FleetError):
        load_fleets(_file(tmp_path, data), WH)


def test_load_fleets_rejects_unsupported_capacity(tmp_path) -> None:
    """A worker capacity above the supported maximum (5) is rejected like a Scenario's would be."""
    data = {"workers": [{"id": 1, "kind": "agv", "node": 11, "capacity": 12}]}
    with pytest.raises(FleetError, match="capacity"):
        load_fleets(_file(tmp_path, data), WH)


def test_load_fleets_rejects_an_agv_that_cannot_reach_a_charger(tmp_path) -> None:
    """An AGV starting with less charge than it needs to reach its nearest charger is a fleet that cannot work."""
    data = {"workers": [{"id": 1, "kind": "agv", "node": 55, "battery": 0.5}]}  # needs 2.25 % to reach a charger
    with pytest.raises(FleetError, match="battery"):
        load_fleets(_file(tmp_path, data), WH)


def test_load_fleets_rejects_agvs_without_a_charger(tmp_path) -> None:
    """A fleet file with AGVs is rejected when the layout has no charger, as the Warehouse rejects such a scenario."""
    lay = Layout.from_dict(
        {
            "nodes": [{"id": 0, "kind": "dropoff"}, {"id": 1, "kind": "shelf"}, {"id": 2, "kind": "shelf"}],
            "edges": [[0, 1], [1, 2]],
        }
    )
    wh = Warehouse(lay, Scenario(layout="custom", agvs=0))
    data = {"workers": [{"id": 1, "kind": "agv", "node": 1}]}
    with pytest.raises((FleetError, ValueError)):
        load_fleets(_file(tmp_path, data), wh)
