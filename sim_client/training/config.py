"""The training configuration: every hyperparameter of a run, readable from a TOML file.

``sim_client train --config train.toml`` reads a flat table whose keys are the fields of
:class:`TrainConfig` (an unknown key or a value of the wrong type is refused with a message
naming it); the CLI's few flags (``--days``, ``--seed``, ...) override the file.
"""

from __future__ import annotations

import dataclasses
import tomllib
from dataclasses import dataclass
from pathlib import Path
from typing import Any, get_type_hints

from app.policies.neuradp.features import DEFAULT_FEATURES, FEATURE_VERSIONS


class TrainConfigError(ValueError):
    """A training configuration that cannot be used (names the field and the problem)."""


@dataclass
class TrainConfig:
    """Every hyperparameter of a training run (defaults: the new trainer's recipe, see docs/training.md)."""

    #: training days to simulate
    days: int = 30
    #: order-generator seed (the warehouse's demand pattern); days come from day indices
    seed: int = 0
    #: seed of random/numpy/torch (initial weights, exploration, replay sampling)
    train_seed: int = 0
    #: discount of the post-decision value in the ILP coefficients and the TD targets (the paper: 0.9;
    #: this project: 0.8, docs/training.md); the model file records it and is played with it
    gamma: float = 0.8
    #: Adam learning rate at the start, and its final value (cosine decay over the run)
    lr: float = 1e-3
    lr_final: float = 1e-4
    #: experiences per gradient step
    batch_experiences: int = 32
    #: epochs between learning steps (1 = every epoch) and gradient steps per learning step
    update_every: int = 1
    steps_per_update: int = 1
    #: experiences stored before the first update
    learn_start: int = 576
    #: replay buffer capacity (experiences)
    buffer_size: int = 10000
    #: target network: "hard" (copied every target_sync gradient steps) or "soft" (tau per step)
    target_update: str = "hard"
    target_sync: int = 288
    tau: float = 0.001
    #: double-Q targets: the online network chooses the target action, the target network scores it
    double_q: bool = False
    #: clipped targets: the chosen action's post-decision values are the smaller of the target and the online
    #: network's (a pessimistic target against the max's upward bias; docs/training.md)
    clipped_target: bool = False
    #: loss: "huber" (delta in value_scale units) or "mse"
    loss: str = "huber"
    huber_delta: float = 0.3
    #: prioritized replay exponent and importance-sampling exponent (annealed to 1)
    per_alpha: float = 0.6
    per_beta0: float = 0.4
    per_eps: float = 1e-3
    #: exploration: |N(0, share * beta)| noise on every ILP coefficient, share decaying linearly
    #: from explore_start to explore_end over the first explore_frac of the days
    explore_start: float = 0.5
    explore_end: float = 0.02
    explore_frac: float = 0.6
    #: target-policy smoothing: the TD target's joint action is chosen with |N(0, share * beta)| noise on
    #: every coefficient (0: off, the exact greedy maximum) and scored without it (docs/training.md)
    target_noise: float = 0.1
    #: steps of the TD target: 1 = the one-step target of Algorithm 3; n > 1 adds the immediate scores of the
    #: actions the learning policy took at the next n - 1 epochs before bootstrapping (docs/training.md)
    n_step: int = 1
    #: evaluate every this many training days on this many held-out days
    eval_every: int = 5
    eval_days: int = 20
    #: CP-SAT time limit for decisions and target solves
    ilp_time_limit_s: float = 1.0
    #: value network sizes
    emb_dim: int = 32
    hidden: int = 256
    value_scale: float = 100.0
    #: feature version of the network's inputs (app/policies/neuradp/features.py)
    features: str = DEFAULT_FEATURES
    #: decay of an exponential moving average of the online weights per gradient step (0: off); when on,
    #: the average is the network evaluated, selected and saved (the online one still decides the training days)
    ema: float = 0.0
    #: standardise the network's float inputs by each feature's mean and sd over the replay buffer's candidate
    #: rows when learning starts (carried in the model file; False: the scenario-constant scaling alone)
    input_norm: bool = False
    #: gradient-norm clip
    grad_clip: float = 1.0

    def __post_init__(self) -> None:
        for f in (
            "days",
            "batch_experiences",
            "update_every",
            "steps_per_update",
            "buffer_size",
            "eval_every",
            "eval_days",
            "target_sync",
            "emb_dim",
            "hidden",
            "n_step",
        ):
            if getattr(self, f) < 1:
                raise TrainConfigError(f"training config: {f} must be at least 1, got {getattr(self, f)}")
        if self.learn_start < 0:
            raise TrainConfigError(f"training config: learn_start must be >= 0, got {self.learn_start}")
        if not 0 < self.tau <= 1:
            raise TrainConfigError(f"training config: tau must lie in (0, 1], got {self.tau}")
        if not 0 <= self.gamma <= 1:
            raise TrainConfigError(f"training config: gamma must lie in [0, 1], got {self.gamma}")
        if self.target_update not in ("hard", "soft"):
            raise TrainConfigError(
                f"training config: target_update must be 'hard' or 'soft', got {self.target_update!r}"
            )
        if self.loss not in ("huber", "mse"):
            raise TrainConfigError(f"training config: loss must be 'huber' or 'mse', got {self.loss!r}")
        for f in ("lr", "lr_final", "huber_delta", "value_scale", "grad_clip", "ilp_time_limit_s", "per_eps"):
            if not getattr(self, f) > 0:
                raise TrainConfigError(f"training config: {f} must be positive, got {getattr(self, f)}")
        for f in ("explore_start", "explore_end", "per_alpha", "per_beta0", "target_noise"):
            if getattr(self, f) < 0:
                raise TrainConfigError(f"training config: {f} must be >= 0, got {getattr(self, f)}")
        if self.features not in FEATURE_VERSIONS:
            raise TrainConfigError(
                f"training config: features must be one of {', '.join(FEATURE_VERSIONS)}, got {self.features!r}"
            )
        if not 0 <= self.ema < 1:
            raise TrainConfigError(f"training config: ema must lie in [0, 1), got {self.ema}")
        if not 0 < self.explore_frac <= 1:
            raise TrainConfigError(f"training config: explore_frac must lie in (0, 1], got {self.explore_frac}")

    def explore_share(self, days_trained: int) -> float:
        """Exploration noise as a share of beta after ``days_trained`` days (linear decay, then flat)."""
        span = max(1.0, self.explore_frac * self.days)
        f = min(1.0, days_trained / span)
        return self.explore_start + (self.explore_end - self.explore_start) * f

    def replace(self, **kw: Any) -> TrainConfig:
        return dataclasses.replace(self, **kw)


