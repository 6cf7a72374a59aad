"""The policy interface and the decision context handed to policies."""

from __future__ import annotations

from abc import ABC, abstractmethod
from collections.abc import Mapping, Sequence
from dataclasses import dataclass, field
from functools import cached_property
from typing import Protocol, runtime_checkable

from app.domain.dynamics import InvalidDecision
from app.domain.feasibility import (
    BatchOptions,
    EpochOrders,
    allot_orders,
    battery_short,
    enumerate_fleet,
    hold_allowed,
    plan_route,
)
from app.domain.model import CHARGE, HOLD, Action, ActionKind, Order, Worker
from app.domain.warehouse import Warehouse


@dataclass(frozen=True)
class EpochState:
    """What a policy sees at one decision epoch."""

    warehouse: Warehouse
    epoch: int
    now: float
    workers: tuple[Worker, ...]
    orders: tuple[Order, ...]

    @cached_property
    def epoch_orders(self) -> EpochOrders:
        return EpochOrders.of(self.orders)

    @cached_property
    def options(self) -> tuple[BatchOptions, ...]:
        """Each worker's feasible batches (same order as ``workers``), computed once."""
        return enumerate_fleet(self.warehouse, self.workers, self.epoch_orders, self.now)

    @cached_property
    def _options_near(self) -> dict[int, tuple[BatchOptions, ...]]:
        return {}

    def options_for(self, nearest: int | None) -> tuple[BatchOptions, ...]:
        """Each worker's feasible batches, with scale pruning above ``nearest`` orders (None: all).

        An epoch offering at most ``nearest`` orders gets :attr:`options` itself (exact); a
        bigger one builds each worker's batches from ``nearest`` orders only, allotted by
        :func:`allot_orders` (near ones, spread over workers standing together). Computed once
        per value."""
        if nearest is None or len(self.orders) <= nearest:
            return self.options  # nothing to prune: the exact enumeration
        hit = self._options_near.get(nearest)
        if hit is None:
            wh, eo, now = self.warehouse, self.epoch_orders, self.now
            singles = enumerate_fleet(wh, self.workers, eo, now, max_size=1)
            hit = enumerate_fleet(wh, self.workers, eo, now, only=allot_orders(singles, len(self.orders), nearest))
            self._options_near[nearest] = hit
        return hit

    @cached_property
    def hold_ok(self) -> tuple[bool, ...]:
        """Per worker (same order as ``workers``): whether holding is allowed (the battery rule)."""
        return tuple(hold_allowed(self.warehouse, w) for w in self.workers)

    @cached_property
    def battery_short(self) -> tuple[bool, ...]:
        """Per worker: an AGV reported with less battery than the battery rule guarantees."""
        return tuple(battery_short(self.warehouse, w) for w in self.workers)

    def idle_action(self, i: int) -> Action:
        """What worker ``i`` does without a batch: hold, or charge where hold is not allowed."""
        return HOLD if self.hold_ok[i] else CHARGE


@dataclass
class Decision:
    """A policy's answer: one action per worker id, plus how it was reached."""

    actions: Mapping[str, Action]
    objective: float | None = None
    solve_ms: float = 0.0
    fallback: bool = False
    optimal: bool = True
    info: dict[str, object] = field(default_factory=dict)
    #: the solver's proven upper bound on ``objective`` (ILP policies; None when unknown)
    bound: float | None = None
    #: each worker's route exactly as the answer lists it (the service's ``route``, in picking order; for
    #: ``hold`` too: the service may re-plan a route without a new order), for a floor that follows the
    #: answer literally; None (a policy called directly): the route ``apply_action`` plans
    routes: Mapping[str, tuple[Order, ...]] | None = None


@runtime_checkable
class Policy(Protocol):
    """Anything with a name and ``decide(state) -> Decision`` (what the simulator needs); the service's
    policies derive from :class:`PolicyBase`, which adds what a policy may offer."""

    @property
    def name(self) -> str: ...

    def decide(self, state: EpochState) -> Decision: ...


class PolicyBase(ABC):
    """A :class:`Policy` with the abilities the service reads, each with a neutral default: a policy
    offering one overrides it (NeurADP: its model's version, fleet fit, check and value model)."""

    name: str = "policy"
    #: the reward's ``beta`` (None: the scenario's)
    beta: float | None = None
    #: scale pruning: an epoch offering more orders builds each worker's batches from this many
    #: (:meth:`EpochState.options_for`; None: from every order)
    nearest: int | None = None
    #: whether actions are scored ``immediate + gamma * V`` by a value model (the explanation recomputes V)
    has_value_model: bool = False

    @property
    def model_version(self) -> str | None:
        """The learned model decided with (None: the policy learned nothing)."""
        return None

    def check(self, wh: Warehouse) -> None:
        """Refuse a warehouse the policy cannot decide for (ValueError); by default every one is accepted."""
        return None

    def fleet_fit(self, humans: int, agvs: int) -> dict[str, object] | None:
        """How a fleet compares with the one a learned model was trained on (None: nothing learned)."""
        return None

    @abstractmethod
    def decide(self, state: EpochState) -> Decision:
        """Every worker's action this epoch (the one thing each policy must say)."""


