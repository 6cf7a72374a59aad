"""The day simulator: trivial policies, decision validation and same-seed determinism."""

from __future__ import annotations

import dataclasses
import math

import pytest

from app.domain.dynamics import InvalidDecision
from app.domain.feasibility import plan_route
from app.domain.model import CHARGE, HOLD, Action, ActionKind, Batch, Order, Worker, WorkerKind
from app.domain.params import BASELINE
from app.domain.warehouse import Warehouse
from app.policies.base import Decision, EpochState, HoldPolicy
from app.policies.registry import make_policy
from sim_client.arrivals import OrderGenerator
from sim_client.fleet import generate_fleet
from sim_client.simulator import DayResult, simulate_day, validate_decision

SC = BASELINE.replace(horizon_minutes=120.0)
WH = Warehouse.from_scenario(SC)
TIMING_FIELDS = {"wall_s", "decide_ms_median", "decide_ms_p99"}


def _day(seed: int = 1, day: int = 0):
    return OrderGenerator(SC, seed).day(day), generate_fleet(WH, seed, day)


def _comparable(r: DayResult) -> dict:
    return {k: v for k, v in r.to_dict().items() if k not in TIMING_FIELDS}


class Scripted:
    """A policy that answers epoch 0 with the given actions built from the state, then holds (or charges where hold is
    not allowed)."""

    name = "scripted"

    def __init__(self, build) -> None:
        self.build = build

    def decide(self, state: EpochState) -> Decision:
        if state.epoch == 0:
            return Decision(self.build(state))
        return Decision({w.id: state.idle_action(i) for i, w in enumerate(state.workers)})


FLEET = [
    Worker("h0", WorkerKind.HUMAN, 2, 11),
    Worker("h1", WorkerKind.HUMAN, 2, 12),
    Worker("a0", WorkerKind.AGV, 2, 13, battery=90.0),
]
ORDERS = [
    Order("near", 21, 0.0, 15.0),
    Order("far", 99, 0.0, 15.0),  # 18+ minutes from anyone: infeasible
    Order("ho", 22, 0.0, 15.0, human_only=True),
    Order("x", 31, 0.0, 15.0),
    Order("y", 41, 0.0, 15.0),
]
EPOCHS = [ORDERS, [], []]


def _assign(*orders: Order) -> Action:
    return Action(ActionKind.ASSIGN, Batch(tuple(orders), tuple(orders), 0.0))


def test_hold_policy_fills_nothing() -> None:
    """With the hold policy every order is seen and lost: nothing accepted or filled."""
    epochs, fleet = _day()
    r = simulate_day(WH, HoldPolicy(), epochs, fleet)
    assert r.seen == sum(len(e) for e in epochs) > 0
    assert r.accepted == r.filled == r.filled_humans == r.filled_agvs == r.late == 0
    assert r.on_board_at_end == 0 and r.mean_delivery_minutes == 0.0


def test_greedy_day_fills_what_it_accepts() -> None:
    """A greedy day accepts orders and delivers every accepted one by its deadline, finishing after the horizon."""
    epochs, fleet = _day()
    r = simulate_day(WH, make_policy("greedy"), epochs, fleet)
    assert 0 < r.accepted <= r.seen
    assert r.filled == r.accepted and r.late == 0
    assert r.filled_humans + r.filled_agvs == r.filled
    assert 0 < r.mean_delivery_minutes <= SC.max_delay
    assert r.min_agv_battery >= 0