def _coerce(name: str, value: Any, typ: Any) -> Any:
    if typ is bool:
        if not isinstance(value, bool):
            raise TrainConfigError(f"training config: {name} must be true or false, got {value!r}")
        return value
    if typ is int:
        if isinstance(value, bool) or not (isinstance(value, int) or (isinstance(value, float) and value.is_integer())):
            raise TrainConfigError(f"training config: {name} must be an integer, got {value!r}")
        return int(value)
    if typ is float:
        if isinstance(value, bool) or not isinstance(value, int | float):
            raise TrainConfigError(f"training config: {name} must be a number, got {value!r}")
        return float(value)
    if typ is str:
        if not isinstance(value, str):
            raise TrainConfigError(f"training config: {name} must be a string, got {value!r}")
        return value
    raise TrainConfigError(f"training config: {name}: unsupported type")  # pragma: no cover


def config_fields() -> dict[str, Any]:
    """Field name -> type of every training-config field."""
    hints = get_type_hints(TrainConfig)
    return {f.name: hints[f.name] for f in dataclasses.fields(TrainConfig)}


def config_from_dict(
    data: dict[str, Any], base: TrainConfig | None = None, *, where: str = "training config"
) -> TrainConfig:
    """A config from a flat mapping of field values (unknown keys and wrong types refused)."""
    fields = config_fields()
    unknown = sorted(set(data) - set(fields))
    if unknown:
        raise TrainConfigError(f"{where}: unknown key(s) {', '.join(unknown)} (known: {', '.join(fields)})")
    values = {k: _coerce(k, v, fields[k]) for k, v in data.items()}
    return dataclasses.replace(base or TrainConfig(), **values)


def load_config(path: str | Path, base: TrainConfig | None = None) -> TrainConfig:
    """Read a TOML training config (a flat table of :class:`TrainConfig` fields)."""
    p = Path(path)
    try:
        text = p.read_text()
    except OSError as exc:
        raise TrainConfigError(f"training config {p}: cannot be read ({exc.strerror})") from None
    try:
        data = tomllib.loads(text)
    except tomllib.TOMLDecodeError as exc:
        raise TrainConfigError(f"training config {p}: cannot be parsed ({exc})") from None
    nested = [k for k, v in data.items() if isinstance(v, dict)]
    if nested:
        raise TrainConfigError(
            f"training config {p}: expected a flat table of fields, found the table(s) {', '.join(nested)}"
        )
    return config_from_dict(data, base, where=f"training config {p}")
