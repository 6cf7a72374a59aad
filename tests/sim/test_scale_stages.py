"""benchmarks/scale_stages.py's stage timers: they change no decision, leave no function wrapped, and account for
a decision's time stage by stage."""

from __future__ import annotations

import time
from pathlib import Path
from types import ModuleType

import pytest
import torch

from app.domain.params import scenario
from app.domain.warehouse import Warehouse
from app.policies.base import EpochState, Policy
from app.policies.myopic import MyopicILP
from app.policies.neuradp.model import ModelConfig, ValueNet
from app.policies.neuradp.policy import NeurADPPolicy
from sim_client.arrivals import OrderGenerator
from sim_client.fleet import generate_fleet

BENCHMARKS = Path(__file__).resolve().parents[2] / "benchmarks"


@pytest.fixture
def stages(monkeypatch: pytest.MonkeyPatch) -> ModuleType:
    monkeypatch.syspath_prepend(str(BENCHMARKS))
    import scale_stages

    return scale_stages


def _busy_epoch(name: str, epoch: int = 168) -> EpochState:
    sc = scenario(name)
    wh = Warehouse.from_scenario(sc)
    orders = OrderGenerator(sc, 0).day(0)[epoch]
    return EpochState(wh, epoch, epoch * sc.epoch_minutes, tuple(generate_fleet(wh, 0, 0)), tuple(orders))


def _policies(wh: Warehouse) -> list[Policy]:
    torch.manual_seed(0)
    net = ValueNet(ModelConfig.for_warehouse(wh))
    head = net.mlp[-1]
    assert isinstance(head, torch.nn.Linear)
    torch.nn.init.normal_(head.weight, std=0.05)
    return [MyopicILP(), NeurADPPolicy(net)]


def _fresh(st: EpochState) -> EpochState:
    return EpochState(st.warehouse, st.epoch, st.now, st.workers, st.orders)


@pytest.mark.parametrize("name", ["baseline", "scale-50x100"])
def test_stage_timers_change_no_decision_and_are_removed_after(stages: ModuleType, name: str) -> None:
    """Both policies answer a busy epoch the same with the timers installed as without, and every wrapped function
    is the original again afterwards."""
    st = _busy_epoch(name)
    pols = _policies(st.warehouse)
    plain = [p.decide(_fresh(st)) for p in pols]
    owners = [
        (stages.EpochState, "options_for"),
        (stages.base_mod, "allot_orders"),
        (stages.myopic_mod, "solve_assignment"),
        (stages.neuradp_mod, "build_candidates"),
        (stages.features_mod, "walk_routes"),
        (stages.cp_model.CpSolver, "solve"),
    ]
    before = [owner.__dict__[attr] for owner, attr in owners]
    clock = stages.StageClock()
    with stages.installed(clock):
        assert all(owner.__dict__[attr] is not fn for (owner, attr), fn in zip(owners, before, strict=True))
        timed = [p.decide(_fresh(st)) for p in pols]
    assert all(owner.__dict__[attr] is fn for (owner, attr), fn in zip(owners, before, strict=True))
    for a, b in zip(plain, timed, strict=True):
        assert a.actions == b.actions and a.objective == b.objective and a.info["status"] == b.info["status"]


def test_stages_partition_a_decision(stages: ModuleType) -> None:
    """A timed NeurADP decision has every stage non-negative, the stages summing to no more than the decision's own
    time, and its one search recorded with the model's size."""
    st = _busy_epoch("scale-50x100")
    pol = _policies(st.warehouse)[1]
    clock = stages.StageClock()
    with stages.installed(clock):
        clock.take()
        t = time.perf_counter()
        pol.decide(_fresh(st))
        elapsed_ms = (time.perf_counter() - t) * 1e3
        got = clock.take()
    assert all(got[k] >= 0.0 for k in stages.STAGES)
    assert all(got[k] > 0.0 for k in ("enumeration", "features", "movement", "forward", "ilp_build", "search"))
    assert sum(got[k] for k in stages.STAGES) <= elapsed_ms
    (search,) = got["searches"]
    assert search["columns"] > len(st.workers) and search["rows"] >= len(st.workers) // 2
    assert search["status"] in ("OPTIMAL", "FEASIBLE") and search["deterministic_time"] > 0.0
