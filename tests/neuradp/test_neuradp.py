"""NeurADP: determinism, checkpoints, learning, the value's effect on the ILP, model checks."""

from __future__ import annotations

import dataclasses
from pathlib import Path

import numpy as np
import pytest
import torch

from app.domain.model import Order, Worker, WorkerKind
from app.domain.warehouse import Warehouse
from app.policies.base import Decision, EpochState
from app.policies.myopic import MyopicILP
from app.policies.neuradp.features import build_candidates
from app.policies.neuradp.model import ModelConfig, ValueNet, load_model, save_model, value_of
from app.policies.neuradp.policy import NeurADPPolicy
from sim_client.arrivals import OrderGenerator
from sim_client.fleet import generate_fleet
from sim_client.simulator import simulate_day
from sim_client.training import TrainConfig, Trainer

TIMING = {"decide_ms_median", "decide_ms_p99", "wall_s"}


class Recorder:
    """Wraps a policy and records every action it takes."""

    def __init__(self, policy: NeurADPPolicy) -> None:
        self.policy = policy
        self.name = policy.name
        self.log: list[tuple[str, str, tuple[str, ...]]] = []

    def decide(self, state: EpochState) -> Decision:
        d = self.policy.decide(state)
        for wid, a in sorted(d.actions.items()):
            self.log.append((wid, a.kind.value, tuple(o.id for o in a.orders)))
        return d


def _day(wh: Warehouse, policy: object, day: int = 3) -> dict:
    gen = OrderGenerator(wh.scenario, 0)
    r = simulate_day(wh, policy, gen.day(day), generate_fleet(wh, 0, day), day=day)  # type: ignore[arg-type]
    return {k: v for k, v in r.to_dict().items() if k not in TIMING}


def test_same_seed_same_actions_and_day(tiny: Warehouse, random_net) -> None:
    """Two policies built from the same seed take identical actions and give an identical day result."""
    a, b = Recorder(NeurADPPolicy(random_net(tiny, 7))), Recorder(NeurADPPolicy(random_net(tiny, 7)))
    ra, rb = _day(tiny, a), _day(tiny, b)
    assert a.log == b.log and len(a.log) > 0
    assert ra == rb and ra["filled"] > 0


def test_checkpoint_round_trip_identical_scores(tiny: Warehouse, tmp_path: Path, random_net) -> None:
    """A saved and reloaded model scores every candidate of an epoch exactly as the original."""
    net = random_net(tiny, 3)
    save_model(net, tmp_path / "m", tiny, {"name": "m"})
    loaded, meta = load_model(tmp_path / "m.pt", tiny)
    assert (tmp_path / "m.json").exists() and meta["scenario"]["humans"] == 1
    gen = OrderGenerator(tiny.scenario, 0)
    fleet = generate_fleet(tiny, 0, 1)
    state = EpochState(tiny, 6, 30.0, tuple(fleet), tuple(gen.day(1)[6]))
    c = build_candidates(state, tiny.scenario.beta)
    assert len(c) > 2
    np.testing.assert_array_equal(value_of(net, c.nodes, c.floats), value_of(loaded, c.nodes, c.floats))


def test_small_training_run_lowers_loss(tiny: Warehouse, tmp_path: Path) -> None:
    """Regressing on replayed experiences of a tiny warehouse lowers the supervised loss."""
    cfg = TrainConfig(days=2, learn_start=10**9, buffer_size=200, tau=1e-3, batch_experiences=16, eval_days=1)
    tr = Trainer(tiny, cfg, tmp_path / "tiny")
    for d in range(2):
        tr.train_day(d)  # fills the replay buffer (no update: learn_start not reached)
    assert len(tr.buffer) >= 24
    everything = list(range(len(tr.buffer)))
    before = tr.loss_on(everything)
    for _ in range(150):
        tr.update()
    after = tr.loss_on(everything)
    assert after < 0.5 * before


def test_value_changes_ilp_choice_toward_charging(baseline: Warehouse) -> None:
    """A value that prizes AGV battery hands the order to the human so the low AGV can charge; Myopic-ILP does not."""
    wh = baseline
    human = Worker("h0", WorkerKind.HUMAN, 2, node=12)
    agv = Worker("a0", WorkerKind.AGV, 2, node=19, battery=40.0)
    order = Order("o1", node=18, arrival=100.0, deadline=115.0)
    state = EpochState(wh, 20, 100.0, (human, agv), (order,))

    myopic = MyopicILP().decide(state).actions
    assert myopic["a0"].kind.value == "assign" and myopic["h0"].kind.value == "hold"

    # V = value_scale * (battery feature): ELU is the identity on [0, 1], so the net is linear in it
    net = ValueNet(ModelConfig.for_warehouse(wh))
    with torch.no_grad():
        for p in net.parameters():
            p.zero_()
        battery_col = net.cfg.slots * net.cfg.emb_dim + 1
        net.mlp[0].weight[0, battery_col] = 1.0
        net.mlp[2].weight[0, 0] = 1.0
        net.mlp[4].weight[0, 0] = 1.0
    neur = NeurADPPolicy(net.eval()).decide(state).actions
    assert neur["h0"].kind.value == "assign" and [o.id for o in neur["h0"].orders] == ["o1"]
    assert neur["a0"].kind.value == "charge"


