"""Offline NeurADP training (the paper's Algorithm 3), outside the service.

* :mod:`.config` — :class:`TrainConfig`, every hyperparameter, readable from TOML;
* :mod:`.replay` — prioritized experience replay;
* :mod:`.targets` — TD targets, the joint greedy choice, target-network updates;
* :mod:`.days` — training and held-out evaluation days (generated or recorded);
* :mod:`.trainer` — the training loop, evaluation, model selection and checkpoints.

``app/`` keeps the model, its features and loading (:mod:`app.policies.neuradp`) and never
imports this package.
"""

from sim_client.training.config import TrainConfig, TrainConfigError, load_config
from sim_client.training.days import EVAL_DAY_BASE, TRAIN_DAY_BASE, TrainingDays
from sim_client.training.trainer import Trainer, TrainState

__all__ = [
    "EVAL_DAY_BASE",
    "TRAIN_DAY_BASE",
    "TrainConfig",
    "TrainConfigError",
    "TrainState",
    "Trainer",
    "TrainingDays",
    "load_config",
]
