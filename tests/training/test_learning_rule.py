"""The learning rule of Algorithm 3 on hand-computed cases: TD targets, prioritized replay, target updates."""

from __future__ import annotations

import math
from pathlib import Path

import numpy as np
import pytest
import torch

from app.domain.warehouse import Warehouse
from app.policies.ilp import solve_assignment
from app.policies.neuradp.features import KIND_ASSIGN, KIND_CHARGE, KIND_HOLD, Candidates, n_float
from app.policies.neuradp.policy import chosen_rows, worker_choices
from sim_client.training import TrainConfig, Trainer
from sim_client.training.replay import Experience, ReplayBuffer, importance_weights
from sim_client.training.targets import hard_update, joint_best_rows, soft_update, td_target


def _cands(wh: Warehouse) -> Candidates:
    """Two workers, orders 0 and 1: w0 may take {0} (29), {0,1} (55) or hold; w1 {1} (28), hold or charge.

    Both workers' own best batches use order 1, so the joint choice needs the ILP:
    w0 {0} + w1 {1} (57) beats w0 {0,1} + w1 charge (55.001).
    """
    worker = np.array([0, 0, 0, 1, 1, 1])
    kind = np.array([KIND_ASSIGN, KIND_ASSIGN, KIND_HOLD, KIND_ASSIGN, KIND_HOLD, KIND_CHARGE])
    batch = np.array([0, 1, -1, 0, -1, -1])
    immediate = np.array([29.0, 55.0, 0.0, 28.0, 0.0, 0.001])
    n = len(worker)
    slots = 1 + max(wh.scenario.human_capacity, wh.scenario.agv_capacity)
    nodes = np.arange(n * slots, dtype=np.int64).reshape(n, slots) % wh.layout.n
    k = n_float(wh, TrainConfig().features)  # the width the trainer's default network reads
    floats = np.linspace(0.0, 1.0, n * k, dtype=np.float32).reshape(n, k)
    return Candidates(worker, kind, batch, immediate, nodes, floats, [[(0,), (0, 1)], [(1,)]], None)


def _constant(net: torch.nn.Module, value: float) -> None:
    """Make a value network output ``value`` everywhere (zero head weights, bias = value / value_scale)."""
    with torch.no_grad():
        net.mlp[-1].weight.zero_()
        net.mlp[-1].bias.fill_(value / net.cfg.value_scale)


def _constant_trainer(
    wh: Warehouse, cfg: TrainConfig, out: Path, target_v: float, online_v: float, *, terminal: bool = False
) -> Trainer:
    """A trainer whose target and online networks output constants, with one experience on :func:`_cands` in its buffer
    (and a terminal one after it when ``terminal``)."""
    tr = Trainer(wh, cfg, out)
    _constant(tr.target, target_v)
    _constant(tr.net, online_v)
    c = _cands(wh)
    prev_n, prev_f = c.nodes[[0, 3]].copy(), c.floats[[0, 3]].copy()
    tr.buffer.add(Experience(prev_n, prev_f, c))
    if terminal:
        tr.buffer.add(Experience(prev_n, prev_f, None))
    return tr


def test_td_target_hand_computed_with_gamma() -> None:
    """y_i = r_i(a*) + gamma * V(post-state of a*), a* the ILP's joint argmax on r + gamma * V."""
    from app.domain.params import BASELINE

    wh = Warehouse.from_scenario(BASELINE)
    c = _cands(wh)
    v = np.array([10.0, 0.0, 4.0, 6.0, 2.0, 30.0])
    # coefficients r + 0.5 v: w0 {0} 34, {0,1} 55, hold 2; w1 {1} 31, hold 1, charge 15.001
    # joint: w0 {0,1} + w1 charge = 70.001 > w0 {0} + w1 {1} = 65
    y, solved = td_target(c, 2, v, v, 0.5)
    assert solved  # both workers' best batches use order 1: the ILP decides
    np.testing.assert_allclose(y, [55.0, 15.001], rtol=1e-6)
    # gamma = 0: the immediate scores alone choose w0 {0} + w1 {1} (57 > 55.001)
    np.testing.assert_allclose(td_target(c, 2, v, v, 0.0)[0], [29.0, 28.0], rtol=1e-6)
    # double-Q: the first values choose, the second ones score the chosen rows
    v_eval = v + 100.0
    np.testing.assert_allclose(td_target(c, 2, v, v_eval, 0.5)[0], [55.0 + 0.5 * 100.0, 0.001 + 0.5 * 130.0], rtol=1e-6)


