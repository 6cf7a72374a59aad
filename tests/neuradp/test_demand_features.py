"""The pds-v3 features (the expected demand ahead, from a demand map the model carries) and models that read them.

``pds-v3`` appends :func:`demand_context` to the pds-v2 floats; the map is estimated from the
training days' orders (:func:`demand_map`), travels in the model file and is what the service
reads; a pds-v3 network without a map is refused.
"""

from __future__ import annotations

import math

import numpy as np
import pytest
import torch

from app.domain.feasibility import remaining_route_minutes
from app.domain.model import Order, Worker, WorkerKind
from app.domain.params import BASELINE
from app.domain.warehouse import Warehouse
from app.policies.base import EpochState
from app.policies.neuradp.features import (
    N_DEMAND,
    build_candidates,
    demand_context,
    demand_map,
    n_float,
)
from app.policies.neuradp.model import ModelConfig, ValueNet, load_model, save_model
from app.policies.neuradp.policy import NeurADPPolicy
from sim_client.arrivals import OrderGenerator
from sim_client.fleet import generate_fleet
from sim_client.simulator import simulate_day
from sim_client.training import TrainConfig, Trainer
from sim_client.training.days import TrainingDays


def test_demand_map_is_the_mean_count_per_epoch_and_node(baseline: Warehouse) -> None:
    """The map holds, per epoch of the day and node, the orders arriving there averaged over the days given."""
    wh = baseline
    epochs = wh.scenario.epochs
    day_a = [[] for _ in range(epochs)]
    day_b = [[] for _ in range(epochs)]
    day_a[3] = [Order("1", 12, 15.0, 30.0), Order("2", 12, 15.0, 30.0)]
    day_b[3] = [Order("3", 12, 15.0, 30.0)]
    day_b[7] = [Order("4", 55, 35.0, 50.0)]
    m = demand_map([day_a, day_b], wh)
    assert m.shape == (epochs, wh.layout.n) and m.dtype == np.float32
    assert m[3, 12] == pytest.approx(1.5) and m[7, 55] == pytest.approx(0.5)
    assert float(m.sum()) == pytest.approx(2.0)


def test_demand_context_hand_computed() -> None:
    """Each demand value is the map's next epoch around the row's node, the map at its free epoch around its free node,
    and the floor's next-epoch total; AGVs count only the share they may take."""
    wh = Warehouse.from_scenario(BASELINE.replace(human_only_share=0.25))
    dt = wh.scenario.epoch_minutes
    st = EpochState(wh, 0, 0.0, (), ())
    dem = np.zeros((wh.scenario.epochs, wh.layout.n), dtype=np.float32)
    dem[1, 1] = 2.0  # next epoch, next to the drop-off
    dem[1, 55] = 1.0
    dem[3, 2] = 4.0  # two epochs later, near the drop-off
    pos = np.array([0, 23, 99], dtype=np.int64)
    free = np.array([0, 23, 0], dtype=np.int64)  # the third row is busy: free at the drop-off
    rest = np.array([0.0, 0.0, 7.0])  # 7 minutes of route left: free from epoch 1 + ceil(7 / 5) = 3
    is_agv = np.array([False, True, False])
    got = demand_context(st, dem, pos, free, rest, is_agv)
    assert got.shape == (3, N_DEMAND)

    def kern(kind: WorkerKind, a: int, b: int) -> float:
        return max(0.0, 1.0 - float(wh.minutes[kind][a, b]) / dt)

    H, A = WorkerKind.HUMAN, WorkerKind.AGV
    near0 = (2.0 * kern(H, 0, 1) + kern(H, 0, 55)) / 5.0
    want = [
        [near0, near0, 3.0 / 20.0],
        [
            0.75 * (2.0 * kern(A, 23, 1) + kern(A, 23, 55)) / 5.0,
            0.75 * (2.0 * kern(A, 23, 1) + kern(A, 23, 55)) / 5.0,
            0.75 * 3.0 / 20.0,
        ],
        [(2.0 * kern(H, 99, 1) + kern(H, 99, 55)) / 5.0, 4.0 * kern(H, 0, 2) / 5.0, 3.0 / 20.0],
    ]
    np.testing.assert_allclose(got, want, atol=1e-6)
    assert got[2, 1] > 0 and got[0, 0] > 0
    late = EpochState(wh, wh.scenario.epochs - 1, (wh.scenario.epochs - 1) * dt, (), ())
    assert not demand_context(late, dem + 1.0, pos, free, rest, is_agv).any()  # past the day's end nothing is expected