@pytest.mark.parametrize(
    ("build", "needle"),
    [
        (lambda s: {"h0": _assign(ORDERS[1])}, "infeasible batch for worker h0"),
        (lambda s: {"a0": _assign(ORDERS[2])}, "infeasible batch for worker a0"),
        (lambda s: {"h0": _assign(ORDERS[0]), "h1": _assign(ORDERS[0])}, "order near assigned twice"),
        (lambda s: {"h0": _assign(ORDERS[0], ORDERS[0])}, "order near assigned twice"),
        (lambda s: {"h0": _assign(ORDERS[0], ORDERS[3], ORDERS[4])}, "infeasible batch for worker h0"),
        (lambda s: {"h0": _assign(Order("ghost", 21, 0.0, 15.0))}, "order ghost is not offered"),
        (lambda s: {"h0": CHARGE}, "worker h0 cannot charge"),
        (lambda s: {"zz": HOLD}, "unknown workers"),
    ],
)
def test_invalid_decisions_raise(build, needle: str) -> None:
    """An infeasible batch, a doubly assigned order, an order not offered, a human charging or an unknown worker
    raise."""
    with pytest.raises(InvalidDecision, match=needle):
        simulate_day(WH, Scripted(build), EPOCHS, FLEET)


def test_order_assigned_in_two_epochs_raises() -> None:
    """Offering an already-assigned order again and assigning it to another worker is rejected (not offered)."""

    class Again:
        name = "again"

        def decide(self, state: EpochState) -> Decision:
            if state.epoch == 0:
                return Decision({"h0": _assign(ORDERS[0])})
            return Decision({"h1": _assign(ORDERS[0])})

    with pytest.raises(InvalidDecision, match="not offered"):
        simulate_day(WH, Again(), EPOCHS, FLEET)


def test_validate_decision_replans_the_route() -> None:
    """A policy's own route and minutes are replaced by the domain's plan for the same orders."""
    state = EpochState(WH, 0, 0.0, tuple(FLEET), tuple(ORDERS))
    bogus = Action(ActionKind.ASSIGN, Batch((ORDERS[3], ORDERS[0]), (ORDERS[3], ORDERS[0]), -1.0))
    actions = validate_decision(WH, state, Decision({"h0": bogus}))
    expected = plan_route(WH, FLEET[0], (ORDERS[3], ORDERS[0]), 0.0)
    assert actions["h0"].batch == expected
    assert actions["h0"].batch.route_minutes > 0
    assert actions["h1"] is HOLD and actions["a0"] is HOLD  # missing workers hold


def test_charge_is_valid_for_an_idle_agv() -> None:
    """An idle AGV may charge; once it stands at the charger it keeps charging (no hold there), each a counted
    decision."""
    r = simulate_day(WH, Scripted(lambda s: {"a0": CHARGE}), EPOCHS, FLEET)
    assert r.mean_agvs_charging == pytest.approx(1.0)  # charging in every epoch: told at epoch 0, at the charger after
    assert r.charge_decisions == 3


@pytest.mark.parametrize("policy", ["greedy", "hf-20", "rf-40"])
def test_same_seed_same_result(policy: str) -> None:
    """The same seed gives an identical DayResult (timing fields aside); another seed does not."""
    a = simulate_day(WH, make_policy(policy), *_day(5, 2), day=2)
    b = simulate_day(WH, make_policy(policy), *_day(5, 2), day=2)
    c = simulate_day(WH, make_policy(policy), *_day(6, 2), day=2)
    assert _comparable(a) == _comparable(b)
    assert _comparable(a) != _comparable(c)
    assert a.day == 2


def test_day_result_fields_are_finite() -> None:
    """Every figure of a DayResult is a finite number and to_dict lists them all."""
    r = simulate_day(WH, make_policy("hf-20"), *_day(3))
    d = r.to_dict()
    assert set(d) == {f.name for f in dataclasses.fields(DayResult)}
    assert all(isinstance(v, (int, float)) and math.isfinite(v) for v in d.values())
    assert 0 <= r.mean_agv_battery <= 100


def test_on_epoch_callback_and_short_epoch_list() -> None:
    """The simulator runs min(len(epochs), scenario epochs) epochs and calls on_epoch for each."""
    seen: list[int] = []
    r = simulate_day(WH, HoldPolicy(), EPOCHS, FLEET, on_epoch=seen.append)
    assert seen == [0, 1, 2]
    assert r.seen == len(ORDERS)