def test_target_noise_changes_the_chosen_action_not_the_scored_values(tiny: Warehouse) -> None:
    """With target-policy smoothing the noise enters only the choice of a*: y is the noise-free r + gamma * V of the
    rows the noisy coefficients pick."""
    from sim_client.training.targets import joint_best_rows_many

    c = _cands(tiny)
    v = np.array([10.0, 0.0, 4.0, 6.0, 2.0, 30.0])  # noise-free a*: w0 {0,1} + w1 charge (70.001 > 65)
    noise = np.array([0.0, 0.0, 0.0, 6.0, 0.0, 0.0])  # w1's {1} now 37: w0 {0} + w1 {1} = 71 wins
    (exact, _), (noisy, solved) = joint_best_rows_many([(c, v), (c, v)], 0.5, noises=[None, noise])
    np.testing.assert_array_equal(exact, [1, 5])
    np.testing.assert_array_equal(noisy, [0, 3])
    assert solved
    np.testing.assert_allclose((c.immediate + 0.5 * v)[noisy], [34.0, 31.0], rtol=1e-6)  # scored without the noise


def test_trainer_target_noise_never_raises_a_target_above_the_exact_one(tiny: Warehouse, tmp_path: Path) -> None:
    """On the same buffer and target network, a trainer with target_noise gives targets whose sum is at most the exact
    ones' (some lower), and at zero noise the same ones."""
    cfg = TrainConfig(days=1, learn_start=10_000, eval_days=1, eval_every=1, target_noise=0.0)
    exact = Trainer(tiny, cfg, tmp_path / "a")
    exact.train_day(0)
    noisy = Trainer(tiny, cfg.replace(target_noise=0.5), tmp_path / "b")
    noisy.buffer = exact.buffer
    hard_update(noisy.target, exact.target)
    idx = [i for i, e in enumerate(exact.buffer.items) if e.cands is not None][:40]
    ys, yn = exact.targets(idx), noisy.targets(idx)
    assert all(float(b.sum()) <= float(a.sum()) + 1e-3 for a, b in zip(ys, yn, strict=True))
    assert any(float(b.sum()) < float(a.sum()) - 1e-3 for a, b in zip(ys, yn, strict=True))
    zero = Trainer(tiny, cfg.replace(target_noise=0.0), tmp_path / "c")
    zero.buffer = exact.buffer
    hard_update(zero.target, exact.target)
    for a, b in zip(ys, zero.targets(idx), strict=True):
        np.testing.assert_allclose(a, b, rtol=1e-6)


def test_terminal_experience_has_target_zero() -> None:
    """After the day's last epoch (no next candidates) every worker's target is 0, whatever the values."""
    y, solved = td_target(None, 3, None, None, 0.9)
    np.testing.assert_array_equal(y, np.zeros(3, dtype=np.float32))
    assert not solved


def test_separable_choice_skips_the_solver_and_matches_it(tiny: Warehouse) -> None:
    """When no two workers' best batches share an order the per-worker maxima are taken, and they equal the ILP's
    answer."""
    c = _cands(tiny)
    v = np.array([0.0, -60.0, 0.0, 0.0, 0.0, 0.0])  # w0's {0,1} now loses to {0}: no clash left
    rows, solved = joint_best_rows(c, v, 1.0)
    assert not solved
    ref = chosen_rows(c, solve_assignment(worker_choices(c, v, 1.0)))
    np.testing.assert_array_equal(rows, ref)
    np.testing.assert_array_equal(rows, [0, 3])


def test_trainer_targets_use_the_target_network(tiny: Warehouse, tmp_path: Path) -> None:
    """Trainer targets read V from the target network, not the online one (double-Q: online chooses, target scores)."""
    cfg = TrainConfig(days=1, gamma=0.5, eval_days=1, target_noise=0.0)
    tr = _constant_trainer(tiny, cfg, tmp_path / "t", 10.0, -40.0, terminal=True)
    y = tr.targets([0, 1])
    # constant V: the immediate scores choose w0 {0} + w1 {1}; each target adds 0.5 * V_target = 5
    np.testing.assert_allclose(y[0], [29.0 + 5.0, 28.0 + 5.0], rtol=1e-5)
    np.testing.assert_array_equal(y[1], [0.0, 0.0])
    dq = _constant_trainer(tiny, cfg.replace(double_q=True), tmp_path / "dq", 10.0, -40.0)
    np.testing.assert_allclose(dq.targets([0])[0], [34.0, 33.0], rtol=1e-5)