def test_pds_v3_rows_extend_pds_v2_rows(baseline: Warehouse, epochs_of_a_day) -> None:
    """On simulated epochs pds-v3 rows are the pds-v2 rows plus the demand context of each row's post-decision worker
    (where and when its route ends)."""
    wh = baseline
    gen = OrderGenerator(wh.scenario, 0)
    short = Warehouse.from_scenario(wh.scenario.replace(horizon_minutes=120.0))
    dem = demand_map([gen.day(500_000 + k) for k in range(3)], short)  # the first 24 epochs
    seen = epochs_of_a_day(wh, 3, 120.0, lambda e: e % 15 == 5)
    assert seen
    busy_rows = 0
    for st in seen:
        v2 = build_candidates(st, wh.scenario.beta, features="pds-v2", keep_post=True)
        v3 = build_candidates(st, wh.scenario.beta, features="pds-v3", demand=dem)
        k = n_float(st.warehouse, "pds-v2")
        assert v3.floats.shape == (len(v2), n_float(st.warehouse, "pds-v3")) == (len(v2), k + N_DEMAND)
        assert np.array_equal(v3.floats[:, :k], v2.floats) and np.array_equal(v3.nodes, v2.nodes)
        assert v2.post is not None
        rest = np.array([remaining_route_minutes(st.warehouse, p) for p in v2.post])
        free = np.array(
            [
                p.next_node
                if p.to_next > 0
                else p.node
                if not (p.pending or p.onboard)
                else st.warehouse.dropoff_for(
                    p.pending[-1].node if p.pending else (p.next_node if p.to_next > 0 else p.node)
                )
                for p in v2.post
            ]
        )
        is_agv = np.array([p.kind is WorkerKind.AGV for p in v2.post])
        want = demand_context(st, dem, v2.nodes[:, 0].astype(np.int64), free, rest, is_agv)
        np.testing.assert_allclose(v3.floats[:, k:], want, atol=1e-5)
        busy_rows += int((rest > 0).sum())
    assert busy_rows > 0


def test_pds_v3_needs_a_demand_map(baseline: Warehouse) -> None:
    """Building pds-v3 features without a demand map, or with one of another shape, is refused with a message naming the
    shape."""
    st = EpochState(baseline, 0, 0.0, (Worker("h", WorkerKind.HUMAN, 2, 0),), (Order("o", 12, 0.0, 15.0),))
    with pytest.raises(ValueError, match=r"pds-v3 need a demand map of shape \(288, 100\), got none"):
        build_candidates(st, baseline.scenario.beta, features="pds-v3")
    with pytest.raises(ValueError, match=r"got shape \(10, 100\)"):
        build_candidates(st, baseline.scenario.beta, features="pds-v3", demand=np.zeros((10, 100), dtype=np.float32))
    with pytest.raises(ValueError, match="carries no demand map"):
        ValueNet(ModelConfig.for_warehouse(baseline, features="pds-v2")).set_demand_map(np.zeros((288, 100)))


def test_pds_v3_model_carries_its_map_through_the_file_and_plays_a_day(tiny: Warehouse, tmp_path) -> None:
    """A pds-v3 network saves its demand map in the model file, loads it back, and the policy read from the file plays a
    (one-hour) day."""
    wh = tiny
    torch.manual_seed(0)
    net = ValueNet(ModelConfig.for_warehouse(wh, features="pds-v3"))
    torch.nn.init.normal_(net.mlp[-1].weight, std=0.5)
    gen = OrderGenerator(wh.scenario, 0)
    dem = demand_map([gen.day(500_000)], wh)
    net.set_demand_map(dem)
    p, j = save_model(net, tmp_path / "m3", wh, {"name": "m3"})
    assert '"feature_version": "pds-v3"' in j.read_text()
    net2, _ = load_model(p, wh)
    assert net2.cfg.demand_epochs == wh.scenario.epochs
    np.testing.assert_array_equal(net2.demand_map(), dem)
    pol = NeurADPPolicy.from_model(p, warehouse=wh)
    res = simulate_day(wh, pol, gen.day(4), generate_fleet(wh, 0, 4), day=4)
    assert res.seen > 0 and res.filled > 0


def test_trainer_estimates_the_map_from_its_training_days_only(tiny: Warehouse, tmp_path) -> None:
    """A pds-v3 training run's map (online and target network alike) is the mean of its training days' orders, not of
    the held-out days."""
    cfg = TrainConfig(days=3, eval_days=2, features="pds-v3")
    tr = Trainer(tiny, cfg, tmp_path / "t")
    days = TrainingDays(tiny, seed=0, eval_days=2)
    want = demand_map([days.get(i)[1] for i in days.train_ids(3)], tiny)
    np.testing.assert_array_equal(tr.net.demand_map(), want)
    np.testing.assert_array_equal(tr.target.demand_map(), want)
    held_out = demand_map([days.get(i)[1] for i in days.eval_ids()], tiny)
    assert not np.array_equal(want, held_out)
    assert math.isclose(
        float(want.sum()) * 3, sum(len(e) for i in days.train_ids(3) for e in days.get(i)[1]), rel_tol=1e-5
    )
    tr.train_day(0)  # the learning policy builds pds-v3 candidates from the map
    assert tr.buffer.items and tr.buffer.items[0].cands is not None
    assert tr.buffer.items[0].cands.floats.shape[1] == n_float(tiny, "pds-v3")
