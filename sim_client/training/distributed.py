"""Training with Ray: workers simulate the days (experience collection), the driver learns.

:class:`RayTrainer` is the :class:`~sim_client.training.trainer.Trainer` (same network,
replay buffer, TD targets, gradient steps, evaluation, model selection and checkpoints)
with the day simulation moved to Ray actors (:class:`Collector`): a local runtime
(``ray.init()``) when no address is given, otherwise the cluster at the address.

The schedule, fixed for a given ``--jobs K`` (the number of collectors):

* days ``0 .. K-1`` are collected with the starting weights;
* the driver takes the days in order: when day ``d``'s experiences are back it adds them to
  the replay buffer and takes the gradient steps exactly as the serial trainer interleaves
  them with that day's epochs (every ``update_every`` epochs once ``learn_start``
  experiences are stored), then hands day ``d + K`` to a collector with the weights it has
  now. So day ``d`` is always simulated with the weights learnt from days ``0 .. d-K-1``,
  whatever order the collectors finish in, and the driver learns from one day while the
  collectors simulate the next ``K - 1``;
* a collector explores with ``|N(0, share_d * beta)|`` noise drawn from its day's own
  generator (seeded by ``train_seed`` and the day), the driver samples the replay buffer
  with the trainer's generator (``train_seed``);
* evaluations (every ``eval_every`` days: the greedy network, and once Myopic-ILP, on the
  held-out days) are spread over the collectors too; the driver waits for them before it
  learns further, as the serial trainer does.

Hence a run is deterministic for a fixed seed and ``K`` (and the same machine's float
arithmetic), but it is not the serial trainer's run: the serial trainer decides every epoch
with the weights of the step before (one weight version per epoch), here a day is simulated
with one weight version, ``K`` days old. A checkpoint holds the weights the in-flight days
were handed, so ``--resume`` continues the same schedule.

Every node of a cluster needs the project installed (same Python, ``pip install -e
'.[ray]'`` from the same commit); the days (generated, or parsed from ``--orders`` and
``--fleet`` by the driver) travel through Ray's object store.
"""

from __future__ import annotations

import contextlib
import time
from collections.abc import Callable
from typing import Any

import numpy as np
import torch

from app.domain.warehouse import Warehouse
from app.policies.base import Decision, EpochState
from app.policies.ilp import solve_assignment
from app.policies.myopic import MyopicILP, decision_from_assignment
from app.policies.neuradp.features import build_candidates
from app.policies.neuradp.model import ValueNet, value_of
from app.policies.neuradp.policy import NeurADPPolicy, chosen_rows, worker_choices
from sim_client.simulator import simulate_day
from sim_client.training.config import TrainConfig
from sim_client.training.days import TrainingDays
from sim_client.training.replay import Experience
from sim_client.training.trainer import Trainer, TrainState, _slim, model_config

Weights = dict[str, torch.Tensor]


def _cpu_weights(net: ValueNet) -> Weights:
    return {k: v.detach().clone() for k, v in net.state_dict().items()}


class ExploringPolicy:
    """The serial trainer's learning policy without the learning: score every candidate with a
    fixed network, add the exploration noise, solve the assignment, record the experiences."""

    name = "neuradp-collect"

    def __init__(self, net: ValueNet, cfg: TrainConfig, share: float, rng: np.random.Generator) -> None:
        self.net = net.eval()
        self.cfg = cfg
        self.share = share
        self.rng = rng
        #: per epoch, the experience the serial trainer would add at that epoch (None at the first)
        self.experiences: list[Experience | None] = []
        self.prev: tuple[np.ndarray, np.ndarray] | None = None

    def decide(self, state: EpochState) -> Decision:
        cfg = self.cfg
        cands = build_candidates(
            state, state.warehouse.scenario.beta, features=cfg.features, demand=self.net.demand_map()
        )
        values = value_of(self.net, cands.nodes, cands.floats)
        sd = self.share * state.warehouse.scenario.beta
        noise = np.abs(self.rng.normal(0.0, sd, size=len(cands))) if sd > 0 else None
        result = solve_assignment(worker_choices(cands, values, cfg.gamma, noise), time_limit_s=cfg.ilp_time_limit_s)
        rows = chosen_rows(cands, result)
        self.experiences.append(
            Experience(self.prev[0], self.prev[1], _slim(cands), cands.immediate[rows].astype(np.float32))
            if self.prev is not None
            else None
        )
        self.prev = (cands.nodes[rows].astype(np.int32), cands.floats[rows].copy())
        return decision_from_assignment(state, result, {"policy": self.name})


