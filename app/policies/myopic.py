"""The paper's benchmark policies: Myopic-ILP and the Myopic-HF-x / Myopic-RF-x heuristics."""

from __future__ import annotations

import time

import numpy as np

from app.domain.feasibility import BatchOptions, remaining_route_minutes
from app.domain.model import CHARGE, HOLD, Action, ActionKind, WorkerKind
from app.policies.base import Decision, EpochState, PolicyBase
from app.policies.ilp import Assignment, WorkerChoices, decision_deadline, solve_assignment

#: score of the charge action of an idle AGV under opportunity charging: above hold (0),
#: far below any batch (beta - max delay > 0), so an AGV left without orders charges.
OPPORTUNITY_CHARGE = 1e-3


def immediate_scores(opts: BatchOptions, beta: float, doubled_delay: bool = False) -> np.ndarray:
    """The paper's immediate reward of each batch: beta * new orders - minutes until drop-off.

    ``doubled_delay`` (semantics rule 5, the authors' code): the minutes to the worker's next
    node are subtracted a second time.
    """
    scores = beta * opts.sizes - opts.minutes
    return scores - opts.worker.start[1] if doubled_delay else scores


#: scale pruning defaults of the ILP policies (both only bite far above the paper's size):
#: each worker's batches are built from its ``NEAREST_ORDERS`` orders with the earliest drop-off
#: alone (the baseline never offers more than 23 orders in an epoch: 100 generated days), and an
#: epoch whose ILP would have more than ``MAX_COLUMNS`` batch columns keeps each worker's best
#: (see :func:`app.policies.ilp.solve_assignment`; the baseline's largest epochs have ~1,700).
NEAREST_ORDERS = 24
MAX_COLUMNS = 4000


def decision_from_assignment(
    state: EpochState,
    result: Assignment,
    policy_info: dict[str, object],
    options: tuple[BatchOptions, ...] | None = None,
) -> Decision:
    """The decision of an ILP answer; ``options`` = the batches the answer indexes (default: ``state.options``)."""
    actions: dict[str, Action] = {}
    for w, opts, (kind, j) in zip(
        state.workers, state.options if options is None else options, result.choices, strict=True
    ):
        if kind == "assign":
            actions[w.id] = Action(ActionKind.ASSIGN, opts.batch(j))
        elif kind == "charge":
            actions[w.id] = CHARGE
        else:
            actions[w.id] = HOLD
    return Decision(
        actions,
        objective=result.objective,
        solve_ms=result.solve_ms,
        fallback=result.fallback,
        optimal=result.optimal,
        bound=result.bound,
        info={"status": result.status, **policy_info},
    )


