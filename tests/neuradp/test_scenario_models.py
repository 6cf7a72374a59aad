"""Each scenario decides with its own shipped model (models/neuradp-<scenario>.pt) when one exists."""

from __future__ import annotations

from pathlib import Path

from app.domain.params import PRESETS
from app.domain.warehouse import Warehouse
from app.engine.config import build_config
from app.engine.provider import PolicyProvider
from app.policies.neuradp.model import ModelConfig, ValueNet, default_model_for, save_model, scenario_model_name
from app.policies.neuradp.policy import NeurADPPolicy
from app.settings import Settings


def _model(folder: Path, scenario: str, semantics: str = "project") -> Path:
    sc = PRESETS[scenario].replace(semantics=semantics)
    wh = Warehouse.from_scenario(sc)
    p, _ = save_model(
        ValueNet(ModelConfig.for_warehouse(wh)),
        folder / scenario_model_name(scenario, semantics),
        wh,
        {"name": scenario},
    )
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
    """The service's NeurADP for a warehouse naming no model is neuradp-<name>.pt, else neuradp-<preset>.pt, else the
    baseline."""
    _model(tmp_path, "delay-10")
    provider = PolicyProvider(Settings(model_path=str(tmp_path), api_key="k" * 16))
    fleet = [{"id": "h", "kind": "human", "node": 11}, {"id": "a", "kind": "agv", "node": 12, "battery": 80}]

    def cfg(**d: object) -> object:
        return build_config({"id": "w1", "fleet": fleet, "policy": {"name": "neuradp"}, **d})

    assert provider.model_for(cfg(name="delay-10", parameters={"preset": "delay-10"})) == "neuradp-delay-10.pt"
    assert provider.model_for(cfg(name="dock-3", parameters={"preset": "delay-10"})) == "neuradp-delay-10.pt"
    assert provider.model_for(cfg(name="dock-3", parameters={"preset": "delay-20"})) is None
    named = build_config(
        {
            "id": "w1",
            "fleet": fleet,
            "policy": {"name": "neuradp", "model": "x.pt"},
            "parameters": {"preset": "delay-10"},
        }
    )
    assert provider.model_for(named) == "x.pt"


def test_a_model_name_with_a_dot_keeps_it(tmp_path: Path) -> None:
    """Model paths like models/neuradp-speed-h1-a0.5 are written and read as neuradp-speed-h1-a0.5.pt, not
    neuradp-speed-h1-a0.pt."""
    from app.policies.neuradp.model import read_model
    from sim_client.training import TrainConfig, Trainer

    wh = Warehouse.from_scenario(PRESETS["speed-h1-a0.5"])
    p, j = save_model(ValueNet(ModelConfig.for_warehouse(wh)), tmp_path / "neuradp-speed-h1-a0.5", wh, {})
    assert (p.name, j.name) == ("neuradp-speed-h1-a0.5.pt", "neuradp-speed-h1-a0.5.json")
    assert read_model(tmp_path / "neuradp-speed-h1-a0.5")[1]["path"] == str(p)
    tr = Trainer(wh, TrainConfig(days=1), tmp_path / "neuradp-speed-h1-a0.5")
    assert (tr.out.name, tr.ckpt.name) == ("neuradp-speed-h1-a0.5.pt", "neuradp-speed-h1-a0.5.ckpt.pt")


def test_a_model_is_played_with_the_discount_it_was_trained_with(tmp_path: Path) -> None:
    """A model whose training config says gamma = 0.8 is played with 0.8 (an explicit gamma still wins); a model without
    one, with 0.9."""
    wh = Warehouse.from_scenario(PRESETS["baseline"])
    net = ValueNet(ModelConfig.for_warehouse(wh))
    p08, _ = save_model(net, tmp_path / "g08", wh, {"train_config": {"gamma": 0.8}})
    legacy, _ = save_model(net, tmp_path / "legacy", wh, {})
    assert NeurADPPolicy.from_model(p08, warehouse=wh).gamma == 0.8
    assert NeurADPPolicy.from_model(p08, warehouse=wh, gamma=0.9).gamma == 0.9
    assert NeurADPPolicy.from_model(legacy, warehouse=wh).gamma == 0.9
    shipped = NeurADPPolicy.from_model(warehouse=wh)
    assert shipped.gamma == shipped.meta["train_config"]["gamma"] == 0.9