class HoldPolicy(PolicyBase):
    """Test policy: no order is ever served; every worker holds (an AGV that may not hold charges)."""

    name = "hold"

    def decide(self, state: EpochState) -> Decision:
        return Decision({w.id: state.idle_action(i) for i, w in enumerate(state.workers)})


class GreedyNearestPolicy(PolicyBase):
    """Test policy: each order in arrival order goes to the feasible worker that drops it soonest.

    Singles only (one new order per worker per epoch); idle AGVs at or below 30 % charge.
    """

    name = "greedy"

    def __init__(self, charge_below: float = 30.0) -> None:
        self.charge_below = charge_below

    def decide(self, state: EpochState) -> Decision:
        actions: dict[str, Action] = {}
        taken: set[int] = set()
        singles: list[dict[int, int]] = []
        for opts in state.options:
            singles.append({int(opts.members[j, 0]): j for j in range(len(opts)) if opts.sizes[j] == 1})
        free = set(range(len(state.workers)))
        for oi in range(len(state.orders)):
            best: tuple[float, int] | None = None
            for wi in sorted(free):
                j = singles[wi].get(oi)
                if j is None:
                    continue
                m = float(state.options[wi].minutes[j])
                if best is None or m < best[0]:
                    best = (m, wi)
            if best is not None:
                wi = best[1]
                actions[state.workers[wi].id] = Action(ActionKind.ASSIGN, state.options[wi].batch(singles[wi][oi]))
                free.discard(wi)
                taken.add(oi)
        for i, w in enumerate(state.workers):
            if w.id not in actions:
                low = w.can_charge and w.battery <= self.charge_below
                actions[w.id] = CHARGE if low else state.idle_action(i)
        return Decision(actions)


def by_id(workers: Sequence[Worker]) -> dict[str, Worker]:
    return {w.id: w for w in workers}


def validate_decision(wh: Warehouse, state: EpochState, decision: Decision) -> dict[str, Action]:
    """Check a policy's answer against the domain and return the actions to apply.

    Every batch is re-planned by :func:`plan_route` (so the route applied is the domain's);
    an unknown worker, an order not offered or assigned twice, an infeasible batch, a
    charge for a human or a busy AGV, or a hold the battery rule does not allow raises
    :class:`InvalidDecision`. A worker without a decision gets its idle action (hold, or
    charge where hold is not allowed). Shared by the simulator and the service engine.
    """
    ids = {w.id for w in state.workers}
    unknown = set(decision.actions) - ids
    if unknown:
        raise InvalidDecision(f"epoch {state.epoch}: decisions for unknown workers {sorted(unknown)}")
    offered = {o.id for o in state.orders}
    used: set[str] = set()
    out: dict[str, Action] = {}
    for i, w in enumerate(state.workers):
        a = decision.actions.get(w.id) or state.idle_action(i)
        if a.kind is ActionKind.HOLD and not state.hold_ok[i]:
            at_charger = w.start[1] <= 1e-9 and wh.layout.to_charger[w.start[0]] == 0
            why = (
                "it stands idle at a charger"
                if at_charger
                else f"battery {w.battery:.2f} % would not reach a charger after one more epoch"
            )
            raise InvalidDecision(f"epoch {state.epoch}: worker {w.id} may not hold ({why}): charge")
        if a.kind is ActionKind.ASSIGN:
            if a.batch is None or not a.batch.orders:
                raise InvalidDecision(f"epoch {state.epoch}: worker {w.id}: assign without orders")
            for o in a.batch.orders:
                if o.id not in offered:
                    raise InvalidDecision(f"epoch {state.epoch}: order {o.id} is not offered this epoch")
                if o.id in used:
                    raise InvalidDecision(f"epoch {state.epoch}: order {o.id} assigned twice")
                used.add(o.id)
            planned = plan_route(wh, w, a.batch.orders, state.now)
            if planned is None:
                raise InvalidDecision(f"epoch {state.epoch}: infeasible batch for worker {w.id}")
            a = Action(ActionKind.ASSIGN, planned)
        elif a.kind is ActionKind.CHARGE and not w.can_charge:
            raise InvalidDecision(f"epoch {state.epoch}: worker {w.id} cannot charge now")
        out[w.id] = a
    return out
