"""NeurADP training: the paper's Algorithm 3, budgeted for one CPU core.

Each training day is simulated with :func:`sim_client.simulator.simulate_day` (the same
floor as every replay) under a learning policy that, at every epoch,

1. enumerates the candidate actions and their post-decision features
   (:func:`.features.build_candidates`) and scores them with the main network;
2. stores the experience (each worker's previous post-decision state + this epoch's
   candidates; after the last epoch a terminal experience with target 0);
3. adds exploration noise ``|N(0, sigma_d)|`` to the ILP coefficients,
   ``sigma_d = noise_base * (1 + noise_k / ((d + 1) * workers))`` (the authors' form
   ``1 + 4000 / ((d + 1) * workers)`` is in units of one order with a much longer run;
   here the units are the immediate score's, where one order is worth beta = 30);
4. every ``update_every`` epochs samples ``batch_experiences`` experiences from a
   prioritized replay buffer, scores their candidates with the target network, solves
   the assignment ILP on ``immediate + gamma * V_target`` for each, and regresses the main
   network's value of each worker's previous post-decision state on the score of the
   action that ILP chose for that worker (importance-weighted MSE, Adam); priorities are
   the experiences' mean absolute errors; the target network follows by soft updates.

Every ``eval_every`` days the main network is evaluated greedily (no noise) on held-out
evaluation days (day indices 500,000 + k) against Myopic-ILP on the same days; the best
model is written to ``out``. Training days are 1,000,000 + d. A checkpoint
(``<out>.ckpt.pt``) after every day makes the run resumable.

Budget versus the authors' recipe (SCENARIO.md): updates every 3 epochs instead of
every epoch, 8 experiences per update instead of 32, learning from 288 experiences
(one day) instead of 1,000, and a faster soft update (tau 0.01 instead of 0.001) since
the run makes ~50x fewer updates.
"""

from __future__ import annotations

import copy
import io
import random
import statistics
import time
from collections.abc import Callable
from dataclasses import asdict, dataclass, field
from pathlib import Path
from typing import Any, NamedTuple

import numpy as np
import torch

from app.domain.warehouse import Warehouse
from app.policies.base import Decision, EpochState
from app.policies.ilp import solve_assignment
from app.policies.myopic import MyopicILP, decision_from_assignment
from app.policies.neuradp.features import FEATURE_VERSION, Candidates, build_candidates
from app.policies.neuradp.model import ARCH_VERSION, ModelConfig, ValueNet, save_model, value_of
from app.policies.neuradp.policy import NeurADPPolicy, chosen_rows, worker_choices
from sim_client.arrivals import OrderGenerator
from sim_client.fleet import generate_fleet
from sim_client.simulator import simulate_day

TRAIN_DAY_BASE = 1_000_000
EVAL_DAY_BASE = 500_000


@dataclass
class TrainConfig:
    """Every hyperparameter of a training run (defaults: the budgeted baseline recipe)."""

    #: training days to simulate
    days: int = 60
    #: order-generator seed (the warehouse's demand pattern); days come from day indices
    seed: int = 0
    #: seed of random/numpy/torch (initial weights, exploration noise, replay sampling)
    train_seed: int = 0
    #: discount of the post-decision value in the ILP coefficients
    gamma: float = 0.9
    #: Adam learning rate
    lr: float = 1e-3
    #: experiences per update (authors: 32)
    batch_experiences: int = 8
    #: epochs between updates (authors: 1)
    update_every: int = 3
    #: experiences stored before the first update (authors: 1,000)
    learn_start: int = 288
    #: replay buffer capacity (experiences)
    buffer_size: int = 3000
    #: soft update rate of the target network (authors: 0.001)
    tau: float = 0.01
    #: prioritized replay exponent and importance-sampling exponent (annealed to 1)
    per_alpha: float = 0.6
    per_beta0: float = 0.4
    #: exploration noise sigma_d = noise_base * (1 + noise_k / ((d + 1) * workers))
    noise_base: float = 0.2
    noise_k: float = 50.0
    #: evaluate every this many training days on this many held-out days
    eval_every: int = 5
    eval_days: int = 5
    #: CP-SAT time limit for decisions and target solves
    ilp_time_limit_s: float = 1.0
    #: value network sizes
    emb_dim: int = 16
    hidden: int = 128
    value_scale: float = 100.0
    #: gradient-norm clip
    grad_clip: float = 10.0

    def __post_init__(self) -> None:
        for f in ("days", "batch_experiences", "update_every", "buffer_size", "eval_every", "eval_days"):
            if getattr(self, f) < 1:
                raise ValueError(f"TrainConfig.{f} must be at least 1, got {getattr(self, f)}")
        if not 0 < self.tau <= 1:
            raise ValueError(f"TrainConfig.tau must lie in (0, 1], got {self.tau}")
        if not 0 <= self.gamma <= 1:
            raise ValueError(f"TrainConfig.gamma must lie in [0, 1], got {self.gamma}")

    def sigma(self, days_trained: int, workers: int) -> float:
        return self.noise_base * (1.0 + self.noise_k / ((days_trained + 1) * max(1, workers)))


