"""The pds-v2 features (local supply and demand around the post-decision position) and models that read them.

``pds-v2`` appends :func:`local_context` to the pds-v1 floats; models saved before the choice
existed read pds-v1 and keep working; a model's feature version travels with its checkpoint.
"""

from __future__ import annotations

import numpy as np
import pytest
import torch

from app.domain.model import Order, Worker, WorkerKind
from app.domain.warehouse import Warehouse
from app.policies.base import EpochState
from app.policies.neuradp.features import N_LOCAL, build_candidates, local_context, n_float
from app.policies.neuradp.model import ModelConfig, ValueNet, check_model, load_model, read_model, save_model
from app.policies.neuradp.policy import NeurADPPolicy
from sim_client.training.config import TrainConfig, TrainConfigError


def _state(wh: Warehouse) -> EpochState:
    """A hand-made epoch: a human at node 0, an AGV at node 22 (half-way to 23 on an edge), a loaded human at 99; three
    orders."""
    h = Worker("h", WorkerKind.HUMAN, 2, 0)
    a = Worker("a", WorkerKind.AGV, 2, 22, 80.0, 23, 0.2)
    busy = Worker("h2", WorkerKind.HUMAN, 2, 99, pending=(Order("p", 98, 0.0, 30.0),))
    orders = (Order("o1", 1, 0.0, 15.0), Order("o2", 12, 0.0, 15.0, human_only=True), Order("o3", 55, 0.0, 15.0))
    return EpochState(wh, 0, 0.0, (h, a, busy), orders)


def test_local_context_hand_computed(baseline: Warehouse) -> None:
    """Each local value is the kernel max(0, 1 - minutes/epoch) summed over the orders the row's kind may take, their
    count, and the other workers' spare capacity at their next node."""
    wh = baseline
    st = _state(wh)
    dt = wh.scenario.epoch_minutes
    pos = np.array([0, 0, 23], dtype=np.int64)
    is_agv = np.array([False, False, True])
    worker = np.array([0, 0, 1], dtype=np.int64)
    got = local_context(st, pos, is_agv, worker)
    assert got.shape == (3, N_LOCAL)

    def kern(kind: WorkerKind, a: int, b: int) -> float:
        return max(0.0, 1.0 - float(wh.minutes[kind][a, b]) / dt)

    H, A = WorkerKind.HUMAN, WorkerKind.AGV
    # row 0: the human at node 0 sees all three orders; the AGV stands at 23 (its next node) with full spare capacity,
    # the loaded human at 99 has half of its capacity spare
    want0 = [
        (kern(H, 0, 1) + kern(H, 0, 12) + kern(H, 0, 55)) / 5.0,
        3 / 20.0,
        (kern(H, 0, 23) * 1.0 + kern(H, 0, 99) * 0.5) / 5.0,
    ]
    # row 2: the AGV at 23 may not take the human-only order o2; its own spare capacity is left out
    want2 = [
        (kern(A, 23, 1) + kern(A, 23, 55)) / 5.0,
        2 / 20.0,
        (kern(A, 23, 0) * 1.0 + kern(A, 23, 99) * 0.5) / 5.0,
    ]
    assert np.allclose(got[0], want0, atol=1e-6) and np.allclose(got[1], want0, atol=1e-6)
    assert np.allclose(got[2], want2, atol=1e-6)
    assert got[0, 0] > 0 and got[0, 2] > 0  # the case is not all zeros


def test_pds_v2_rows_extend_pds_v1_rows(baseline: Warehouse, epochs_of_a_day) -> None:
    """On simulated epochs pds-v2 rows are the pds-v1 rows plus the local context of each row's post-decision node."""
    wh = baseline
    seen = epochs_of_a_day(wh, 3, 120.0, lambda e: e % 20 == 0)
    assert seen
    for st in seen:
        v1 = build_candidates(st, wh.scenario.beta)
        v2 = build_candidates(st, wh.scenario.beta, features="pds-v2")
        k = n_float(st.warehouse)
        assert v2.floats.shape == (len(v1), n_float(st.warehouse, "pds-v2")) == (len(v1), k + N_LOCAL)
        assert np.array_equal(v2.floats[:, :k], v1.floats) and np.array_equal(v2.nodes, v1.nodes)
        is_agv = np.array([st.workers[int(i)].kind is WorkerKind.AGV for i in v1.worker])
        assert np.array_equal(v2.floats[:, k:], local_context(st, v1.nodes[:, 0].astype(np.int64), is_agv, v1.worker))


def test_pds_v2_model_round_trip_and_decides(baseline: Warehouse, tmp_path) -> None:
    """A pds-v2 network saves with its feature version, loads, passes the check and decides an epoch; a checkpoint
    without the field reads as pds-v1."""
    wh = baseline
    torch.manual_seed(0)
    net = ValueNet(ModelConfig.for_warehouse(wh, features="pds-v2"))
    torch.nn.init.normal_(net.mlp[-1].weight, std=0.5)
    p, j = save_model(net, tmp_path / "m2", wh, {"name": "m2"})
    assert '"feature_version": "pds-v2"' in j.read_text()
    net2, meta = load_model(p, wh)
    assert net2.cfg.features == "pds-v2" and net2.cfg.n_float == n_float(wh) + N_LOCAL
    st = _state(wh)
    d = NeurADPPolicy.from_model(p, warehouse=wh).decide(st)
    assert set(d.actions) == {"h", "a", "h2"}
    # an old checkpoint: no "features" in its config, feature_version pds-v1
    old = ValueNet(ModelConfig.for_warehouse(wh))
    p1, _ = save_model(old, tmp_path / "m1", wh, {"name": "m1"})
    ck = torch.load(p1, weights_only=False)
    ck["config"].pop("features")
    torch.save(ck, p1)
    net1, meta1 = read_model(p1)
    assert net1.cfg.features == "pds-v1"
    check_model(net1, meta1, wh)


def test_feature_version_mismatch_refused(baseline: Warehouse, tmp_path) -> None:
    """A model whose metadata names other features than its network reads, or an unknown feature version, is refused
    with a message naming it."""
    wh = baseline
    net = ValueNet(ModelConfig.for_warehouse(wh, features="pds-v2"))
    p, _ = save_model(net, tmp_path / "m", wh, {"name": "m"})
    net2, meta = read_model(p)
    meta["feature_version"] = "pds-v1"
    with pytest.raises(ValueError, match="feature version 'pds-v1' is not the network's 'pds-v2'"):
        check_model(net2, meta, wh)
    with pytest.raises(ValueError, match="unknown feature version 'pds-v9'"):
        ModelConfig.for_warehouse(wh, features="pds-v9")
    with pytest.raises(TrainConfigError, match="features must be one of pds-v1, pds-v2"):
        TrainConfig(features="pds-v9")