def test_importance_weights_hand_computed() -> None:
    """w_i = (N * P(i))^-beta / max over the batch, with P(i) = p_i^alpha / sum p^alpha."""
    prio = np.array([1.0, 2.0, 3.0, 4.0])
    # alpha 1: P = [.1, .2, .3, .4]; N * P = [.4, .8, 1.2, 1.6]; beta 0.5: (1.6 / 0.4)^-0.5 = 0.5
    np.testing.assert_allclose(importance_weights(prio, np.array([0, 3]), 1.0, 0.5), [1.0, 0.5], rtol=1e-6)
    # alpha 0.5: P ∝ [1, sqrt 2, sqrt 3, 2]; beta 1: w ∝ 1 / P, normalised by the largest (index 0)
    w = importance_weights(prio, np.array([0, 1, 3]), 0.5, 1.0)
    np.testing.assert_allclose(w, [1.0, 1 / math.sqrt(2.0), 0.5], rtol=1e-6)


def test_priorities_new_max_and_update() -> None:
    """New experiences enter with the largest priority so far; update sets |TD error| + eps; sampling follows P(i)."""
    buf = ReplayBuffer(4, alpha=1.0, eps=0.01)
    e = Experience(np.zeros((1, 3), dtype=np.int32), np.zeros((1, 2), dtype=np.float32), None)
    buf.add(e)
    assert buf.prio[0] == 1.0
    buf.update(np.array([0]), np.array([2.5]))
    assert buf.prio[0] == pytest.approx(2.51)
    buf.add(e)
    assert buf.prio[1] == pytest.approx(2.51)  # the largest so far
    buf.update(np.array([0, 1]), np.array([0.0, 0.99]))
    np.testing.assert_allclose(buf.probabilities(), [0.01 / 1.01, 1.0 / 1.01])
    idx, _ = buf.sample(2000, 0.4, np.random.default_rng(0))
    assert 0.96 < np.mean(idx == 1) < 1.0


def test_update_weights_the_loss_and_sets_priorities(tiny: Warehouse, tmp_path: Path, monkeypatch) -> None:
    """A gradient step's loss is the importance-weighted mean of the experiences' losses; priorities become their |TD
    errors|."""
    tr = Trainer(
        tiny, TrainConfig(days=1, gamma=0.5, eval_days=1, loss="mse", lr=1e-12, lr_final=1e-12), tmp_path / "w"
    )
    _constant(tr.target, 10.0)
    _constant(tr.net, 0.0)
    c = _cands(tiny)
    prev_n, prev_f = c.nodes[[0, 3]].copy(), c.floats[[0, 3]].copy()
    tr.buffer.add(Experience(prev_n, prev_f, c))  # targets [34, 33]; prediction 0
    tr.buffer.add(Experience(prev_n, prev_f, None))  # targets [0, 0]
    _constant(tr.net, 20.0)  # prediction 20 everywhere: errors (in value_scale units) -0.14, -0.13 and 0.2, 0.2
    monkeypatch.setattr(
        tr.buffer, "sample", lambda n, beta, rng: (np.array([0, 1]), np.array([0.25, 1.0], dtype=np.float32))
    )
    loss = tr.update()
    l0 = (0.14**2 + 0.13**2) / 2
    l1 = 0.2**2
    assert loss == pytest.approx((0.25 * l0 + 1.0 * l1) / 2, rel=1e-4)
    np.testing.assert_allclose(tr.buffer.prio[:2], [(0.14 + 0.13) / 2 + 1e-3, 0.2 + 1e-3], rtol=1e-4)


