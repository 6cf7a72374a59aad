"""One NeurADP model serves fleets of other sizes within FLEET_RANGE workers of each kind of its training fleet."""

from __future__ import annotations

import re
from pathlib import Path

import pytest

from app.domain.params import BASELINE
from app.domain.warehouse import Warehouse
from app.policies.base import EpochState
from app.policies.neuradp.model import (
    DEFAULT_MODEL,
    ModelConfig,
    ValueNet,
    fleet_fit,
    load_model,
    read_model,
    save_model,
)
from app.policies.neuradp.policy import NeurADPPolicy
from sim_client.arrivals import OrderGenerator
from sim_client.fleet import generate_fleet


def _baseline_with(humans: int, agvs: int) -> Warehouse:
    return Warehouse.from_scenario(BASELINE.replace(humans=humans, agvs=agvs))


def _busy_epoch(wh: Warehouse, epoch: int = 120) -> EpochState:
    """Epoch ``epoch`` of test day 0 (order seed 0): the day's generated fleet and that epoch's new orders."""
    orders = OrderGenerator(wh.scenario, 0).day(0)[epoch]
    return EpochState(wh, epoch, epoch * wh.scenario.epoch_minutes, tuple(generate_fleet(wh, 0, 0)), tuple(orders))


@pytest.mark.parametrize("humans,agvs", [(3, 5), (7, 5), (5, 3), (5, 7), (3, 7)])
def test_shipped_model_decides_an_epoch_for_a_fleet_within_the_range(humans: int, agvs: int) -> None:
    """The shipped 5+5 baseline model loads for a fleet within ±2 per kind and gives every worker an action."""
    wh = _baseline_with(humans, agvs)
    pol = NeurADPPolicy.from_model(DEFAULT_MODEL, warehouse=wh)
    state = _busy_epoch(wh)
    assert len(state.workers) == humans + agvs and len(state.orders) >= 5
    d = pol.decide(state)
    assert set(d.actions) == {w.id for w in state.workers}
    taken = [o.id for a in d.actions.values() for o in a.orders]
    assert taken and len(taken) == len(set(taken)) and set(taken) <= {o.id for o in state.orders}


@pytest.mark.parametrize("humans,agvs", [(2, 5), (8, 5), (5, 2), (5, 8)])
def test_shipped_model_is_refused_beyond_the_range(humans: int, agvs: int) -> None:
    """A fleet one worker past the range is refused, naming the model's fleet, the warehouse's and the range."""
    wh = _baseline_with(humans, agvs)
    msg = (
        f"fleet beyond the model's range (model trained on 5 humans + 5 AGVs, warehouse {humans} humans + {agvs} "
        "AGVs; range: ±2 workers of each kind, humans 3-7, AGVs 3-7: benchmarks/fleet_range.py)"
    )
    with pytest.raises(ValueError, match=re.escape(msg)):
        load_model(DEFAULT_MODEL, wh)
    with pytest.raises(ValueError, match="trained for another setting: fleet beyond the model's range"):
        NeurADPPolicy.from_model(DEFAULT_MODEL, warehouse=wh)
    pol = NeurADPPolicy.from_model(DEFAULT_MODEL)  # no warehouse: the check runs at the first epoch
    with pytest.raises(ValueError, match="fleet beyond the model's range"):
        pol.decide(_busy_epoch(wh))
    net, _ = load_model(DEFAULT_MODEL, wh, allow_mismatch=True)  # an explicit override still loads it
    assert isinstance(net, ValueNet)


def test_other_scenario_differences_are_still_refused_within_the_fleet_range() -> None:
    """A fleet within the range does not excuse another scenario difference (here max_delay)."""
    wh = Warehouse.from_scenario(BASELINE.replace(humans=4, agvs=6, max_delay=10.0))
    with pytest.raises(ValueError, match=r"scenario differs in max_delay \(model 15.0, warehouse 10.0\)") as e:
        load_model(DEFAULT_MODEL, wh)
    assert "fleet" not in str(e.value)


def test_fleet_fit_gives_the_documented_dict() -> None:
    """fleet_fit of the shipped model gives the trained and warehouse fleets, the ±2 range per kind and within_range."""
    _, meta = read_model(DEFAULT_MODEL)
    assert fleet_fit(meta, 3, 8) == {
        "trained": {"human": 5, "agv": 5},
        "warehouse": {"human": 3, "agv": 8},
        "range": {"human": [3, 7], "agv": [3, 7]},
        "within_range": False,
    }
    assert fleet_fit(meta, 7, 3)["within_range"] is True
    assert fleet_fit(meta, 5, 5)["within_range"] is True
    assert fleet_fit(meta, 2, 5)["within_range"] is False
    assert fleet_fit({}, 5, 5)["trained"] == {"human": 5, "agv": 5}  # no fleet recorded: the default scenario's


def test_a_kind_the_model_never_saw_is_out_of_range_and_a_kind_it_saw_never_drops_to_zero(tmp_path: Path) -> None:
    """A model trained on 1 human + 0 AGVs (a small one-hour floor) serves 1-3 humans and no AGV."""
    sc = BASELINE.replace(name="small", humans=1, agvs=0, horizon_minutes=60.0)
    trained = Warehouse.from_scenario(sc)
    p, _ = save_model(ValueNet(ModelConfig.for_warehouse(trained)), tmp_path / "small", trained, {"name": "small"})
    _, meta = read_model(p)
    fit = fleet_fit(meta, 0, 1)
    assert fit["range"] == {"human": [1, 3], "agv": [0, 0]} and fit["within_range"] is False
    load_model(p, Warehouse.from_scenario(sc.replace(humans=3)))
    refusal = "warehouse 3 humans + 1 AGVs; range: ±2 workers of each kind, humans 1-3, AGVs 0-0"
    with pytest.raises(ValueError, match=re.escape(refusal)):
        load_model(p, Warehouse.from_scenario(sc.replace(humans=3, agvs=1)))
    with pytest.raises(ValueError, match=r"warehouse 4 humans \+ 0 AGVs"):
        load_model(p, Warehouse.from_scenario(sc.replace(humans=4)))