class Experience(NamedTuple):
    """Each worker's previous post-decision features and the next epoch's candidates (None: terminal)."""

    prev_nodes: np.ndarray
    prev_floats: np.ndarray
    cands: Candidates | None


class ReplayBuffer:
    """Proportional prioritized replay (ring buffer; sampling is O(size), fine at a few thousand)."""

    def __init__(self, capacity: int, alpha: float) -> None:
        self.capacity = capacity
        self.alpha = alpha
        self.items: list[Experience] = []
        self.prio = np.zeros(capacity, dtype=np.float64)
        self.pos = 0

    def __len__(self) -> int:
        return len(self.items)

    def add(self, exp: Experience) -> None:
        p = self.prio[: len(self.items)].max() if self.items else 1.0
        if len(self.items) < self.capacity:
            self.items.append(exp)
        else:
            self.items[self.pos] = exp
        self.prio[self.pos] = p
        self.pos = (self.pos + 1) % self.capacity

    def sample(self, n: int, beta: float, rng: np.random.Generator) -> tuple[np.ndarray, np.ndarray]:
        p = self.prio[: len(self.items)] ** self.alpha
        p = p / p.sum()
        idx = rng.choice(len(self.items), size=n, p=p)
        w = (len(self.items) * p[idx]) ** (-beta)
        return idx, (w / w.max()).astype(np.float32)

    def update(self, idx: np.ndarray, prio: np.ndarray) -> None:
        self.prio[idx] = prio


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
    history: list[dict[str, Any]] = field(default_factory=list)
    losses: list[float] = field(default_factory=list)


