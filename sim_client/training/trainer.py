"""NeurADP training: the paper's Algorithm 3 with a stable learning rule (docs/training.md).

Each training day is simulated with :func:`sim_client.simulator.simulate_day` (the floor
of every replay) under a learning policy that, at every epoch,

1. enumerates the candidate actions and their post-decision features
   (:func:`app.policies.neuradp.features.build_candidates`) and scores them with the
   online network;
2. stores the experience (each worker's previous post-decision state + this epoch's
   candidates; after the last epoch a terminal experience with target 0);
3. explores: ``|N(0, share_d * beta)|`` noise on every ILP coefficient, the share decaying
   linearly over the run (``explore_start`` -> ``explore_end``): on the scale of one order;
4. every ``update_every`` epochs takes ``steps_per_update`` gradient steps, each on
   ``batch_experiences`` experiences drawn from prioritized replay: the TD targets of
   :mod:`.targets` (target network held fixed between hard copies every ``target_sync``
   steps, or soft updates; optionally double-Q), an importance-weighted Huber loss on the
   value of each worker's previous post-decision state, gradient clipping and Adam with a
   cosine-decaying learning rate.

With a hard-updated target network and no double-Q an experience's target does not change
until the next copy, so it is computed once per copy and cached (most targets then cost
nothing), and the assignment ILP runs only when workers' best batches share an order.

Every ``eval_every`` days the online network is evaluated greedily (no noise) on the
held-out evaluation days (:mod:`.days`) against Myopic-ILP on the same days; the best model
is written to ``out`` and the last evaluation is recorded beside it. A checkpoint
(``<out>.ckpt.pt``) after every day makes the run resumable.
"""

from __future__ import annotations

import copy
import io
import math
import random
import statistics
import time
from collections.abc import Callable
from dataclasses import asdict, dataclass, field
from pathlib import Path
from typing import Any

import numpy as np
import torch

from app.domain.warehouse import Warehouse
from app.policies.base import Decision, EpochState
from app.policies.ilp import solve_assignment
from app.policies.myopic import MyopicILP, decision_from_assignment
from app.policies.neuradp.features import Candidates, build_candidates, demand_map, uses_demand
from app.policies.neuradp.model import ARCH_VERSION, ModelConfig, ValueNet, load_model, save_model, value_of
from app.policies.neuradp.policy import NeurADPPolicy, chosen_rows, worker_choices
from sim_client.simulator import simulate_day
from sim_client.training.config import TrainConfig
from sim_client.training.days import TrainingDays
from sim_client.training.replay import Experience, ReplayBuffer
from sim_client.training.targets import hard_update, joint_best_rows_many, soft_update


def _cat(arrs: list[np.ndarray]) -> torch.Tensor:
    return torch.from_numpy(np.concatenate(arrs))


@dataclass
class TrainState:
    """What a checkpoint holds besides the networks."""

    days_done: int = 0
    updates: int = 0
    wall_s: float = 0.0
    best_eval: float | None = None
    best_day: int | None = None
    first_beat_wall_s: float | None = None
    first_beat_day: int | None = None
    myopic_eval: list[int] | None = None
    eval_seen: list[int] | None = None
    history: list[dict[str, Any]] = field(default_factory=list)
    losses: list[float] = field(default_factory=list)
    #: target computations: total, served from the cache, needing the ILP (not separable)
    targets: int = 0
    targets_cached: int = 0
    targets_solved: int = 0


