"""Layouts: preset facts, next-hop tie rule, JSON round trip, and every rejection case."""

from __future__ import annotations

import hashlib
import json
import pickle

import numpy as np
import pytest

from app.domain.layout import Layout, LayoutError, Node, NodeKind, load_layout
from app.domain.model import WorkerKind
from app.domain.params import BASELINE, Scenario
from app.domain.warehouse import Warehouse

# sha256 of the authors' reference next-hop table (int64, C order) from
# data/authors-baseline/layout.json; embedded so the tests need no shared data checkout.
AUTHORS_NEXT_HOP_SHA256 = "d20babc103054287dd46b4ce07925f379827703ef05a37592747919d79cd3927"


@pytest.fixture(scope="module")
def grid() -> Layout:
    return load_layout("grid-10x10")


@pytest.fixture(scope="module")
def corridors() -> Layout:
    return load_layout("corridors-9x20")


def tiny(**overrides: object) -> dict:
    """A 4-node path graph 0(D) - 1(S) - 2(S) - 3(C) in the documented JSON format."""
    d: dict = {
        "name": "tiny",
        "nodes": [
            {"id": 0, "kind": "dropoff"},
            {"id": 1, "kind": "shelf"},
            {"id": 2, "kind": "shelf"},
            {"id": 3, "kind": "charger"},
        ],
        "edges": [[0, 1], [1, 2], [2, 3, 2.0]],
    }
    d.update(overrides)
    return d


# ---------------------------------------------------------------- grid-10x10
def test_grid_counts_and_special_nodes(grid: Layout) -> None:
    """grid-10x10 has 100 nodes, 80 shelf nodes in rows 1-8, drop-off 0 and chargers 9 and 90."""
    assert grid.n == 100
    assert len(grid.shelf_nodes) == 80
    assert set(grid.shelf_nodes) == {10 * r + c for r in range(1, 9) for c in range(10)}
    assert grid.dropoff == 0
    assert grid.nodes[0].kind is NodeKind.DROPOFF
    assert tuple(grid.chargers) == (9, 90)
    assert {nd.id for nd in grid.nodes if nd.kind is NodeKind.CHARGER} == {9, 90}
    assert all(nd.id == 10 * nd.row + nd.col for nd in grid.nodes)


def test_grid_shelf_nodes_only_connect_vertically(grid: Layout) -> None:
    """Shelf nodes keep only their vertical edges, so each column is an aisle between the cross-aisles."""
    for s in grid.shelf_nodes:
        assert sorted(v for v, _ in grid.neighbours(s)) == [s - 10, s + 10]
    assert len(grid.edges) == 2 * 9 + 10 * 9  # two cross-aisles of 9 edges + 10 columns of 9 edges


def test_grid_distances(grid: Layout) -> None:
    """Hop distances on the grid: corner to corner is 18, same-row shelves go round a cross-aisle."""
    d = grid.distance
    assert d[0, 99] == 18
    assert d[99, 0] == 18
    assert d[0, 0] == 0
    assert d[11, 12] == 3  # up to row 0, across one, back down
    assert d[81, 82] == 3  # down to row 9, across one, back up
    assert d[51, 52] == 9  # via the nearer cross-aisle (row 9): 4 + 1 + 4
    assert np.allclose(d, d.T)
    assert grid.to_charger[0] == 9
    assert grid.to_charger[9] == 0 and grid.to_charger[90] == 0
    assert grid.nearest_charger[19] == 9
    assert grid.nearest_charger[80] == 90


def test_grid_next_hop_tie_rule(grid: Layout) -> None:
    """next_hop follows the documented tie rule (left, up, right, down from the target's search)."""
    nh = grid.next_hop
    assert nh[0][91] == 10
    assert nh[1][90] == 0
    assert nh[91][0] == 81
    assert nh[16][87] == 6  # ties go toward row 0
    assert nh[50][41] == 40
    assert nh[33][64] == 23
    assert all(nh[a][a] == a for a in range(grid.n))


def test_grid_next_hop_equals_authors_table(grid: Layout) -> None:
    """The whole next-hop table is byte-identical to the authors' reference table (by hash)."""
    table = np.ascontiguousarray(grid.next_hop, dtype=np.int64)
    assert hashlib.sha256(table.tobytes()).hexdigest() == AUTHORS_NEXT_HOP_SHA256