def test_huber_loss_caps_the_gradient_of_large_errors(tiny: Warehouse, tmp_path: Path) -> None:
    """With the Huber loss an error beyond delta contributes delta * (|e| - delta / 2), not e^2 / 2."""
    tr = Trainer(tiny, TrainConfig(days=1, eval_days=1, loss="huber", huber_delta=0.1), tmp_path / "h")
    _constant(tr.net, 50.0)  # error 0.5 in value_scale units on a terminal experience
    e = Experience(
        np.zeros((1, tr.net.cfg.slots), dtype=np.int32), np.zeros((1, tr.net.cfg.n_float), dtype=np.float32), None
    )
    _, per_row, _ = tr.loss_terms([e], [np.zeros(1, dtype=np.float32)])
    assert float(per_row[0].detach()) == pytest.approx(0.1 * (0.5 - 0.05), rel=1e-5)


def test_hard_target_update_holds_then_copies(tiny: Warehouse, tmp_path: Path) -> None:
    """With hard updates the target network stays fixed for target_sync steps, then equals the online network."""
    cfg = TrainConfig(days=1, eval_days=1, batch_experiences=2, target_sync=3, lr=1e-2)
    tr = Trainer(tiny, cfg, tmp_path / "hard")
    tr.train_day(0)  # fills the buffer (learn_start not reached)
    start = [p.detach().clone() for p in tr.target.parameters()]
    tr.update()
    tr.update()
    assert all(torch.equal(a, b) for a, b in zip(start, tr.target.parameters(), strict=True))
    assert not all(torch.equal(a, b) for a, b in zip(tr.net.parameters(), tr.target.parameters(), strict=True))
    tr.update()
    assert all(torch.equal(a, b) for a, b in zip(tr.net.parameters(), tr.target.parameters(), strict=True))


def test_soft_update_is_the_tau_mixture(tiny: Warehouse, tmp_path: Path) -> None:
    """A soft update moves every target weight to (1 - tau) * target + tau * online."""
    from app.policies.neuradp.model import ModelConfig, ValueNet

    torch.manual_seed(0)
    online, target = ValueNet(ModelConfig.for_warehouse(tiny)), ValueNet(ModelConfig.for_warehouse(tiny))
    before = [p.detach().clone() for p in target.parameters()]
    soft_update(target, online, 0.25)
    for b, t, o in zip(before, target.parameters(), online.parameters(), strict=True):
        torch.testing.assert_close(t, 0.75 * b + 0.25 * o)
    hard_update(target, online)
    assert all(torch.equal(t, o) for t, o in zip(target.parameters(), online.parameters(), strict=True))


def test_clipped_target_takes_the_smaller_of_target_and_online_values(tiny: Warehouse, tmp_path: Path) -> None:
    """With clipped_target the target network's a* is scored by min(V_target, V_online): the online value where it is
    lower, the target's where it is higher, and a cached pick follows the online network as it moves."""
    cfg = TrainConfig(days=1, gamma=0.5, eval_days=1, target_noise=0.0, clipped_target=True)
    tr = _constant_trainer(tiny, cfg, tmp_path / "t", 10.0, -40.0, terminal=True)
    y = tr.targets([0, 1])
    # constant V: a* = w0 {0} + w1 {1} (immediate 29, 28); min(10, -40) = -40: 0.5 * -40 = -20 each
    np.testing.assert_allclose(y[0], [29.0 - 20.0, 28.0 - 20.0], rtol=1e-5)
    np.testing.assert_array_equal(y[1], [0.0, 0.0])
    _constant(tr.net, 40.0)  # the online network now above the target one: the target's 10 counts
    again = tr.targets([0])
    assert tr.state.targets_cached >= 1  # the pick came from the cache, the online part did not
    np.testing.assert_allclose(again[0], [29.0 + 5.0, 28.0 + 5.0], rtol=1e-5)
    plain = _constant_trainer(tiny, cfg.replace(clipped_target=False), tmp_path / "p", 10.0, 40.0)
    np.testing.assert_array_equal(plain.targets([0])[0], again[0])


