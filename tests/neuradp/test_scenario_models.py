"""Each scenario decides with its own shipped model (models/neuradp-<scenario>.pt) when one exists."""

from __future__ import annotations

from pathlib import Path

from app.domain.params import PRESETS
from app.domain.warehouse import Warehouse
from app.engine.config import build_config
from app.engine.service import PolicyProvider
from app.policies.neuradp.model import ModelConfig, ValueNet, default_model_for, save_model, scenario_model_name
from app.policies.neuradp.policy import NeurADPPolicy
from app.settings import Settings


def _model(folder: Path, scenario: str, semantics: str = "project") -> Path:
    sc = PRESETS[scenario].replace(semantics=semantics)
    wh = Warehouse.from_scenario(sc)
    p, _ = save_model(ValueNet(ModelConfig.for_warehouse(wh)), folder / scenario_model_name(scenario, semantics), wh,
                      {"name": scenario})
    return p


def test_scenario_model_names_carry_the_semantics() -> None:
    """A project-semantics model is neuradp-<scenario>.pt; another semantics adds its name before the suffix."""
    assert scenario_model_name("delay-10") == "neuradp-delay-10.pt"
    assert scenario_model_name("baseline", "authors") == "neuradp-baseline-authors.pt"


def test_default_model_is_the_scenarios_own_else_the_baseline(tmp_path: Path) -> None:
    """default_model_for returns the scenario's own file when it exists and the folder's baseline model otherwise."""
    own = _model(tmp_path, "delay-10")
    assert default_model_for("delay-10", folder=tmp_path) == own
    assert default_model_for("delay-20", folder=tmp_path) == tmp_path / "neuradp-baseline.pt"
    assert default_model_for("delay-10", "authors", folder=tmp_path) == tmp_path / "neuradp-baseline.pt"


def test_policy_without_a_model_loads_the_shipped_model_of_its_scenario() -> None:
    """NeurADPPolicy.from_model(scenario=X) with no path loads models/neuradp-X.pt when the repository ships it."""
    shipped = [n for n in PRESETS if default_model_for(n).name == scenario_model_name(n)]
    assert "baseline" in shipped
    for name in shipped:
        pol = NeurADPPolicy.from_model(scenario=PRESETS[name])
        assert Path(pol.meta["path"]).name == scenario_model_name(name)


def test_service_gives_a_warehouse_the_model_of_its_name_or_preset(tmp_path: Path) -> None:
    """The service's NeurADP for a warehouse naming no model is neuradp-<name>.pt, else neuradp-<preset>.pt, else the baseline."""
    _model(tmp_path, "delay-10")
    provider = PolicyProvider(Settings(model_path=str(tmp_path), api_key="k" * 16))
    fleet = [{"id": "h", "kind": "human", "node": 11}, {"id": "a", "kind": "agv", "node": 12, "battery": 80}]

    def cfg(**d: object) -> object:
        return build_config({"id": "w1", "fleet": fleet, "policy": {"name": "neuradp"}, **d})

    assert provider.model_for(cfg(name="delay-10", parameters={"preset": "delay-10"})) == "neuradp-delay-10.pt"
    assert provider.model_for(cfg(name="dock-3", parameters={"preset": "delay-10"})) == "neuradp-delay-10.pt"
    assert provider.model_for(cfg(name="dock-3", parameters={"preset": "delay-20"})) is None
    named = build_config({"id": "w1", "fleet": fleet, "policy": {"name": "neuradp", "model": "x.pt"},
                          "parameters": {"preset": "delay-10"}})
    assert provider.model_for(named) == "x.pt"