def test_mismatched_model_refused(tiny: Warehouse, tmp_path: Path, random_net) -> None:
    """A model trained for another scenario is refused with a clear ValueError unless explicitly allowed."""
    save_model(random_net(tiny), tmp_path / "m", tiny, {"name": "m"})
    other = Warehouse.from_scenario(dataclasses.replace(tiny.scenario, max_delay=10.0))
    with pytest.raises(ValueError, match="max_delay"):
        load_model(tmp_path / "m.pt", other)
    with pytest.raises(ValueError, match="trained for another setting"):
        NeurADPPolicy.from_model(tmp_path / "m.pt", warehouse=other)
    net, _ = load_model(tmp_path / "m.pt", other, allow_mismatch=True)
    assert isinstance(net, ValueNet)


def test_lazy_check_refuses_at_first_epoch(tiny: Warehouse, tmp_path: Path, random_net) -> None:
    """A policy loaded without a warehouse refuses a mismatched warehouse at its first decision."""
    save_model(random_net(tiny), tmp_path / "m", tiny, {"name": "m"})
    other = Warehouse.from_scenario(dataclasses.replace(tiny.scenario, battery_drain=1.0))
    pol = NeurADPPolicy.from_model(model_path=tmp_path / "m.pt")
    with pytest.raises(ValueError, match="battery_drain"):
        _day(other, pol)


def test_shipped_model_loads_for_baseline(baseline: Warehouse) -> None:
    """The default model of make_policy('neuradp') exists and fits the baseline scenario."""
    from app.policies.neuradp.model import DEFAULT_MODEL
    from app.policies.registry import make_policy

    assert DEFAULT_MODEL.exists(), f"the shipped model {DEFAULT_MODEL} is missing (it is committed with the code)"
    pol = make_policy("neuradp", warehouse=baseline)
    assert isinstance(pol, NeurADPPolicy) and pol.meta["feature_version"]


def test_shared_prefix_post_states_match_full_advance(baseline: Warehouse) -> None:
    """Post-decision states built from shared route prefixes equal advance on each full batch's enumerated route (the
    plan then lists its stops in pick order: same picks at the same minutes, app.domain.dynamics.pick_order)."""
    from app.domain.dynamics import advance, apply_action
    from app.domain.model import Action, ActionKind
    from sim_client.simulator import validate_decision

    wh = baseline
    gen = OrderGenerator(wh.scenario, 1)
    epochs = gen.day(11)
    workers = tuple(generate_fleet(wh, 1, 11))
    policy = MyopicILP()
    checked = 0
    for e in range(150, 190):  # busy afternoon epochs: workers with pending orders and many batches
        state = EpochState(wh, e, e * 5.0, workers, tuple(epochs[e]))
        c = build_candidates(state, wh.scenario.beta, keep_post=True)
        assert c.post is not None
        for r in range(len(c)):
            if c.kind[r] != 0:
                continue
            w, opts = state.workers[c.worker[r]], state.options[c.worker[r]]
            batch = opts.batch(int(c.batch[r]))
            ref = advance(wh, w.with_(pending=batch.route, charging=False), state.now, 5.0)
            assert c.post[r] == ref.worker
            plan = advance(wh, apply_action(wh, w, Action(ActionKind.ASSIGN, batch)), state.now, 5.0)
            assert sorted((o.id, t) for o, t in plan.picked) == sorted((o.id, t) for o, t in ref.picked)
            assert plan.delivered == ref.delivered
            checked += 1
        actions = validate_decision(wh, state, policy.decide(state))
        workers = tuple(advance(wh, apply_action(wh, w, actions[w.id]), state.now, 5.0).worker for w in workers)
    assert checked > 500


def test_max_batches_gives_valid_decisions(tiny: Warehouse, random_net) -> None:
    """With candidate batches capped per worker the policy still returns decisions the simulator accepts."""
    capped = NeurADPPolicy(random_net(tiny, 5), max_batches=2)
    r = _day(tiny, capped)
    assert r["filled"] > 0 and r["fallbacks"] == 0


def test_training_resumes_from_checkpoint(tiny: Warehouse, tmp_path: Path) -> None:
    """A training run resumed from its checkpoint continues with the same weights, replay buffer and day count."""
    cfg = TrainConfig(days=2, learn_start=8, eval_every=5, eval_days=1)
    first = Trainer(tiny, cfg, tmp_path / "run")
    first.train_day(0)
    first.state.days_done = 1
    first.save_checkpoint()
    again = Trainer(tiny, cfg, tmp_path / "run")
    assert again.load_checkpoint()
    assert again.state.days_done == 1 and len(again.buffer) == len(first.buffer)
    for a, b in zip(first.net.parameters(), again.net.parameters(), strict=True):
        assert torch.equal(a, b)
    state = again.train()
    assert state.days_done == 2 and (tmp_path / "run.pt").exists() and (tmp_path / "run.json").exists()