def test_cached_targets_match_fresh_ones_and_expire_on_copy(tiny: Warehouse, tmp_path: Path) -> None:
    """A cached target equals the one computed afresh with the same target network; a hard copy invalidates it."""
    tr = Trainer(tiny, TrainConfig(days=1, eval_days=1), tmp_path / "c")
    tr.train_day(0)
    _constant(tr.target, 7.0)
    idx = list(range(len(tr.buffer)))
    first = tr.targets(idx)
    assert tr.state.targets_cached == 0
    again = tr.targets(idx)
    assert tr.state.targets_cached == len(idx) - 1 or tr.state.targets_cached == len(idx)
    for a, b in zip(first, again, strict=True):
        np.testing.assert_array_equal(a, b)
    _constant(tr.net, -3.0)
    tr.sync_target()
    moved = tr.targets(idx)
    assert any(not np.array_equal(a, b) for a, b in zip(first, moved, strict=True))


def test_joint_choice_never_holds_a_worker_that_may_not_hold(tiny: Warehouse) -> None:
    """Under the battery rule (hold not allowed) the separable choice charges instead, as the ILP does."""
    import dataclasses

    c = dataclasses.replace(_cands(tiny), hold_ok=(True, False))
    v = np.array([0.0, -60.0, 0.0, -100.0, 100.0, 0.0])  # w1: hold would score 50, charge 0.001, {1} -22
    rows, solved = joint_best_rows(c, v, 0.5)
    assert not solved
    np.testing.assert_array_equal(rows, [0, 5])
    np.testing.assert_array_equal(rows, chosen_rows(c, solve_assignment(worker_choices(c, v, 0.5))))
    np.testing.assert_allclose(td_target(c, 2, v, v, 0.5)[0], [29.0, 0.001], rtol=1e-6)


def test_many_epochs_each_get_the_brute_force_optimum(tiny: Warehouse) -> None:
    """Every epoch of a gradient step gets rows whose joint objective is the brute-force optimum over all feasible joint
    actions (batches -1 padded, as enumerated)."""
    from itertools import product

    from sim_client.training.targets import joint_best_rows_many

    c = _cands(tiny)
    # padded like real candidates: a one-order batch of capacity 2 is [o, -1] (one model of all epochs once read
    # the padding, offset per epoch, as another epoch's order, and coupled the epochs)
    c.order_sets = [np.array([[0, -1], [0, 1]]), np.array([[1, -1]])]
    rng = np.random.default_rng(3)
    items = [(c, rng.normal(0.0, 40.0, size=len(c))) for _ in range(12)]
    many = joint_best_rows_many(items, 0.5)
    assert any(solved for _, solved in many) and not all(solved for _, solved in many)
    members = {0: (0,), 1: (0, 1), 3: (1,)}  # assign rows -> their orders
    for (cc, v), (rows, _) in zip(items, many, strict=True):
        coef = cc.immediate + 0.5 * v
        best = max(
            coef[a] + coef[b]
            for a, b in product([0, 1, 2], [3, 4, 5])
            if not set(members.get(a, ())) & set(members.get(b, ()))
        )
        assert coef[rows].sum() == pytest.approx(best)


def test_weight_average_follows_each_step_and_is_what_is_played_and_resumed(tiny: Warehouse, tmp_path: Path) -> None:
    """With ema = d every gradient step moves the average to d * average + (1 - d) * online; the greedy policy plays the
    average, and a checkpoint restores it."""
    cfg = TrainConfig(days=1, eval_days=1, batch_experiences=2, lr=1e-2, ema=0.75)
    tr = Trainer(tiny, cfg, tmp_path / "ema")
    assert tr.ema_net is not None and tr.played_net is tr.ema_net
    tr.train_day(0)
    before = [p.detach().clone() for p in tr.ema_net.parameters()]
    tr.update()
    for b, a, o in zip(before, tr.ema_net.parameters(), tr.net.parameters(), strict=True):
        torch.testing.assert_close(a, 0.75 * b + 0.25 * o)
    assert not all(torch.equal(a, o) for a, o in zip(tr.ema_net.parameters(), tr.net.parameters(), strict=True))
    played = tr.greedy_policy().net
    assert all(torch.equal(a, p) for a, p in zip(tr.ema_net.parameters(), played.parameters(), strict=True))
    tr.save_checkpoint()
    back = Trainer(tiny, cfg, tmp_path / "ema")
    assert back.load_checkpoint() and back.ema_net is not None
    assert all(torch.equal(a, b) for a, b in zip(tr.ema_net.parameters(), back.ema_net.parameters(), strict=True))
    plain = Trainer(tiny, cfg.replace(ema=0.0), tmp_path / "plain")
    assert plain.ema_net is None and plain.played_net is plain.net