class Trainer:
    """Runs Algorithm 3 for one warehouse (see the module docstring)."""

    def __init__(self, wh: Warehouse, cfg: TrainConfig, out: str | Path, *, days: TrainingDays | None = None) -> None:
        self.wh = wh
        self.cfg = cfg
        out = Path(out)
        self.out = (
            out if out.suffix == ".pt" else out.with_name(out.name + ".pt")
        )  # "neuradp-speed-h1-a0.5" keeps its ".5"
        self.ckpt = self.out.with_name(self.out.stem + ".ckpt.pt")
        torch.set_num_threads(1)
        random.seed(cfg.train_seed)
        np.random.seed(cfg.train_seed)
        torch.manual_seed(cfg.train_seed)
        self.rng = np.random.default_rng(cfg.train_seed)
        self.net = ValueNet(model_config(wh, cfg))
        self.days = days if days is not None else TrainingDays(wh, seed=cfg.seed, eval_days=cfg.eval_days)
        if uses_demand(
            cfg.features
        ):  # the demand map the features read: the training days' orders, never the held-out ones
            self.net.set_demand_map(demand_map([self.days.get(i)[1] for i in self.days.train_ids(cfg.days)], wh))
        self.target = copy.deepcopy(self.net)
        #: the moving average of the online weights (cfg.ema > 0): what is evaluated and saved
        self.ema_net = copy.deepcopy(self.net) if cfg.ema > 0 else None
        self.opt = torch.optim.Adam(self.net.parameters(), lr=cfg.lr)
        self.buffer = ReplayBuffer(cfg.buffer_size, cfg.per_alpha, cfg.per_eps)
        self.state = TrainState()
        self._prev: tuple[np.ndarray, np.ndarray] | None = None
        self._epoch_in_day = 0
        self._sync_gen = 0
        #: slot -> (slot version, target generation, targets, clipped_target's (rows, V_eval) or None):
        #: valid while both match
        self._tcache: dict[int, tuple[int, int, np.ndarray, tuple[np.ndarray, np.ndarray] | None]] = {}

    # ------------------------------------------------------------------ learning policy
    @property
    def name(self) -> str:
        return "neuradp-train"

    @property
    def caches_targets(self) -> bool:
        return self.cfg.target_update == "hard" and not self.cfg.double_q

    def decide(self, state: EpochState) -> Decision:
        """The learning policy's decision (this object is handed to simulate_day as the policy)."""
        cfg = self.cfg
        cands = build_candidates(
            state, state.warehouse.scenario.beta, features=cfg.features, demand=self.net.demand_map()
        )
        self.net.eval()
        values = value_of(self.net, cands.nodes, cands.floats)
        sd = cfg.explore_share(self.state.days_done) * state.warehouse.scenario.beta
        noise = np.abs(self.rng.normal(0.0, sd, size=len(cands))) if sd > 0 else None
        result = solve_assignment(worker_choices(cands, values, cfg.gamma, noise), time_limit_s=cfg.ilp_time_limit_s)
        rows = chosen_rows(cands, result)
        if self._prev is not None:
            self.buffer.add(
                Experience(self._prev[0], self._prev[1], _slim(cands), cands.immediate[rows].astype(np.float32))
            )
        self._prev = (cands.nodes[rows].astype(np.int32), cands.floats[rows].copy())
        self._epoch_in_day += 1
        if len(self.buffer) >= max(cfg.learn_start, 1) and self._epoch_in_day % cfg.update_every == 0:
            for _ in range(cfg.steps_per_update):
                self.update()
        return decision_from_assignment(state, result, {"policy": self.name})

    def targets(self, idx: list[int] | np.ndarray) -> list[np.ndarray]:
        """TD targets of the buffer experiences ``idx``: one-step (:meth:`one_step_targets`), or n-step.

        With ``n_step = n > 1`` the target of experience ``i`` (candidates of epoch t) is
        ``taken_i + gamma * y^(n-1)_{i+1}``: the immediate score of the action the learning policy
        took at t, then the (n-1)-step target of the experience that follows it (whose previous
        post-decision state is the one that action led to); ``y^(1)`` is the one-step target, a
        terminal experience's target is 0 and the chain is cut (one-step) at the newest experience
        of the buffer, whose successor is not there yet.
        """
        n = self.cfg.n_step
        if n == 1:
            return self.one_step_targets(idx)
        chains: list[list[int]] = []
        for i in idx:
            chain = [int(i)]
            while len(chain) < n:
                e = self.buffer.items[chain[-1]]
                nxt = self.buffer.successor(chain[-1])
                if e.cands is None or e.taken is None or nxt is None:
                    break
                chain.append(nxt)
            chains.append(chain)
        need = sorted({s for chain in chains for s in chain})
        one = dict(zip(need, self.one_step_targets(need), strict=True))
        out: list[np.ndarray] = []
        for chain in chains:
            y = one[chain[-1]]
            for s in reversed(chain[:-1]):
                taken = self.buffer.items[s].taken
                assert taken is not None
                y = (taken + self.cfg.gamma * y).astype(np.float32)
            out.append(y)
        return out

    def one_step_targets(self, idx: list[int] | np.ndarray) -> list[np.ndarray]:
        """One-step TD targets of the buffer experiences ``idx`` (cached per target-network copy when that is exact).

        With ``clipped_target`` the target network's choice ``a*`` and its values are what is cached,
        and each call scores those rows with the online network too: ``y = r(a*) + gamma *
        min(V_eval, V_online)`` (:meth:`_clipped`).
        """
        exps = [self.buffer.items[int(i)] for i in idx]
        out: list[np.ndarray | None] = [None] * len(exps)
        #: k -> (rows of a*, V_eval on those rows), for the clipped targets
        picks: dict[int, tuple[np.ndarray, np.ndarray]] = {}
        todo = self._cached_targets(idx, exps, out, picks)
        if todo:
            self._solved_targets(idx, exps, todo, out, picks)
        if self.cfg.clipped_target:
            self._clipped(exps, out, picks)
        return [y for y in out if y is not None]

    def _cached_targets(
        self,
        idx: list[int] | np.ndarray,
        exps: list[Experience],
        out: list[np.ndarray | None],
        picks: dict[int, tuple[np.ndarray, np.ndarray]],
    ) -> list[int]:
        """Fill ``out`` (and ``picks``) with the targets of terminal experiences and of valid cache entries;
        returns the positions left to solve."""
        todo: list[int] = []
        for k, (i, e) in enumerate(zip(idx, exps, strict=True)):
            self.state.targets += 1
            if e.cands is None:
                out[k] = np.zeros(len(e.prev_nodes), dtype=np.float32)
                continue
            hit = self._tcache.get(int(i)) if self.caches_targets else None
            if hit is not None and hit[0] == self.buffer.version[int(i)] and hit[1] == self._sync_gen:
                out[k] = hit[2]
                if hit[3] is not None:
                    picks[k] = hit[3]
                self.state.targets_cached += 1
            else:
                todo.append(k)
        return todo

    def _solved_targets(
        self,
        idx: list[int] | np.ndarray,
        exps: list[Experience],
        todo: list[int],
        out: list[np.ndarray | None],
        picks: dict[int, tuple[np.ndarray, np.ndarray]],
    ) -> None:
        """Targets of the positions ``todo``, in place: the target network's values (and the online network's
        with double Q), the best joint action per experience, cached where that is exact."""
        cfg = self.cfg
        live = [exps[k].cands for k in todo]
        nodes = np.concatenate([c.nodes for c in live if c is not None])
        floats = np.concatenate([c.floats for c in live if c is not None])
        v_t = value_of(self.target, nodes, floats)
        v_c = value_of(self.net.eval(), nodes, floats) if cfg.double_q else v_t
        off = 0
        items: list[tuple[Candidates, np.ndarray]] = []
        evals: list[np.ndarray] = []
        sd = cfg.target_noise * self.wh.scenario.beta
        for k in todo:
            c = exps[k].cands
            assert c is not None
            sl = slice(off, off + len(c))
            off += len(c)
            items.append((c, v_c[sl]))
            evals.append(v_t[sl])
        noises: list[np.ndarray | None] | None = (
            [np.abs(self.rng.normal(0.0, sd, size=len(c))) for c, _ in items] if sd > 0 else None
        )
        chosen = joint_best_rows_many(items, cfg.gamma, time_limit_s=cfg.ilp_time_limit_s, noises=noises)
        for k, (c, _), v_e, (rows, solved) in zip(todo, items, evals, chosen, strict=True):
            y = (c.immediate[rows] + cfg.gamma * v_e[rows]).astype(np.float32)
            self.state.targets_solved += int(solved)
            out[k] = y
            pick = (rows, v_e[rows]) if cfg.clipped_target else None
            if pick is not None:
                picks[k] = pick
            if self.caches_targets:
                i = int(idx[k])
                self._tcache[i] = (int(self.buffer.version[i]), self._sync_gen, y, pick)

    def _clipped(
        self, exps: list[Experience], out: list[np.ndarray | None], picks: dict[int, tuple[np.ndarray, np.ndarray]]
    ) -> None:
        """Clipped targets, in place: ``out[k] = r(a*) + gamma * min(V_eval, V_online)`` on the rows ``a*`` of
        ``picks[k]``.

        The online network changes every step, so its part is computed at every call (one
        forward pass over the chosen rows of the batch), never cached.
        """
        ks = sorted(picks)
        if not ks:
            return
        nodes = np.concatenate([exps[k].cands.nodes[picks[k][0]] for k in ks])  # type: ignore[union-attr]
        floats = np.concatenate([exps[k].cands.floats[picks[k][0]] for k in ks])  # type: ignore[union-attr]
        v_on = value_of(self.net.eval(), nodes, floats)
        off = 0
        for k in ks:
            c = exps[k].cands
            assert c is not None
            rows, v_e = picks[k]
            v = np.minimum(v_e, v_on[off : off + len(rows)])
            off += len(rows)
            out[k] = (c.immediate[rows] + self.cfg.gamma * v).astype(np.float32)

    def loss_terms(
        self, exps: list[Experience], targets: list[np.ndarray]
    ) -> tuple[torch.Tensor, torch.Tensor, list[int]]:
        """Per-row errors (in value_scale units) with gradients, the per-row loss, and the rows per experience."""
        pred = self.net(_cat([e.prev_nodes for e in exps]), _cat([e.prev_floats for e in exps]))
        err = (pred - _cat(targets)) / self.net.cfg.value_scale
        if self.cfg.loss == "huber":
            per_row = torch.nn.functional.huber_loss(
                err, torch.zeros_like(err), reduction="none", delta=self.cfg.huber_delta
            )
        else:
            per_row = err.pow(2)
        return err, per_row, [len(e.prev_nodes) for e in exps]

    def loss_on(self, idx: list[int]) -> float:
        """Unweighted mean squared error (in value_scale units) on the given buffer experiences."""
        exps = [self.buffer.items[i] for i in idx]
        y = _cat(self.targets(idx))
        with torch.no_grad():
            pred = self.net.eval()(_cat([e.prev_nodes for e in exps]), _cat([e.prev_floats for e in exps]))
        return float((((pred - y) / self.net.cfg.value_scale) ** 2).mean())

    def per_beta(self) -> float:
        frac = min(1.0, self.state.days_done / max(1, self.cfg.days))
        return self.cfg.per_beta0 + (1.0 - self.cfg.per_beta0) * frac

    def lr_at(self, days_done: int) -> float:
        """Cosine decay from ``lr`` to ``lr_final`` over the run's days."""
        f = min(1.0, days_done / max(1, self.cfg.days))
        return self.cfg.lr_final + (self.cfg.lr - self.cfg.lr_final) * 0.5 * (1.0 + math.cos(math.pi * f))

    def update(self) -> float:
        """One gradient step on a prioritized batch of experiences; returns the loss."""
        cfg = self.cfg
        if cfg.input_norm and self.state.updates == 0:
            self.set_input_norm()
        idx, w_is = self.buffer.sample(cfg.batch_experiences, self.per_beta(), self.rng)
        exps = [self.buffer.items[int(i)] for i in idx]
        targets = self.targets(idx)
        self.net.train()
        err, per_row, sizes = self.loss_terms(exps, targets)
        weights = torch.from_numpy(np.repeat(w_is / np.array(sizes, dtype=np.float32), sizes))
        loss = (weights * per_row).sum() / len(exps)
        self.opt.zero_grad()
        loss.backward()
        torch.nn.utils.clip_grad_norm_(self.net.parameters(), cfg.grad_clip)
        self.opt.step()
        if self.ema_net is not None:
            soft_update(self.ema_net, self.net, 1.0 - cfg.ema)
        self.state.updates += 1
        if cfg.target_update == "soft":
            soft_update(self.target, self.net, cfg.tau)
        elif self.state.updates % cfg.target_sync == 0:
            self.sync_target()
        td = err.abs().detach().numpy()
        self.buffer.update(idx, np.array([seg.mean() for seg in np.split(td, np.cumsum(sizes)[:-1])]))
        lv = float(loss.item())
        self.state.losses.append(lv)
        return lv

    def set_input_norm(self) -> None:
        """``input_norm``: standardise by the replay buffer's candidate rows (before the first gradient step).

        The online, target and averaged networks get the same mean and sd, fixed from then on. The
        head of a fresh network is zero, so its values (0) do not change when the inputs are rescaled.
        """
        rows = [e.cands.floats for e in self.buffer.items if e.cands is not None]
        if not rows:
            return
        floats = np.concatenate(rows)
        for net in (self.net, self.target, self.ema_net):
            if net is not None:
                net.set_input_norm(floats)

    def sync_target(self) -> None:
        """Hard update: the target network becomes a copy of the online one (cached targets expire)."""
        hard_update(self.target, self.net)
        self._sync_gen += 1
        self._tcache.clear()

    # ------------------------------------------------------------------ days and evaluation
    def train_day(self, d: int, on_epoch: Callable[[int], None] | None = None) -> dict[str, Any]:
        """Simulate training day ``d`` while learning."""
        day, epochs, fleet = self.days.get(self.days.train_id(d))
        self._prev = None
        self._epoch_in_day = 0
        for g in self.opt.param_groups:
            g["lr"] = self.lr_at(d)
        n_loss = len(self.state.losses)
        res = simulate_day(self.wh, self, epochs, fleet, day=day, on_epoch=on_epoch)
        if self._prev is not None:  # end of the day: no further reward for the last post-decision states
            self.buffer.add(Experience(self._prev[0], self._prev[1], None))
        losses = self.state.losses[n_loss:]
        return {
            "day": d,
            "day_id": day,
            "filled": res.filled,
            "seen": res.seen,
            "loss": statistics.fmean(losses) if losses else None,
            "explore_share": self.cfg.explore_share(d),
            "lr": self.lr_at(d),
        }

    def eval_days(self) -> list[int]:
        return self.days.eval_ids()

    def evaluate(self, policy: Any) -> tuple[list[int], list[int]]:
        """Orders filled by ``policy`` and orders seen on each held-out evaluation day."""
        return self.days.play(policy, self.eval_days())

    @property
    def played_net(self) -> ValueNet:
        """The network evaluated, selected and saved.

        The weights' moving average when ``ema`` is on, else the online network.
        """
        return self.ema_net if self.ema_net is not None else self.net

    def greedy_policy(self) -> NeurADPPolicy:
        net = copy.deepcopy(self.played_net).eval()
        return NeurADPPolicy(net, gamma=self.cfg.gamma, time_limit_s=self.cfg.ilp_time_limit_s)

    def points(self, filled_mean: float) -> float:
        """Margin over Myopic-ILP in points of orders seen on the evaluation days."""
        s = self.state
        assert s.myopic_eval is not None and s.eval_seen is not None
        return 100.0 * (filled_mean - statistics.fmean(s.myopic_eval)) / statistics.fmean(s.eval_seen)

    def metadata(self, name: str) -> dict[str, Any]:
        s = self.state
        split = self.days.split(s.days_done)
        last = s.history[-1] if s.history else None
        best_pts = self.points(s.best_eval) if s.best_eval is not None and s.myopic_eval else None
        return {
            "name": name,
            "trainer": "sim_client.training v2",
            "train_config": asdict(self.cfg),
            "training_days": s.days_done,
            #: the saved weights are the best evaluated ones, from this many training days
            "weights_training_day": s.best_day if s.best_day is not None else s.days_done,
            "days_source": split.source,
            "training_day_indices": split.train_ids,
            "eval_day_indices": split.eval_ids,
            "order_seed": self.cfg.seed,
            "train_seed": self.cfg.train_seed,
            "updates": s.updates,
            "best_eval_filled_mean": s.best_eval,
            "best_eval_training_day": s.best_day,
            "best_eval_points_over_myopic": best_pts,
            "final_eval_filled_mean": last["eval_filled_mean"] if last else None,
            "final_eval_points_over_myopic": last["points_over_myopic"] if last else None,
            "myopic_eval_filled": s.myopic_eval,
            "eval_seen": s.eval_seen,
            "myopic_eval_filled_mean": statistics.fmean(s.myopic_eval) if s.myopic_eval else None,
            "first_beat_myopic_wall_s": s.first_beat_wall_s,
            "first_beat_myopic_training_day": s.first_beat_day,
            "train_wall_s": s.wall_s,
            "targets": {"total": s.targets, "cached": s.targets_cached, "ilp_solved": s.targets_solved},
            "eval_history": s.history,
            "feature_version": self.cfg.features,
            "arch_version": ARCH_VERSION,
        }

    def run_eval(self) -> dict[str, Any]:
        """Evaluate the current network; keep it as ``out`` when it is the best so far."""
        s = self.state
        if s.myopic_eval is None:
            s.myopic_eval, s.eval_seen = self.evaluate(MyopicILP(time_limit_s=self.cfg.ilp_time_limit_s))
        filled, _ = self.evaluate(self.greedy_policy())
        mean = statistics.fmean(filled)
        my = statistics.fmean(s.myopic_eval)
        improved = s.best_eval is None or mean > s.best_eval
        if improved:
            s.best_eval, s.best_day = mean, s.days_done
        if mean > my and s.first_beat_wall_s is None:
            s.first_beat_wall_s, s.first_beat_day = s.wall_s, s.days_done
        rec = {
            "training_day": s.days_done,
            "eval_filled_mean": mean,
            "eval_filled": filled,
            "myopic_mean": my,
            "points_over_myopic": self.points(mean),
            "wall_s": s.wall_s,
            "best": improved,
        }
        s.history.append(rec)
        if improved:
            save_model(self.played_net, self.out, self.wh, self.metadata(self.out.stem))
        return rec

    # ------------------------------------------------------------------ checkpoints
    def save_checkpoint(self) -> None:
        buf = io.BytesIO()
        torch.save(
            {
                "cfg": asdict(self.cfg),
                "net": self.net.state_dict(),
                "target": self.target.state_dict(),
                "ema": self.ema_net.state_dict() if self.ema_net is not None else None,
                "opt": self.opt.state_dict(),
                "buffer": (self.buffer.items, self.buffer.prio, self.buffer.pos, self.buffer.version),
                "state": asdict(self.state),
                "sync_gen": self._sync_gen,
                "rng": self.rng.bit_generator.state,
                "torch_rng": torch.get_rng_state(),
                "feature_version": self.cfg.features,
            },
            buf,
        )
        tmp = self.ckpt.with_suffix(".tmp")
        self.ckpt.parent.mkdir(parents=True, exist_ok=True)
        tmp.write_bytes(buf.getvalue())
        tmp.replace(self.ckpt)

    def load_checkpoint(self) -> bool:
        """Resume from ``<out>.ckpt.pt`` if it exists (returns whether it did); ``days`` may be raised."""
        if not self.ckpt.exists():
            return False
        ck = torch.load(self.ckpt, map_location="cpu", weights_only=False)
        try:
            old = TrainConfig(**ck["cfg"])
        except TypeError:
            raise ValueError(f"checkpoint {self.ckpt} was written by another trainer version: start afresh") from None
        if ck.get("feature_version") != old.features:
            raise ValueError(
                f"checkpoint {self.ckpt} has feature version {ck.get('feature_version')!r}, not {old.features!r}"
            )
        self.cfg = old.replace(days=self.cfg.days)
        if (
            model_config(self.wh, self.cfg) != self.net.cfg
        ):  # the run's own network, not the one the new config asks for
            self.net = ValueNet(
                model_config(self.wh, self.cfg)
            )  # its buffers (demand map, input norm) come with the weights
            self.target = copy.deepcopy(self.net)
            self.opt = torch.optim.Adam(self.net.parameters(), lr=self.cfg.lr)
        self.net.load_state_dict(ck["net"])
        self.target.load_state_dict(ck["target"])
        self.ema_net = copy.deepcopy(self.net) if self.cfg.ema > 0 else None  # the run's own setting
        if self.ema_net is not None and ck.get("ema") is not None:
            self.ema_net.load_state_dict(ck["ema"])
        self.opt.load_state_dict(ck["opt"])
        self.buffer.items, self.buffer.prio, self.buffer.pos, self.buffer.version = ck["buffer"]
        self.state = TrainState(**ck["state"])
        self._sync_gen = int(ck.get("sync_gen", 0))
        self._tcache.clear()
        self.rng.bit_generator.state = ck["rng"]
        torch.set_rng_state(ck["torch_rng"])
        return True

    def train(
        self,
        *,
        on_day: Callable[[dict[str, Any]], None] | None = None,
        on_epoch: Callable[[int], None] | None = None,
        on_eval: Callable[[dict[str, Any]], None] | None = None,
    ) -> TrainState:
        """Train until ``cfg.days`` days are done, evaluating every ``eval_every`` days and after the last."""
        while self.state.days_done < self.cfg.days:
            t0 = time.perf_counter()
            info = self.train_day(self.state.days_done, on_epoch)
            self.state.days_done += 1
            self.state.wall_s += time.perf_counter() - t0
            info["wall_s"] = self.state.wall_s
            if on_day is not None:
                on_day(info)
            self.end_day(on_eval)
        self.finish()
        return self.state

    def end_day(self, on_eval: Callable[[dict[str, Any]], None] | None = None) -> None:
        """After a training day: evaluate when one is due, then checkpoint.

        An evaluation is due every ``eval_every`` days and after the last.
        """
        if self.state.days_done % self.cfg.eval_every == 0 or self.state.days_done == self.cfg.days:
            t1 = time.perf_counter()
            rec = self.run_eval()
            self.state.wall_s += time.perf_counter() - t1
            rec["wall_s"] = self.state.wall_s
            if on_eval is not None:
                on_eval(rec)
        self.save_checkpoint()

    def finish(self) -> None:
        """Write the model file: the best evaluation's weights with the full run's metadata.

        Without an evaluation, the last weights.
        """
        if self.state.best_eval is None or not self.out.exists():
            save_model(self.played_net, self.out, self.wh, self.metadata(self.out.stem))
        else:  # refresh the metadata of the best model with the full run's figures
            net, _ = load_model(self.out, self.wh)
            save_model(net, self.out, self.wh, self.metadata(self.out.stem))


def model_config(wh: Warehouse, cfg: TrainConfig) -> ModelConfig:
    """The value network a training config builds for ``wh``."""
    return ModelConfig.for_warehouse(
        wh,
        emb_dim=cfg.emb_dim,
        hidden=cfg.hidden,
        value_scale=cfg.value_scale,
        features=cfg.features,
        input_norm=cfg.input_norm,
    )


def _slim(c: Candidates) -> Candidates:
    """A candidates record for the replay buffer (compact dtypes, no worker objects)."""
    return Candidates(
        c.worker, c.kind, c.batch, c.immediate, c.nodes.astype(np.int32), c.floats, c.order_sets, None, c.hold_ok
    )
