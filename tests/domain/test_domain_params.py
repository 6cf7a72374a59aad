"""Scenario parameters: the paper's baseline defaults, presets, validation and file loading."""

from __future__ import annotations

import json
import math

import pytest

from app.domain.params import BASELINE, PRESETS, Scenario, ScenarioError, scenario
from app.domain.warehouse import Warehouse


def test_defaults_are_the_papers_baseline() -> None:
    """Scenario() holds the paper's baseline: 5H+5A, capacity 2, 0.5 min edges, 5 min epochs, 1 day, 15 min delay."""
    sc = Scenario()
    assert sc == BASELINE == PRESETS["baseline"] == scenario("baseline")
    assert (sc.humans, sc.agvs) == (5, 5)
    assert (sc.human_capacity, sc.agv_capacity) == (2, 2)
    assert (sc.human_edge_minutes, sc.agv_edge_minutes) == (0.5, 0.5)
    assert sc.epoch_minutes == 5.0 and sc.horizon_minutes == 1440.0 and sc.epochs == 288
    assert sc.max_delay == 15.0
    assert sc.battery_drain == 0.5 and sc.charge_rate == 5.0
    assert sc.human_only_share == 0.0
    assert sc.arrival_multiplier == 5.0 and sc.arrival_profile == "sampled"
    assert sc.layout == "grid-10x10"
    assert sc.workers == 10
    assert sc.beta == 30.0  # max delay x capacity


@pytest.mark.parametrize("name", sorted(PRESETS))
def test_every_preset_validates_and_builds_a_warehouse(name: str) -> None:
    """Every preset re-validates from its own dict and yields a usable warehouse."""
    sc = PRESETS[name]
    assert sc.name == name
    assert Scenario.from_dict(sc.to_dict()) == sc
    wh = Warehouse.from_scenario(sc)
    assert wh.layout.n > 0


def test_sensitivity_rows_are_present() -> None:
    """Each row of the paper's sensitivity tables has a preset with the right changed value."""
    p = PRESETS
    assert (p["workers-10h-0a"].humans, p["workers-10h-0a"].agvs) == (10, 0)
    assert (p["workers-0h-10a"].humans, p["workers-0h-10a"].agvs) == (0, 10)
    assert (p["speed-h0.5-a1"].human_edge_minutes, p["speed-h0.5-a1"].agv_edge_minutes) == (0.5, 1.0)
    assert (p["speed-h1-a0.5"].human_edge_minutes, p["speed-h1-a0.5"].agv_edge_minutes) == (1.0, 0.5)
    assert [p[f"delay-{d}"].max_delay for d in (10, 15, 20)] == [10.0, 15.0, 20.0]
    assert (p["capacity-a2-h3"].agv_capacity, p["capacity-a2-h3"].human_capacity) == (2, 3)
    assert (p["capacity-a3-h2"].agv_capacity, p["capacity-a3-h2"].human_capacity) == (3, 2)
    assert [p[f"human-only-{s}"].human_only_share for s in (0, 20, 40)] == [0.0, 0.2, 0.4]
    assert p["corridors"].layout == "corridors-9x20"
    assert p["capacity-a3-h2"].beta == 45.0