def test_next_hop_walk_is_a_shortest_path(grid: Layout) -> None:
    """Following next_hop from any node reaches any target in exactly distance hops."""
    nh, d = grid.next_hop, grid.distance
    for a in range(0, 100, 7):
        for b in range(0, 100, 3):
            node, hops = a, 0
            while node != b:
                nxt = int(nh[node][b])
                assert d[nxt, b] == d[node, b] - 1
                node, hops = nxt, hops + 1
            assert hops == d[a, b]


# ---------------------------------------------------------------- corridors-9x20
def test_corridors_layout(corridors: Layout) -> None:
    """corridors-9x20 has 180 shelf nodes, drop-off bottom-left and chargers at bottom-right and top-left."""
    assert len(corridors.shelf_nodes) == 180
    top = max(nd.row for nd in corridors.nodes)
    right = max(nd.col for nd in corridors.nodes)
    assert right == 8 and top == 21
    drop = corridors.nodes[corridors.dropoff]
    assert drop.kind is NodeKind.DROPOFF and (drop.row, drop.col) == (0, 0)
    corners = {(corridors.nodes[c].row, corridors.nodes[c].col) for c in corridors.chargers}
    assert corners == {(0, right), (top, 0)}
    # each corridor holds 20 shelf nodes
    for c in range(9):
        assert sum(1 for nd in corridors.nodes if nd.kind is NodeKind.SHELF and nd.col == c) == 20
    assert np.isfinite(corridors.distance).all()


# ---------------------------------------------------------------- JSON
@pytest.mark.parametrize("preset", ["grid-10x10", "corridors-9x20"])
def test_json_round_trip(preset: str, tmp_path) -> None:
    """to_dict -> JSON file -> from_file rebuilds an equal layout with identical tables."""
    lay = load_layout(preset)
    path = tmp_path / "lay.json"
    path.write_text(json.dumps(lay.to_dict()))
    back = Layout.from_file(path)
    assert back == lay
    assert np.array_equal(back.distance, lay.distance)
    assert np.array_equal(back.next_hop, lay.next_hop)
    assert Layout.from_dict(json.loads(json.dumps(lay.to_dict()))) == lay


def test_load_layout_reads_a_json_path(tmp_path) -> None:
    """load_layout accepts a path to a JSON layout file as well as a preset name."""
    path = tmp_path / "tiny.json"
    path.write_text(json.dumps(tiny()))
    lay = load_layout(str(path))
    assert lay.n == 4 and lay.dropoff == 0 and lay.chargers == (3,)


def test_small_inline_graph() -> None:
    """A hand-made graph with a weighted edge gets the right distances, next hops and charger data."""
    lay = Layout.from_dict(tiny())
    assert lay.name == "tiny"
    assert lay.shelf_nodes == (1, 2)
    assert lay.distance[0, 3] == 4.0  # 1 + 1 + 2
    assert lay.distance[3, 1] == 3.0
    assert lay.next_hop[0][3] == 1 and lay.next_hop[3][0] == 2
    assert list(lay.to_charger) == [4.0, 3.0, 2.0, 0.0]
    assert list(lay.nearest_charger) == [3, 3, 3, 3]
    assert lay.edge_length(2, 3) == 2.0
    wh = Warehouse(lay, Scenario(layout="tiny", human_edge_minutes=1.0, agv_edge_minutes=0.5))
    assert wh.travel(WorkerKind.HUMAN, 0, 3) == 4.0
    assert wh.travel(WorkerKind.AGV, 0, 3) == 2.0
    assert wh.battery_to_charger(0) == 0.5 * 2.0


def test_authors_format_aliases() -> None:
    """The authors' field names (type letters, dropoff_node, charging_nodes) are understood."""
    data = {
        "nodes": [
            {"id": 0, "row": 0, "col": 0, "type": "D"},
            {"id": 1, "row": 0, "col": 1, "type": "P"},
            {"id": 2, "row": 1, "col": 0, "type": "S"},
            {"id": 3, "row": 1, "col": 1, "type": "C"},
        ],
        "edges": [[0, 1], [0, 2], [1, 3], [2, 3]],
        "dropoff_node": 0,
        "charging_nodes": [3],
    }
    lay = Layout.from_dict(data)
    assert lay.dropoff == 0 and lay.chargers == (3,)
    assert [nd.kind for nd in lay.nodes] == [NodeKind.DROPOFF, NodeKind.AISLE, NodeKind.SHELF, NodeKind.CHARGER]
    # tie 0 -> 3 via 1 (right) or 2 (down): the search from 3 expands left (2) before up (1)
    assert lay.next_hop[0][3] == 2
    assert lay.distance[0, 3] == 2