def test_n_step_target_adds_the_taken_scores_then_bootstraps(tiny: Warehouse, tmp_path: Path) -> None:
    """With n_step = 2 an experience's target is its taken scores + gamma * the next experience's one-step target; a
    terminal successor adds 0, the newest experience keeps its one-step target, and n_step = 3 chains twice."""
    cfg = TrainConfig(days=1, gamma=0.5, eval_days=1, target_noise=0.0, n_step=2)
    tr = Trainer(tiny, cfg, tmp_path / "n")
    _constant(tr.target, 10.0)
    c = _cands(tiny)
    prev_n, prev_f = c.nodes[[0, 3]].copy(), c.floats[[0, 3]].copy()
    taken = np.array([29.0, 28.0], dtype=np.float32)
    for e in (
        Experience(prev_n, prev_f, c, taken),
        Experience(prev_n, prev_f, c, taken + 1.0),
        Experience(prev_n, prev_f, None),
        Experience(prev_n, prev_f, c, taken + 2.0),
    ):
        tr.buffer.add(e)
    one = [
        34.0,
        33.0,
    ]  # one-step: w0 {0} + w1 {1} with 0.5 * V_target = 5 each (test_trainer_targets_use_the_target_network)
    y = tr.targets([0, 1, 2, 3])
    np.testing.assert_allclose(y[0], [29.0 + 0.5 * 34.0, 28.0 + 0.5 * 33.0], rtol=1e-6)
    np.testing.assert_allclose(y[1], [30.0, 29.0], rtol=1e-6)  # the day ended after it: taken + gamma * 0
    np.testing.assert_array_equal(y[2], [0.0, 0.0])
    np.testing.assert_allclose(y[3], one, rtol=1e-6)  # the newest: its successor is not there yet
    tr3 = Trainer(tiny, cfg.replace(n_step=3), tmp_path / "n3")
    _constant(tr3.target, 10.0)
    tr3.buffer = tr.buffer
    np.testing.assert_allclose(
        tr3.targets([0])[0], [29.0 + 0.5 * (30.0 + 0.5 * 0.0), 28.0 + 0.5 * (29.0 + 0.5 * 0.0)], rtol=1e-6
    )
    tr1 = Trainer(tiny, cfg.replace(n_step=1), tmp_path / "n1")
    _constant(tr1.target, 10.0)
    tr1.buffer = tr.buffer
    np.testing.assert_allclose(tr1.targets([0])[0], one, rtol=1e-6)


def test_ring_buffer_successor_is_the_next_experience_added() -> None:
    """The successor of a slot is the slot written right after it, across the wrap-around, and none for the newest."""
    buf = ReplayBuffer(3, alpha=1.0)
    e = Experience(np.zeros((1, 3), dtype=np.int32), np.zeros((1, 2), dtype=np.float32), None)
    assert buf.successor(0) is None
    buf.add(e)
    buf.add(e)
    assert (buf.successor(0), buf.successor(1)) == (1, None)
    buf.add(e)
    buf.add(e)  # overwrites slot 0: the order of addition is 1, 2, 0
    assert (buf.successor(1), buf.successor(2), buf.successor(0)) == (2, 0, None)


def test_trainer_records_the_scores_of_the_actions_it_took(tiny: Warehouse, tmp_path: Path) -> None:
    """Every stored experience's taken scores are the immediate scores of the rows whose post-decision states the next
    experience starts from."""
    tr = Trainer(tiny, TrainConfig(days=1, eval_days=1, learn_start=10_000), tmp_path / "r")
    tr.train_day(0)
    items = tr.buffer.items
    checked = 0
    for i in range(len(items) - 1):
        e, nxt = items[i], items[i + 1]
        assert e.cands is not None and e.taken is not None
        for w in range(len(e.taken)):
            rows = np.flatnonzero(
                (e.cands.worker == w)
                & (e.cands.nodes == nxt.prev_nodes[w]).all(axis=1)
                & np.isclose(e.cands.floats, nxt.prev_floats[w]).all(axis=1)
            )
            assert len(rows) >= 1
            assert np.isclose(e.cands.immediate[rows], e.taken[w]).any()
            checked += 1
    assert items[-1].cands is None and items[-1].taken is None
    assert checked > 20