class Trainer:
    """Runs the budgeted Algorithm 3 for one warehouse (see the module docstring)."""

    def __init__(self, wh: Warehouse, cfg: TrainConfig, out: str | Path) -> None:
        self.wh = wh
        self.cfg = cfg
        self.out = Path(out).with_suffix(".pt")
        self.ckpt = self.out.with_name(self.out.stem + ".ckpt.pt")
        torch.set_num_threads(1)
        random.seed(cfg.train_seed)
        np.random.seed(cfg.train_seed)
        torch.manual_seed(cfg.train_seed)
        self.rng = np.random.default_rng(cfg.train_seed)
        mcfg = ModelConfig.for_warehouse(wh, emb_dim=cfg.emb_dim, hidden=cfg.hidden, value_scale=cfg.value_scale)
        self.net = ValueNet(mcfg)
        self.target = copy.deepcopy(self.net)
        self.opt = torch.optim.Adam(self.net.parameters(), lr=cfg.lr)
        self.buffer = ReplayBuffer(cfg.buffer_size, cfg.per_alpha)
        self.state = TrainState()
        self.gen = OrderGenerator(wh.scenario, cfg.seed)
        self._prev: tuple[np.ndarray, np.ndarray] | None = None
        self._epoch_in_day = 0

    # ------------------------------------------------------------------ learning policy
    @property
    def name(self) -> str:
        return "neuradp-train"

    def decide(self, state: EpochState) -> Decision:
        """The learning policy's decision (this object is handed to simulate_day as the policy)."""
        cfg = self.cfg
        cands = build_candidates(state, state.warehouse.scenario.beta)
        if self._prev is not None:
            self.buffer.add(Experience(self._prev[0], self._prev[1], _slim(cands)))
        self.net.eval()
        values = value_of(self.net, cands.nodes, cands.floats)
        sigma = cfg.sigma(self.state.days_done, len(state.workers))
        noise = np.abs(self.rng.normal(0.0, sigma, size=len(cands)))
        result = solve_assignment(worker_choices(cands, values, cfg.gamma, noise), time_limit_s=cfg.ilp_time_limit_s)
        rows = chosen_rows(cands, result)
        self._prev = (cands.nodes[rows].copy(), cands.floats[rows].copy())
        self._epoch_in_day += 1
        if len(self.buffer) >= cfg.learn_start and self._epoch_in_day % cfg.update_every == 0:
            self.update()
        return decision_from_assignment(state, result, {"policy": self.name})

    def targets(self, exps: list[Experience]) -> list[np.ndarray]:
        """Supervised targets: per worker, the score of its action in the ILP solved on target-network values."""
        cfg = self.cfg
        live = [e.cands for e in exps if e.cands is not None]
        if live:
            v_all = value_of(self.target, np.concatenate([c.nodes for c in live]), np.concatenate([c.floats for c in live]))
        out: list[np.ndarray] = []
        off = 0
        for e in exps:
            if e.cands is None:
                out.append(np.zeros(len(e.prev_nodes), dtype=np.float32))
                continue
            c = e.cands
            v = v_all[off : off + len(c)]
            off += len(c)
            res = solve_assignment(worker_choices(c, v, cfg.gamma), time_limit_s=cfg.ilp_time_limit_s)
            rows = chosen_rows(c, res)
            out.append((c.immediate[rows] + cfg.gamma * v[rows]).astype(np.float32))
        return out

    def loss_on(self, idx: list[int]) -> float:
        """Unweighted mean squared error (in value_scale units) on the given buffer experiences."""
        exps = [self.buffer.items[i] for i in idx]
        y = _cat(self.targets(exps))
        with torch.no_grad():
            pred = self.net.eval()(_cat([e.prev_nodes for e in exps]), _cat([e.prev_floats for e in exps]))
        return float((((pred - y) / self.net.cfg.value_scale) ** 2).mean())

    def update(self) -> float:
        """One gradient step on a prioritized batch of experiences; returns the loss."""
        cfg = self.cfg
        frac = min(1.0, self.state.days_done / max(1, cfg.days))
        beta = cfg.per_beta0 + (1.0 - cfg.per_beta0) * frac
        idx, w_is = self.buffer.sample(cfg.batch_experiences, beta, self.rng)
        exps = [self.buffer.items[i] for i in idx]
        targets = self.targets(exps)
        self.net.train()
        pred = self.net(_cat([e.prev_nodes for e in exps]), _cat([e.prev_floats for e in exps]))
        y = _cat(targets)
        sizes = [len(e.prev_nodes) for e in exps]
        weights = torch.from_numpy(np.repeat(w_is / np.array(sizes, dtype=np.float32), sizes))
        scale = self.net.cfg.value_scale
        err = (pred - y) / scale
        loss = (weights * err.pow(2)).sum() / len(exps)
        self.opt.zero_grad()
        loss.backward()
        torch.nn.utils.clip_grad_norm_(self.net.parameters(), cfg.grad_clip)
        self.opt.step()
        with torch.no_grad():
            for pt, pm in zip(self.target.parameters(), self.net.parameters(), strict=True):
                pt.mul_(1.0 - cfg.tau).add_(pm, alpha=cfg.tau)
            td = err.abs().detach().numpy()
        prio = np.array([seg.mean() for seg in np.split(td, np.cumsum(sizes)[:-1])]) + 1e-3
        self.buffer.update(idx, prio)
        self.state.updates += 1
        lv = float(loss.item())
        self.state.losses.append(lv)
        return lv

    # ------------------------------------------------------------------ days and evaluation
    def train_day(self, d: int, on_epoch: Callable[[int], None] | None = None) -> dict[str, Any]:
        """Simulate training day ``d`` (day index 1,000,000 + d) while learning."""
        day = TRAIN_DAY_BASE + d
        self._prev = None
        self._epoch_in_day = 0
        n_loss = len(self.state.losses)
        res = simulate_day(self.wh, self, self.gen.day(day), generate_fleet(self.wh, self.cfg.seed, day), day=day, on_epoch=on_epoch)
        if self._prev is not None:  # end of the day: no further reward for the last post-decision states
            self.buffer.add(Experience(self._prev[0], self._prev[1], None))
        losses = self.state.losses[n_loss:]
        return {"day": d, "filled": res.filled, "seen": res.seen, "loss": statistics.fmean(losses) if losses else None}

    def eval_days(self) -> list[int]:
        return [EVAL_DAY_BASE + k for k in range(self.cfg.eval_days)]

    def evaluate(self, policy: Any) -> list[int]:
        """Orders filled by ``policy`` on each held-out evaluation day."""
        out = []
        for day in self.eval_days():
            r = simulate_day(self.wh, policy, self.gen.day(day), generate_fleet(self.wh, self.cfg.seed, day), day=day)
            out.append(r.filled)
        return out

    def greedy_policy(self) -> NeurADPPolicy:
        net = copy.deepcopy(self.net).eval()
        return NeurADPPolicy(net, gamma=self.cfg.gamma, time_limit_s=self.cfg.ilp_time_limit_s)

    def metadata(self, name: str) -> dict[str, Any]:
        s = self.state
        return {
            "name": name,
            "train_config": asdict(self.cfg),
            "training_days": s.days_done,
            #: the saved weights are the best evaluated ones, from this many training days
            "weights_training_day": s.best_day if s.best_day is not None else s.days_done,
            "training_day_indices": [TRAIN_DAY_BASE, TRAIN_DAY_BASE + s.days_done - 1],
            "eval_day_indices": self.eval_days(),
            "order_seed": self.cfg.seed,
            "train_seed": self.cfg.train_seed,
            "updates": s.updates,
            "best_eval_filled_mean": s.best_eval,
            "best_eval_training_day": s.best_day,
            "myopic_eval_filled": s.myopic_eval,
            "myopic_eval_filled_mean": statistics.fmean(s.myopic_eval) if s.myopic_eval else None,
            "first_beat_myopic_wall_s": s.first_beat_wall_s,
            "first_beat_myopic_training_day": s.first_beat_day,
            "train_wall_s": s.wall_s,
            "eval_history": s.history,
            "feature_version": FEATURE_VERSION,
            "arch_version": ARCH_VERSION,
        }

    def run_eval(self) -> dict[str, Any]:
        """Evaluate the current network; keep it as ``out`` when it is the best so far."""
        s = self.state
        if s.myopic_eval is None:
            s.myopic_eval = self.evaluate(MyopicILP(time_limit_s=self.cfg.ilp_time_limit_s))
        filled = self.evaluate(self.greedy_policy())
        mean = statistics.fmean(filled)
        my = statistics.fmean(s.myopic_eval)
        improved = s.best_eval is None or mean > s.best_eval
        if improved:
            s.best_eval, s.best_day = mean, s.days_done
        if mean > my and s.first_beat_wall_s is None:
            s.first_beat_wall_s, s.first_beat_day = s.wall_s, s.days_done
        rec = {"training_day": s.days_done, "eval_filled_mean": mean, "eval_filled": filled, "myopic_mean": my,
               "wall_s": s.wall_s, "best": improved}
        s.history.append(rec)
        if improved:
            save_model(self.net, self.out, self.wh, self.metadata(self.out.stem))
        return rec

    # ------------------------------------------------------------------ checkpoints
    def save_checkpoint(self) -> None:
        buf = io.BytesIO()
        torch.save(
            {
                "cfg": asdict(self.cfg),
                "net": self.net.state_dict(),
                "target": self.target.state_dict(),
                "opt": self.opt.state_dict(),
                "buffer": (self.buffer.items, self.buffer.prio, self.buffer.pos),
                "state": asdict(self.state),
                "rng": self.rng.bit_generator.state,
                "torch_rng": torch.get_rng_state(),
                "feature_version": FEATURE_VERSION,
            },
            buf,
        )
        tmp = self.ckpt.with_suffix(".tmp")
        self.ckpt.parent.mkdir(parents=True, exist_ok=True)
        tmp.write_bytes(buf.getvalue())
        tmp.replace(self.ckpt)

    def load_checkpoint(self) -> bool:
        """Resume from ``<out>.ckpt.pt`` if it exists (returns whether it did)."""
        if not self.ckpt.exists():
            return False
        ck = torch.load(self.ckpt, map_location="cpu", weights_only=False)
        if ck.get("feature_version") != FEATURE_VERSION:
            raise ValueError(f"checkpoint {self.ckpt} has feature version {ck.get('feature_version')!r}, not {FEATURE_VERSION!r}")
        days = self.cfg.days
        old = TrainConfig(**ck["cfg"])
        self.cfg = TrainConfig(**{**asdict(old), "days": days})
        self.net.load_state_dict(ck["net"])
        self.target.load_state_dict(ck["target"])
        self.opt.load_state_dict(ck["opt"])
        self.buffer.items, self.buffer.prio, self.buffer.pos = ck["buffer"]
        self.state = TrainState(**ck["state"])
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
        """Train until ``cfg.days`` days are done, evaluating every ``eval_every`` days."""
        while self.state.days_done < self.cfg.days:
            t0 = time.perf_counter()
            info = self.train_day(self.state.days_done, on_epoch)
            self.state.days_done += 1
            self.state.wall_s += time.perf_counter() - t0
            info["wall_s"] = self.state.wall_s
            if on_day is not None:
                on_day(info)
            if self.state.days_done % self.cfg.eval_every == 0 or self.state.days_done == self.cfg.days:
                t1 = time.perf_counter()
                rec = self.run_eval()
                self.state.wall_s += time.perf_counter() - t1
                rec["wall_s"] = self.state.wall_s
                if on_eval is not None:
                    on_eval(rec)
            self.save_checkpoint()
        if self.state.best_eval is None or not self.out.exists():
            save_model(self.net, self.out, self.wh, self.metadata(self.out.stem))
        else:  # refresh the metadata of the best model with the full run's figures
            from app.policies.neuradp.model import load_model

            net, _ = load_model(self.out, self.wh)
            save_model(net, self.out, self.wh, self.metadata(self.out.stem))
        return self.state


def _slim(c: Candidates) -> Candidates:
    """A candidates record for the replay buffer (compact dtypes, no worker objects)."""
    return Candidates(c.worker, c.kind, c.batch, c.immediate, c.nodes.astype(np.int64), c.floats, c.order_sets, None)