# ---------------------------------------------------------------- rejections
@pytest.mark.parametrize(
    ("data", "needle"),
    [
        (tiny(edges=[[0, 1], [2, 3]]), "disconnected"),
        (tiny(nodes=[{"id": 0, "kind": "shelf"}, {"id": 1, "kind": "shelf"}], edges=[[0, 1]]), "no drop-off"),
        (tiny(edges=[[0, 1], [1, 2], [2, 3], [3, 7]]), "unknown node 7"),
        (tiny(edges=[[0, 1], [1, 2], [2, 3, 0.0]]), "non-positive"),
        (tiny(edges=[[0, 1], [1, 2], [2, 3, -1.5]]), "non-positive"),
        (tiny(edges=[[0, 1], [1, 2], [2, 3], [3, 2]]), "listed twice"),
        (tiny(edges=[[0, 1], [1, 2], [2, 3], [2, 2]]), "self-loop"),
        (tiny(chargers=[9]), "unknown node 9"),
        (tiny(dropoff=12), "unknown node 12"),
        (tiny(dropoff=1), "not of kind 'dropoff'"),
        (tiny(nodes=[{"id": 0, "kind": "dropoff"}, {"id": 1, "kind": "warp"}]), "unknown kind"),
        (tiny(nodes=[{"id": 0, "kind": "dropoff"}, {"id": 2, "kind": "shelf"}], edges=[[0, 2]]), "node ids"),
        ({"nodes": []}, "missing field"),
    ],
)
def test_invalid_layouts_are_rejected(data: dict, needle: str) -> None:
    """Each invalid layout raises LayoutError whose message names the problem."""
    with pytest.raises(LayoutError, match=needle):
        Layout.from_dict(data)


def test_no_shelf_nodes_rejected() -> None:
    """A layout without any pick-up node is rejected."""
    with pytest.raises(LayoutError, match="no shelf"):
        Layout(
            name="x",
            nodes=(Node(0, NodeKind.DROPOFF), Node(1, NodeKind.CHARGER)),
            edges=((0, 1, 1.0),),
            dropoff=0,
            chargers=(1,),
        )


def test_agvs_without_charger_rejected() -> None:
    """A warehouse whose fleet has AGVs on a layout with no charger is rejected; without AGVs it is fine."""
    lay = Layout.from_dict(
        tiny(nodes=[{"id": i, "kind": k} for i, k in enumerate(["dropoff", "shelf", "shelf", "aisle"])])
    )
    assert lay.chargers == ()
    with pytest.raises(LayoutError, match="AGVs but the layout has no charger"):
        Warehouse(lay, Scenario(layout="custom"))
    Warehouse(lay, Scenario(layout="custom", agvs=0))


def test_bad_files_and_names(tmp_path) -> None:
    """Unknown preset names, unreadable and non-JSON files raise LayoutError naming the problem."""
    with pytest.raises(LayoutError, match="unknown layout"):
        load_layout("grid-3x3")
    with pytest.raises(LayoutError, match="cannot be read"):
        Layout.from_file(tmp_path / "missing.json")
    bad = tmp_path / "bad.json"
    bad.write_text("{not json")
    with pytest.raises(LayoutError, match="not valid JSON"):
        Layout.from_file(bad)


def test_a_pickled_warehouse_has_the_same_tables() -> None:
    """A warehouse through pickle has every table of the original, bit for bit, the per-kind ones views again."""
    wh = Warehouse.from_scenario(BASELINE.replace(layout="grid-20x20", agv_edge_minutes=0.75))
    back = pickle.loads(pickle.dumps(wh))
    assert back.scenario == wh.scenario
    for name, value in vars(wh).items():
        other = vars(back)[name]
        if isinstance(value, dict):
            assert value.keys() == other.keys()
            for k in value:
                assert np.asarray(value[k]).tobytes() == np.asarray(other[k]).tobytes(), (name, k)
        elif isinstance(value, np.ndarray):
            assert value.dtype == other.dtype and value.tobytes() == other.tobytes(), name
        elif name != "layout":
            assert value == other, name
    assert back.layout.distance.tobytes() == wh.layout.distance.tobytes()
    assert np.shares_memory(back.minutes[WorkerKind.AGV], back.minutes_by_kind)