def day_rng(train_seed: int, d: int) -> np.random.Generator:
    """The exploration noise generator of training day ``d`` (independent of who simulates it)."""
    return np.random.default_rng([int(train_seed), int(d), 0x5EED])


class Collector:
    """A Ray actor: simulates training days (with exploration) and evaluation days for the learner."""

    def __init__(self, wh: Warehouse, cfg: TrainConfig, days: TrainingDays) -> None:
        torch.set_num_threads(1)
        self.wh = wh
        self.cfg = cfg
        self.days = days
        self.net = ValueNet(model_config(wh, cfg))

    def _load(self, weights: Weights) -> ValueNet:
        self.net.load_state_dict(weights)
        return self.net.eval()

    def collect(
        self, d: int, weights: Weights
    ) -> tuple[int, dict[str, Any], list[Experience | None], Experience | None, float]:
        """Training day ``d`` with ``weights``.

        Returns (d, day figures, experiences per epoch, terminal experience, seconds).
        """
        t0 = time.perf_counter()
        day, epochs, fleet = self.days.get(self.days.train_id(d))
        pol = ExploringPolicy(self._load(weights), self.cfg, self.cfg.explore_share(d), day_rng(self.cfg.train_seed, d))
        res = simulate_day(self.wh, pol, epochs, fleet, day=day)
        terminal = Experience(pol.prev[0], pol.prev[1], None) if pol.prev is not None else None
        info = {"day": d, "day_id": day, "filled": res.filled, "seen": res.seen}
        return d, info, pol.experiences, terminal, time.perf_counter() - t0

    def evaluate(self, day_id: int, weights: Weights | None) -> tuple[int, int, int]:
        """(day id, filled, seen) of a held-out day: the greedy network with ``weights``, or Myopic-ILP (None)."""
        day, epochs, fleet = self.days.get(day_id)
        policy: Any
        if weights is None:
            policy = MyopicILP(time_limit_s=self.cfg.ilp_time_limit_s)
        else:
            policy = NeurADPPolicy(self._load(weights), gamma=self.cfg.gamma, time_limit_s=self.cfg.ilp_time_limit_s)
        r = simulate_day(self.wh, policy, epochs, fleet, day=day)
        return day_id, r.filled, r.seen


