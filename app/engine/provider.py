"""The policies the warehouses decide with: built once per (name, model, time limit) and pooled.

A policy instance decides one epoch at a time; a :class:`PolicyPool` grows up to the service's
thread count, so warehouses sharing a policy do not wait for each other. The service and every
decision worker process (app.engine.workers) hold one :class:`PolicyProvider`.
"""

from __future__ import annotations

import gc
import re
import threading
from collections.abc import Callable
from typing import TypeVar

from app.engine.config import WarehouseConfig
from app.engine.core import PolicyBox
from app.engine.errors import InputError
from app.policies.base import Decision, EpochState, PolicyBase
from app.policies.registry import make_policy
from app.settings import Settings

T = TypeVar("T")


class PolicyPool(PolicyBox):
    """A :class:`PolicyBox` holding up to ``size`` instances of one policy: each instance decides one
    epoch at a time; a decision takes a free instance, builds one more while under ``size``, else waits."""

    def __init__(self, factory: Callable[[], PolicyBase], size: int) -> None:
        first = factory()
        version = first.model_version
        super().__init__(first, None if version is None else str(version), first.fleet_fit)
        self._factory = factory
        self._size = max(1, size)
        self._free: list[PolicyBase] = [first]
        self._built = 1
        self._cond = threading.Condition()

    def _take(self) -> PolicyBase:
        with self._cond:
            while not self._free and self._built >= self._size:
                self._cond.wait()
            if self._free:
                return self._free.pop()
            self._built += 1
        try:
            return self._factory()
        except BaseException:
            with self._cond:
                self._built -= 1
                self._cond.notify()
            raise

    def _give_back(self, policy: PolicyBase) -> None:
        with self._cond:
            self._free.append(policy)
            self._cond.notify()

    def decide(self, state: EpochState) -> Decision:
        policy = self._take()
        try:
            return policy.decide(state)
        finally:
            self._give_back(policy)

    def with_policy(self, fn: Callable[[PolicyBase], T]) -> T:
        policy = self._take()
        try:
            return fn(policy)
        finally:
            self._give_back(policy)


class PolicyProvider:
    """Policies built once (value models loaded once per instance) and pooled for the warehouses that name them.

    ``app.policies.neuradp.model`` is imported only when a NeurADP model is looked up (it loads torch)."""

    def __init__(self, settings: Settings) -> None:
        self.settings = settings
        self._boxes: dict[tuple[str, str | None, float], PolicyBox] = {}
        self._lock = threading.Lock()

    def model_path(self, model: str | None) -> str:
        """The model file for a warehouse's ``model`` name: inside the model folder (``DISPATCH_MODEL_PATH``,
        a folder or one file; by default the shipped models); None = the folder's baseline model, or the file."""
        from app.policies.neuradp.model import DEFAULT_MODEL

        base = self.settings.resolved_model_path()
        if model is None:
            return str(base / DEFAULT_MODEL.name) if base.is_dir() else str(base)
        if not re.fullmatch(r"[A-Za-z0-9_.-]+", model) or model.startswith("."):
            raise InputError.at(("body", "policy", "model"), "must be a model file name inside the model folder")
        folder = base if base.is_dir() else base.parent
        return str(folder / model)

    def model_for(self, cfg: WarehouseConfig) -> str | None:
        """The ``model`` name a warehouse's NeurADP decides with: the one it named, else its scenario's own
        model (``neuradp-<name>.pt`` for the warehouse's ``name``, then for its ``parameters.preset``;
        ``sim_client train --scenario X`` writes ``models/neuradp-X.pt``) when the model folder holds one,
        else None (the folder's baseline model). A ``DISPATCH_MODEL_PATH`` naming one file serves
        that file to every warehouse that names none."""
        if cfg.model is not None or cfg.policy != "neuradp":
            return cfg.model
        base = self.settings.resolved_model_path()
        if not base.is_dir():
            return None
        from app.policies.neuradp.model import scenario_model_name

        sc = cfg.warehouse.scenario
        preset = (cfg.definition.get("parameters") or {}).get("preset")
        for name in dict.fromkeys(n for n in (sc.name, preset) if n):  # the warehouse's name, then its preset's
            own = scenario_model_name(str(name), sc.semantics.name)
            if (base / own).exists():
                return own
        return None

    def _factory(self, name: str, model: str | None, limit: float) -> Callable[[], PolicyBase]:
        reproducible = self.settings.reproducible
        if name == "myopic-ilp":
            return lambda: make_policy(name, time_limit_s=limit, reproducible=reproducible)
        if name == "neuradp":
            path = self.model_path(model)
            return lambda: make_policy(name, model_path=path, time_limit_s=limit, reproducible=reproducible)
        return lambda: make_policy(name)

    def get(self, name: str, model: str | None, time_limit_s: float | None) -> PolicyBox:
        """The pooled policy ``name`` (with ``model`` for NeurADP) deciding within ``time_limit_s``."""
        limit = float(time_limit_s or self.settings.solver_time_limit_s)
        key = (name, model if name == "neuradp" else None, limit)
        with self._lock:
            box = self._boxes.get(key)
            if box is not None:
                return box
            try:
                box = PolicyPool(self._factory(name, model, limit), self.settings.decision_threads)
            except InputError:
                raise
            except (ImportError, OSError, ValueError, KeyError, RuntimeError) as exc:
                raise InputError.at(("body", "policy"), f"policy {name!r} cannot be loaded: {exc}") from None
            self._boxes[key] = box
            # what the box built (the model, torch's modules when first imported) lives as long as the process:
            # out of the cyclic collector's scans, so a later full collection stays short (app.engine.warmup)
            gc.freeze()
            return box
