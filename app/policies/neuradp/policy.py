"""The NeurADP policy: immediate score + gamma * V(post-decision state), one ILP per epoch.

All (worker, action) pairs of an epoch are scored in one batched forward pass of the
value network; the coefficients go to the same assignment ILP as Myopic-ILP
(:func:`app.policies.ilp.solve_assignment`), with hold and charge (idle AGVs only)
scored the same way. Seed convention: see :mod:`app.policies.neuradp`.
"""

from __future__ import annotations

import dataclasses
import time
from pathlib import Path
from typing import Any

import numpy as np
import torch

from app.domain.params import Scenario
from app.domain.warehouse import Warehouse
from app.policies.base import Decision, EpochState, PolicyBase
from app.policies.ilp import MIN_COLUMNS_PER_WORKER, Assignment, WorkerChoices, decision_deadline, solve_assignment
from app.policies.myopic import MAX_COLUMNS, NEAREST_ORDERS, decision_from_assignment
from app.policies.neuradp.features import KIND_ASSIGN, KIND_CHARGE, KIND_HOLD, Candidates, build_candidates
from app.policies.neuradp.model import (
    DEFAULT_MODEL,
    ValueNet,
    check_model,
    default_model_for,
    fleet_fit,
    read_model,
    value_of,
)

GAMMA = 0.9
#: scale pruning before V (see :class:`NeurADPPolicy`)
MAX_ROWS = 6000


def default_model_path() -> Path:
    """The shipped baseline model used when no model path is given."""
    return DEFAULT_MODEL


def model_gamma(meta: dict[str, Any]) -> float:
    """The discount a model was trained and selected with (its training config's ``gamma``; GAMMA for older files).

    The value network learnt ``V`` for the coefficients ``immediate + gamma * V`` of that
    discount, so the policy plays it with the same one.
    """
    g = (meta.get("train_config") or {}).get("gamma")
    return float(g) if isinstance(g, int | float) and not isinstance(g, bool) else GAMMA


def worker_choices(
    cands: Candidates, values: np.ndarray, gamma: float, noise: np.ndarray | None = None
) -> list[WorkerChoices]:
    """ILP inputs: per worker, batch/hold/charge coefficients = immediate + gamma * V (+ noise)."""
    coef = cands.immediate + gamma * values
    if noise is not None:
        coef = coef + noise
    out = []
    bounds = np.searchsorted(cands.worker, np.arange(len(cands.order_sets) + 1))
    for wi, sets in enumerate(cands.order_sets):
        lo, hi = int(bounds[wi]), int(bounds[wi + 1])
        kinds = cands.kind[lo:hi]
        c = coef[lo:hi]
        batch_scores = c[kinds == KIND_ASSIGN]
        hold = float(c[kinds == KIND_HOLD][0])
        ch = c[kinds == KIND_CHARGE]
        hold_ok = True if cands.hold_ok is None else cands.hold_ok[wi]
        out.append(WorkerChoices(sets, batch_scores, hold, float(ch[0]) if ch.size else None, hold_ok))
    return out


def chosen_rows(cands: Candidates, result: Assignment) -> np.ndarray:
    """The candidate row of each worker's chosen action."""
    bounds = np.searchsorted(cands.worker, np.arange(len(cands.order_sets) + 1))
    rows = np.empty(len(result.choices), dtype=np.int64)
    for wi, (kind, j) in enumerate(result.choices):
        lo, hi = int(bounds[wi]), int(bounds[wi + 1])
        kinds = cands.kind[lo:hi]
        if kind == "assign":
            rows[wi] = lo + j  # assign rows come first, in batch order
        elif kind == "charge":
            rows[wi] = lo + int(np.flatnonzero(kinds == KIND_CHARGE)[0])
        else:
            rows[wi] = lo + int(np.flatnonzero(kinds == KIND_HOLD)[0])
    return rows


def to_option_indices(cands: Candidates, result: Assignment) -> Assignment:
    """Map each chosen batch from its position among the worker's candidates to its index in the worker's options."""
    rows = chosen_rows(cands, result)
    choices = [(k, int(cands.batch[r]) if k == "assign" else j) for (k, j), r in zip(result.choices, rows, strict=True)]
    return dataclasses.replace(result, choices=choices)