class RayTrainer(Trainer):
    """:class:`Trainer` whose days are simulated by ``jobs`` Ray actors (see the module docstring)."""

    def __init__(
        self,
        wh: Warehouse,
        cfg: TrainConfig,
        out: Any,
        *,
        days: TrainingDays | None = None,
        address: str | None = None,
        jobs: int | None = None,
        num_cpus: int | None = None,
    ) -> None:
        super().__init__(wh, cfg, out, days=days)
        self.address = address
        self.jobs = jobs
        self.num_cpus = num_cpus
        #: weights handed to the days in flight (kept in the checkpoint: a resume continues the schedule)
        self._inflight: dict[int, Weights] = {}
        self.collectors = 0
        #: seconds the driver waited for collectors / spent learning (throughput diagnostics)
        self.wait_s = 0.0
        self.learn_s = 0.0
        self._actors: list[Any] = []
        self._busy: dict[Any, int] = {}
        self._owner: dict[Any, Any] = {}

    # ------------------------------------------------------------------ checkpoints
    def save_checkpoint(self) -> None:
        super().save_checkpoint()
        extra = self.ckpt.with_name(self.ckpt.stem + ".ray.pt")
        tmp = extra.with_suffix(".tmp")
        torch.save({"collectors": self.collectors, "inflight": self._inflight, "days_done": self.state.days_done}, tmp)
        tmp.replace(extra)

    def load_checkpoint(self) -> bool:
        if not super().load_checkpoint():
            return False
        extra = self.ckpt.with_name(self.ckpt.stem + ".ray.pt")
        if extra.exists():
            ck = torch.load(extra, map_location="cpu", weights_only=False)
            if ck.get("days_done") == self.state.days_done:
                self._inflight = dict(ck["inflight"])
                if self.jobs is None:
                    self.jobs = int(ck["collectors"])
        return True

    # ------------------------------------------------------------------ the actors
    def _submit(self, method: str, *args: Any) -> Any:
        """Call ``method`` on the collector with the fewest calls outstanding."""
        actor = min(self._actors, key=lambda a: self._busy[a])
        self._busy[actor] += 1
        ref = getattr(actor, method).remote(*args)
        self._owner[ref] = actor
        return ref

    def _get(self, ref: Any) -> Any:
        import ray

        t0 = time.perf_counter()
        out = ray.get(ref)
        self.wait_s += time.perf_counter() - t0
        self._busy[self._owner.pop(ref)] -= 1
        return out

    def _launch(self, d: int) -> Any:
        weights = self._inflight.get(d)
        if weights is None:
            weights = self._inflight[d] = _cpu_weights(self.net)
        return self._submit("collect", d, weights)

    # ------------------------------------------------------------------ learning
    def learn_day(self, experiences: list[Experience | None], terminal: Experience | None) -> list[float]:
        """Add a collected day's experiences and take the gradient steps the serial trainer takes with them."""
        cfg = self.cfg
        n_loss = len(self.state.losses)
        for e, exp in enumerate(experiences):
            if exp is not None:
                self.buffer.add(exp)
            if len(self.buffer) >= max(cfg.learn_start, 1) and (e + 1) % cfg.update_every == 0:
                for _ in range(cfg.steps_per_update):
                    self.update()
        if terminal is not None:
            self.buffer.add(terminal)
        return self.state.losses[n_loss:]

    def evaluate(self, policy: Any) -> tuple[list[int], list[int]]:
        """The held-out days on the collectors: Myopic-ILP, or the greedy network (its current weights)."""
        weights = None if isinstance(policy, MyopicILP) else _cpu_weights(policy.net)
        refs = [self._submit("evaluate", day_id, weights) for day_id in self.eval_days()]
        results = [self._get(r) for r in refs]
        return [f for _, f, _ in results], [s for _, _, s in results]

    def train(
        self,
        *,
        on_day: Callable[[dict[str, Any]], None] | None = None,
        on_epoch: Callable[[int], None] | None = None,
        on_eval: Callable[[dict[str, Any]], None] | None = None,
    ) -> TrainState:
        """Train until ``cfg.days`` days are done on Ray.

        Connects, starts the collectors, and shuts down what it started.
        """
        import ray

        from sim_client.ray_runner import connect

        started = connect(self.address, num_cpus=self.num_cpus)
        try:
            pending = self._start_collectors(ray)
            while self.state.days_done < self.cfg.days:
                self._learn_next_day(pending, on_day, on_epoch, on_eval)
        finally:
            for a in self._actors:
                with contextlib.suppress(Exception):
                    ray.kill(a)
            self._actors = []
            if started:
                ray.shutdown()
        self.finish()
        return self.state

    def _start_collectors(self, ray: Any) -> dict[int, Any]:
        """Start one collector per CPU (or ``jobs``) and launch the first days on them; returns day -> result ref."""
        cpus = int(ray.cluster_resources().get("CPU", 1)) or 1
        self.collectors = max(1, self.jobs or cpus)
        actor = ray.remote(num_cpus=1)(Collector)
        days_ref = ray.put(self.days)
        self._actors = [actor.remote(self.wh, self.cfg, days_ref) for _ in range(self.collectors)]
        self._busy = {a: 0 for a in self._actors}
        self._owner = {}
        self._inflight = {d: w for d, w in self._inflight.items() if d >= self.state.days_done}
        pending: dict[int, Any] = {}
        last = min(self.cfg.days, self.state.days_done + self.collectors)
        for d in range(self.state.days_done, last):
            pending[d] = self._launch(d)
        return pending

    def _learn_next_day(
        self,
        pending: dict[int, Any],
        on_day: Callable[[dict[str, Any]], None] | None,
        on_epoch: Callable[[int], None] | None,
        on_eval: Callable[[dict[str, Any]], None] | None,
    ) -> None:
        """Learn from the next day in order as its collector returns it, and launch the day ``collectors`` on."""
        d = self.state.days_done
        t0 = time.perf_counter()
        _, info, exps, terminal, _sim_s = self._get(pending.pop(d))
        self._inflight.pop(d, None)
        t1 = time.perf_counter()
        for g in self.opt.param_groups:
            g["lr"] = self.lr_at(d)
        losses = self.learn_day(exps, terminal)
        self.learn_s += time.perf_counter() - t1
        if d + self.collectors < self.cfg.days:
            pending[d + self.collectors] = self._launch(d + self.collectors)
        if on_epoch is not None:
            on_epoch(self.wh.scenario.epochs - 1)
        self.state.days_done += 1
        self.state.wall_s += time.perf_counter() - t0
        info.update(
            loss=float(np.mean(losses)) if losses else None,
            explore_share=self.cfg.explore_share(d),
            lr=self.lr_at(d),
            wall_s=self.state.wall_s,
        )
        if on_day is not None:
            on_day(info)
        self.end_day(on_eval)

    def metadata(self, name: str) -> dict[str, Any]:
        meta = super().metadata(name)
        meta["trainer"] = "sim_client.training v2 (ray)"
        meta["ray"] = {"collectors": self.collectors, "address": self.address or "local"}
        return meta