@pytest.mark.parametrize(
    ("changes", "field"),
    [
        ({"humans": -1}, "humans"),
        ({"humans": 2.5}, "humans"),
        ({"agvs": True}, "agvs"),
        ({"humans": 0, "agvs": 0}, "humans/agvs"),
        ({"human_capacity": 0}, "human_capacity"),
        ({"agv_capacity": 0}, "agv_capacity"),
        ({"agv_capacity": 6}, "capacity"),
        ({"human_edge_minutes": 0}, "human_edge_minutes"),
        ({"agv_edge_minutes": -0.5}, "agv_edge_minutes"),
        ({"agv_edge_minutes": math.nan}, "agv_edge_minutes"),
        ({"epoch_minutes": 0}, "epoch_minutes"),
        ({"horizon_minutes": math.inf}, "horizon_minutes"),
        ({"horizon_minutes": 3.0}, "horizon_minutes"),
        ({"horizon_minutes": 102.0}, "horizon_minutes"),
        ({"max_delay": 0}, "max_delay"),
        ({"max_delay": "15"}, "max_delay"),
        ({"battery_drain": -0.1}, "battery_drain"),
        ({"charge_rate": 0}, "charge_rate"),
        ({"human_only_share": 1.5}, "human_only_share"),
        ({"human_only_share": -0.1}, "human_only_share"),
        ({"human_only_share": math.nan}, "human_only_share"),
        ({"arrival_multiplier": 0}, "arrival_multiplier"),
        ({"arrival_profile": "smooth"}, "arrival_profile"),
        ({"reward_beta": 0.0}, "reward_beta"),
        ({"layout": ""}, "layout"),
    ],
)
def test_bad_values_raise_naming_the_field(changes: dict, field: str) -> None:
    """A bad value raises ScenarioError whose message names the offending field."""
    with pytest.raises(ScenarioError, match=field):
        BASELINE.replace(**changes)


@pytest.mark.parametrize(
    ("changes", "field"),
    [
        ({"human_only_share": "0.2"}, "human_only_share"),
        ({"reward_beta": "high"}, "reward_beta"),
        ({"battery_drain": True}, "battery_drain"),
    ],
)
def test_wrongly_typed_values_raise_scenario_error(changes: dict, field: str) -> None:
    """A value of the wrong type (e.g. a string from a TOML file) raises ScenarioError naming the field."""
    with pytest.raises(ScenarioError, match=field):
        BASELINE.replace(**changes)


def test_toml_file_with_preset_base(tmp_path) -> None:
    """A TOML file loads on top of the preset it names, with its own keys overriding."""
    p = tmp_path / "busy.toml"
    p.write_text('preset = "human-only-20"\nhumans = 3\nmax_delay = 20.0\nhorizon_minutes = 120\n')
    sc = scenario(str(p))
    assert sc.name == "busy"  # the file stem, since the file gives no name
    assert sc.human_only_share == 0.2
    assert (sc.humans, sc.agvs, sc.max_delay, sc.epochs) == (3, 5, 20.0, 24)


def test_json_file_with_preset_base(tmp_path) -> None:
    """A JSON file loads on top of its preset; integral floats are accepted for counts."""
    p = tmp_path / "s.json"
    p.write_text(json.dumps({"preset": "workers-0h-10a", "name": "robots", "agv_capacity": 3.0}))
    sc = Scenario.from_file(p)
    assert sc.name == "robots"
    assert (sc.humans, sc.agvs, sc.agv_capacity) == (0, 10, 3)
    assert isinstance(sc.agv_capacity, int)


def test_file_without_preset_uses_baseline(tmp_path) -> None:
    """Without a preset key the file overrides the baseline."""
    p = tmp_path / "plain.toml"
    p.write_text("agvs = 0\n")
    sc = Scenario.from_file(p)
    assert sc.agvs == 0 and sc.humans == 5 and sc.max_delay == 15.0


@pytest.mark.parametrize(
    ("suffix", "text", "needle"),
    [
        (".toml", "humans = -2\n", "humans"),
        (".toml", "speed = 3\n", "unknown field"),
        (".toml", 'preset = "nope"\n', "unknown scenario"),
        (".toml", "humans = \n", "cannot be parsed"),
        (".json", "[1, 2]", "table/object"),
        (".json", "{", "cannot be parsed"),
    ],
)
def test_bad_files_raise_scenario_error(tmp_path, suffix: str, text: str, needle: str) -> None:
    """Bad scenario files raise ScenarioError with a clear message."""
    p = tmp_path / f"bad{suffix}"
    p.write_text(text)
    with pytest.raises(ScenarioError, match=needle):
        Scenario.from_file(p)


def test_unknown_names_and_missing_files() -> None:
    """An unknown preset name or a missing file raises ScenarioError."""
    with pytest.raises(ScenarioError, match="unknown scenario"):
        scenario("baseline-2")
    with pytest.raises(ScenarioError, match="cannot be read"):
        scenario("/nonexistent/x.toml")
