"""Learned input standardisation (``input_norm``): the network's arithmetic, how the trainer sets it, and the model
file."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest
import torch

from app.domain.warehouse import Warehouse
from app.policies.neuradp.model import ModelConfig, ValueNet, load_model, save_model, value_of
from sim_client.training import TrainConfig, Trainer


def _rows(net: ValueNet, n: int, seed: int = 0) -> tuple[np.ndarray, np.ndarray]:
    """``n`` random feature rows for ``net``: node slots and floats (the last float constant 0.25)."""
    rng = np.random.default_rng(seed)
    nodes = rng.integers(0, net.cfg.n_nodes, size=(n, net.cfg.slots)).astype(np.int64)
    floats = rng.normal(3.0, 2.0, size=(n, net.cfg.n_float)).astype(np.float32)
    floats[:, -1] = 0.25
    return nodes, floats


def test_standardised_network_is_the_plain_network_on_standardised_rows(tiny: Warehouse) -> None:
    """With input_norm the network's value of a row is the same weights' value of (row - mean) / sd, with each feature's
    mean and sd over the rows it was set from, and a constant feature keeps sd 1."""
    torch.manual_seed(0)
    normed = ValueNet(ModelConfig.for_warehouse(tiny, input_norm=True))
    with torch.no_grad():
        normed.mlp[-1].weight.normal_()  # a head that reads its inputs (a fresh one is zero)
    plain = ValueNet(ModelConfig.for_warehouse(tiny))
    missing = plain.load_state_dict(normed.state_dict(), strict=False)
    assert sorted(missing.unexpected_keys) == ["float_mean", "float_std"]
    nodes, floats = _rows(normed, 200)
    normed.set_input_norm(floats)
    mean, sd = normed.input_norm()  # type: ignore[misc]
    np.testing.assert_allclose(mean, floats.astype(np.float64).mean(axis=0), rtol=1e-5, atol=1e-6)
    np.testing.assert_allclose(sd[:-1], floats[:, :-1].astype(np.float64).std(axis=0, ddof=1), rtol=1e-5)
    assert sd[-1] == 1.0 and mean[-1] == pytest.approx(0.25)
    by_hand = value_of(plain, nodes, ((floats - mean) / sd).astype(np.float32))
    np.testing.assert_allclose(value_of(normed, nodes, floats), by_hand, rtol=1e-5, atol=1e-4)
    assert not np.allclose(value_of(plain, nodes, floats), by_hand, atol=1e-2)  # the standardisation matters


def test_input_norm_refused_without_the_buffers_or_with_the_wrong_rows(tiny: Warehouse) -> None:
    """A network built without input_norm refuses to be given one; rows of the wrong width or a single row are
    refused."""
    with pytest.raises(ValueError, match="without input_norm"):
        ValueNet(ModelConfig.for_warehouse(tiny)).set_input_norm(np.zeros((4, 3)))
    net = ValueNet(ModelConfig.for_warehouse(tiny, input_norm=True))
    with pytest.raises(ValueError, match="at least 2 rows"):
        net.set_input_norm(np.zeros((4, net.cfg.n_float + 1)))
    with pytest.raises(ValueError, match="at least 2 rows"):
        net.set_input_norm(np.zeros((1, net.cfg.n_float)))


def test_trainer_sets_the_norm_from_the_buffer_before_its_first_step_and_keeps_it(
    tiny: Warehouse, tmp_path: Path
) -> None:
    """The trainer standardises by the candidate rows in the buffer at its first gradient step (online, target alike),
    keeps that mean and sd through later steps, target copies and a resume, and writes them into the model file."""
    cfg = TrainConfig(
        days=2, eval_days=1, eval_every=1, learn_start=4, batch_experiences=2, input_norm=True, target_sync=3
    )
    tr = Trainer(tiny, cfg, tmp_path / "n")
    tr.train_day(0)
    assert tr.state.updates > 3  # several steps and a target copy since the norm was set
    first = np.concatenate([e.cands.floats for e in tr.buffer.items[: cfg.learn_start] if e.cands is not None])
    mean, sd = tr.net.input_norm()  # type: ignore[misc]
    np.testing.assert_allclose(mean, first.astype(np.float64).mean(axis=0), rtol=1e-5, atol=1e-6)
    assert (sd > 0).all() and not np.allclose(sd, 1.0)
    t_mean, t_sd = tr.target.input_norm()  # type: ignore[misc]
    np.testing.assert_array_equal(t_mean, mean)
    np.testing.assert_array_equal(t_sd, sd)
    tr.save_checkpoint()
    back = Trainer(tiny, cfg, tmp_path / "n")
    assert back.load_checkpoint()
    back.train_day(1)
    b_mean, b_sd = back.net.input_norm()  # type: ignore[misc]
    np.testing.assert_array_equal(b_mean, mean)
    np.testing.assert_array_equal(b_sd, sd)
    p, _ = save_model(back.net, tmp_path / "m.pt", tiny, {"name": "m"})
    loaded, _ = load_model(p, tiny)
    np.testing.assert_array_equal(loaded.input_norm()[0], mean)  # type: ignore[index]
    nodes = np.concatenate([e.cands.nodes for e in tr.buffer.items[: cfg.learn_start] if e.cands is not None])
    nodes = nodes.astype(np.int64)
    np.testing.assert_allclose(value_of(loaded, nodes, first), value_of(back.net, nodes, first), rtol=1e-6)


def test_without_input_norm_the_network_has_no_standardisation(tiny: Warehouse, tmp_path: Path) -> None:
    """The default config builds a network without the buffers, and training it sets nothing."""
    tr = Trainer(tiny, TrainConfig(days=1, eval_days=1, learn_start=4, batch_experiences=2), tmp_path / "d")
    tr.train_day(0)
    assert tr.state.updates > 0
    assert tr.net.input_norm() is None and "float_mean" not in tr.net.state_dict()


def test_a_resume_keeps_the_network_its_checkpoint_was_trained_with(tiny: Warehouse, tmp_path: Path) -> None:
    """Resuming a run with input_norm under a config without it rebuilds the run's own network (with its
    standardisation) instead of failing to load the weights."""
    cfg = TrainConfig(days=2, eval_days=1, eval_every=1, learn_start=4, batch_experiences=2, input_norm=True)
    tr = Trainer(tiny, cfg, tmp_path / "r")
    tr.train_day(0)
    tr.save_checkpoint()
    back = Trainer(tiny, cfg.replace(input_norm=False), tmp_path / "r")
    assert back.net.input_norm() is None
    assert back.load_checkpoint()
    assert back.cfg.input_norm and back.net.cfg.input_norm
    np.testing.assert_array_equal(back.net.input_norm()[0], tr.net.input_norm()[0])  # type: ignore[index]
    for a, b in zip(back.net.parameters(), tr.net.parameters(), strict=True):
        assert torch.equal(a, b)
    back.train_day(1)  # the optimizer steps the rebuilt network's parameters
    assert any(not torch.equal(a, b) for a, b in zip(back.net.parameters(), tr.net.parameters(), strict=True))