class NeurADPPolicy(PolicyBase):
    """NeurADP with a trained value network (see :mod:`app.policies.neuradp.model`).

    ``max_batches`` (default None: every feasible batch, as in training) keeps only each
    worker's best batches by immediate score, to bound the work of a very busy epoch.
    Measured (benchmarks/neuradp_latency.py, held-out eval days 500,000-500,004): a cap of
    40 brings the p99 decision time under 50 ms but fills about 25 orders a day fewer, so
    it is off by default. ``nearest`` and ``max_columns`` are the scale pruning of Myopic-ILP
    (:data:`app.policies.myopic.NEAREST_ORDERS`, :data:`~app.policies.myopic.MAX_COLUMNS`):
    they only bite far above the paper's size, where the ILP keeps each worker's best
    batches by ``immediate + gamma * V`` (after scoring). ``max_rows`` bounds the
    post-decision states scored: an epoch with more batches than that keeps each worker's
    best ``max(8, max_rows // workers with batches)`` by immediate score before V (the
    baseline's largest epochs have ~1,700 batches, so it never bites there).

    ``reproducible`` (the default): the same epoch always gets the same answer, the ILP's search
    bounded by work, not by the clock (:func:`app.policies.ilp.solve_assignment`);
    ``reproducible=False``: ``time_limit_s`` bounds the whole decision by the clock instead. The
    value network always runs on one intra-op thread (fastest for it, and its float sums depend on
    the thread count: a value moves by ~3e-5 with two threads, more than the ILP's 1e-6
    resolution, which can turn a near-tie), set again before each forward pass should anything in
    the process have changed it.
    """

    has_value_model = True

    def __init__(
        self,
        net: ValueNet,
        *,
        gamma: float = GAMMA,
        time_limit_s: float = 1.0,
        beta: float | None = None,
        max_batches: int | None = None,
        nearest: int | None = NEAREST_ORDERS,
        max_columns: int | None = MAX_COLUMNS,
        max_rows: int | None = MAX_ROWS,
        meta: dict[str, Any] | None = None,
        allow_mismatch: bool = False,
        reproducible: bool = True,
    ) -> None:
        self.name = "neuradp"
        self.net = net.eval()
        self.gamma = gamma
        self.time_limit_s = time_limit_s
        self.beta = beta
        self.max_batches = max_batches
        self.nearest = nearest
        self.max_columns = max_columns
        self.max_rows = max_rows
        self.meta = meta or {}
        self.allow_mismatch = allow_mismatch
        self.reproducible = reproducible
        self._checked: set[int] = set()
        torch.set_num_threads(1)  # a small network: one intra-op thread is fastest and deterministic

    @classmethod
    def from_model(
        cls,
        path: str | Path | None = None,
        *,
        model_path: str | Path | None = None,
        warehouse: Warehouse | None = None,
        scenario: Scenario | None = None,
        allow_mismatch: bool = False,
        **kw: Any,
    ) -> NeurADPPolicy:
        """Load a model (default: the scenario's own shipped model, ``models/neuradp-<scenario>.pt``,
        when ``warehouse``/``scenario`` is given and that file exists; else the baseline model).

        With ``warehouse`` (or ``scenario``) the model is checked against it now; otherwise
        against the warehouse of the first epoch it decides. A mismatch raises ValueError
        unless ``allow_mismatch``.
        """
        if warehouse is None and scenario is not None:
            warehouse = Warehouse.from_scenario(scenario)
        chosen = model_path if model_path is not None else path
        if chosen is None and warehouse is not None:  # the scenario's own model, when one is shipped
            sc = warehouse.scenario
            chosen = default_model_for(sc.name, sc.semantics.name)
        net, meta = read_model(chosen)
        kw.setdefault("gamma", model_gamma(meta))
        pol = cls(net, meta=meta, allow_mismatch=allow_mismatch, **kw)
        if warehouse is not None:
            pol.check(warehouse)
        return pol

    @property
    def model_version(self) -> str | None:
        """``name@code_version`` of the model (its name alone when the metadata names no code version)."""
        name = self.meta.get("name")
        cv = self.meta.get("code_version")
        return f"{name}@{cv}" if name and cv else name

    def fleet_fit(self, humans: int, agvs: int) -> dict[str, Any]:
        """How a fleet fits the one the model was trained on (:func:`app.policies.neuradp.model.fleet_fit`)."""
        return fleet_fit(self.meta, humans, agvs)

    def check(self, wh: Warehouse) -> None:
        """Refuse a warehouse the model was not trained for (once per warehouse object)."""
        if id(wh) in self._checked:
            return
        check_model(self.net, self.meta, wh, allow_mismatch=self.allow_mismatch)
        self._checked.add(id(wh))

    def values(self, cands: Candidates) -> np.ndarray:
        if torch.get_num_threads() != 1:  # someone in this process changed it (a trainer, a notebook)
            torch.set_num_threads(1)
        return value_of(self.net, cands.nodes, cands.floats)

    def decide(self, state: EpochState) -> Decision:
        if self.meta:
            self.check(state.warehouse)
        t0 = time.perf_counter()
        beta = self.beta if self.beta is not None else state.warehouse.scenario.beta
        options = state.options_for(self.nearest)
        cap = self.max_batches
        if self.max_rows is not None:
            total = sum(len(o) for o in options)
            if total > self.max_rows:  # scale pruning before V: each worker's best batches by immediate score
                busy = sum(1 for o in options if len(o))
                rows_cap = max(MIN_COLUMNS_PER_WORKER, self.max_rows // max(1, busy))
                cap = rows_cap if cap is None else min(cap, rows_cap)
        cands = build_candidates(
            state, beta, max_batches=cap, options=options, features=self.net.cfg.features, demand=self.net.demand_map()
        )
        t1 = time.perf_counter()
        values = self.values(cands)
        t2 = time.perf_counter()
        result = solve_assignment(
            worker_choices(cands, values, self.gamma),
            time_limit_s=self.time_limit_s,
            max_columns=self.max_columns,
            deadline=decision_deadline(t0, self.time_limit_s),
            reproducible=self.reproducible,
        )
        if cap is not None:
            result = to_option_indices(cands, result)
        d = decision_from_assignment(
            state,
            result,
            {
                "policy": self.name,
                "candidates": len(cands),
                "features_ms": (t1 - t0) * 1e3,
                "forward_ms": (t2 - t1) * 1e3,
                "model": self.meta.get("name"),
            },
            options,
        )
        return d