class MyopicILP(PolicyBase):
    """Immediate rewards only, solved by the assignment ILP; idle AGVs charge (opportunity charging).

    An idle AGV's charge scores ``OPPORTUNITY_CHARGE`` above its hold under the semantics'
    ``idle_tie = "charge-first"`` (the default), the same as hold under ``"stay-first"``
    (the tie then goes to hold: the authors' model leaves it open). The delay term is the
    semantics' (``doubled_delay``).

    ``hold_reward``: ``"zero"`` scores holding 0 and a batch ``beta*n - minutes to drop-off``;
    ``"route"`` also scores a busy worker's hold as ``-minutes to the drop-off of its current
    route`` (so adding orders is scored by the minutes it adds).

    ``time_limit_s`` bounds the ILP's search: with ``reproducible`` (the default) by work (CP-SAT's
    deterministic time, :data:`app.policies.ilp.WORK_PER_SECOND` per second), so the same epoch
    always gets the same answer; without it by the clock, the whole decision then within the limit
    (the search gets what is left after enumeration and scoring,
    :func:`app.policies.ilp.decision_deadline`). ``nearest`` and
    ``max_columns``: the scale pruning (``NEAREST_ORDERS``, ``MAX_COLUMNS``; None: exact).
    """

    def __init__(
        self,
        *,
        time_limit_s: float = 1.0,
        hold_reward: str = "zero",
        beta: float | None = None,
        nearest: int | None = NEAREST_ORDERS,
        max_columns: int | None = MAX_COLUMNS,
        reproducible: bool = True,
    ) -> None:
        if hold_reward not in ("zero", "route"):
            raise ValueError(f"hold_reward must be 'zero' or 'route', got {hold_reward!r}")
        self.name = "myopic-ilp"
        self.time_limit_s = time_limit_s
        self.hold_reward = hold_reward
        self.beta = beta
        self.nearest = nearest
        self.max_columns = max_columns
        self.reproducible = reproducible

    def choices(self, state: EpochState) -> list[WorkerChoices]:
        beta = self.beta if self.beta is not None else state.warehouse.scenario.beta
        sem = state.warehouse.scenario.semantics
        bonus = OPPORTUNITY_CHARGE if sem.idle_tie == "charge-first" else 0.0
        out = []
        for w, opts, hold_ok in zip(state.workers, state.options_for(self.nearest), state.hold_ok, strict=True):
            hold = -remaining_route_minutes(state.warehouse, w) if self.hold_reward == "route" else 0.0
            charge = hold + bonus if w.can_charge else None
            scores = immediate_scores(opts, beta, sem.doubled_delay)
            out.append(WorkerChoices(opts.members, scores, hold, charge, hold_ok))  # order indices, -1 padded
        return out

    def decide(self, state: EpochState) -> Decision:
        started = time.perf_counter()
        choices = self.choices(state)
        result = solve_assignment(
            choices,
            time_limit_s=self.time_limit_s,
            max_columns=self.max_columns,
            deadline=decision_deadline(started, self.time_limit_s),
            reproducible=self.reproducible,
        )
        return decision_from_assignment(state, result, {"policy": self.name}, state.options_for(self.nearest))


class MyopicHeuristic(PolicyBase):
    """Myopic-HF-x (humans first) / Myopic-RF-x (robots first).

    Workers in turn (the first kind, then the other, each by fleet order) take their best
    remaining feasible batch: most new orders, then the earliest drop-off. An AGV with no
    orders whose battery is at or below ``threshold`` % goes to charge instead (automatic
    charging, decided before batches are handed out); a worker left without a batch holds,
    or charges where the battery rule does not allow it to hold.
    """

    def __init__(self, first: str, threshold: float) -> None:
        if first not in ("human", "agv"):
            raise ValueError("first must be 'human' or 'agv'")
        self.first = first
        self.threshold = float(threshold)
        self.name = f"{'hf' if first == 'human' else 'rf'}-{int(threshold)}"

    def decide(self, state: EpochState) -> Decision:
        t0 = time.perf_counter()
        first = WorkerKind.HUMAN if self.first == "human" else WorkerKind.AGV
        order = sorted(range(len(state.workers)), key=lambda i: (state.workers[i].kind is not first, i))
        used = np.zeros(len(state.orders) + 1, dtype=bool)  # last slot: the -1 padding, never used
        actions: dict[str, Action] = {}
        for i in order:
            w, opts = state.workers[i], state.options[i]
            if w.can_charge and w.battery <= self.threshold:
                actions[w.id] = CHARGE  # automatic charging comes before any new batch
                continue
            if len(opts):
                ok = ~used[opts.members].any(axis=1)
                if ok.any():
                    idx = np.flatnonzero(ok)
                    # most orders first, then shortest time; stable on enumeration order
                    j = int(idx[np.lexsort((opts.minutes[idx], -opts.sizes[idx]))[0]])
                    used[opts.members[j, : opts.sizes[j]]] = True
                    actions[w.id] = Action(ActionKind.ASSIGN, opts.batch(j))
                    continue
            actions[w.id] = state.idle_action(i)
        return Decision(actions, solve_ms=(time.perf_counter() - t0) * 1e3, info={"policy": self.name})
