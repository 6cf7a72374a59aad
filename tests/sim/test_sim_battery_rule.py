"""The battery rule across policies, the ILP, validation, the simulator and the engine (no hidden moves)."""

from __future__ import annotations

import numpy as np
import pytest

from app.domain.dynamics import InvalidDecision, advance
from app.domain.feasibility import hold_allowed
from app.domain.model import CHARGE, HOLD, ActionKind, Order, Worker, WorkerKind
from app.domain.params import BASELINE
from app.domain.warehouse import Warehouse
from app.engine.config import build_config
from app.engine.core import EpochInput, OrderIn, PolicyBox, Telemetry, WarehouseEngine
from app.policies.base import Decision, EpochState, validate_decision
from app.policies.ilp import WorkerChoices, greedy_assignment, solve_assignment
from app.policies.registry import make_policy
from sim_client.arrivals import OrderGenerator
from sim_client.fleet import generate_fleet
from sim_client.simulator import simulate_day

SC = BASELINE.replace(horizon_minutes=120.0)
WH = Warehouse.from_scenario(SC)
LOW = Worker("a0", WorkerKind.AGV, 2, 26, battery=2.0)  # 2.5 min from charger 9: may not hold (needs 3.75 %)
FLEET = (Worker("h0", WorkerKind.HUMAN, 2, 11), LOW, Worker("a1", WorkerKind.AGV, 2, 13, battery=90.0))


def test_ilp_with_hold_not_allowed_picks_a_batch_or_charges() -> None:
    """A worker that may not hold takes its best batch or charges, even when charge scores below hold or a batch scores
    0."""
    # charge below hold: with hold allowed the worker holds, without it it charges
    wc = WorkerChoices([], np.zeros(0), hold_score=0.0, charge_score=-1.0, hold_allowed=True)
    assert solve_assignment([wc]).choices == [("hold", -1)]
    wc = WorkerChoices([], np.zeros(0), hold_score=0.0, charge_score=-1.0, hold_allowed=False)
    res = solve_assignment([wc])
    assert res.choices == [("charge", -1)] and res.objective == -1.0
    assert greedy_assignment([wc])[0] == [("charge", -1)]
    # a batch beats charge: taken; two workers competing for one order: the other charges
    a = WorkerChoices([[0]], np.array([5.0]), 0.0, -1.0, hold_allowed=False)
    b = WorkerChoices([[0]], np.array([4.0]), 0.0, -1.0, hold_allowed=False)
    res = solve_assignment([a, b])
    assert res.choices == [("assign", 0), ("charge", -1)] and res.objective == pytest.approx(4.0)
    assert greedy_assignment([a, b]) == ([("assign", 0), ("charge", -1)], pytest.approx(4.0))
    # a batch scoring below charge is never chosen over charging
    c = WorkerChoices([[0]], np.array([-3.0]), 0.0, -1.0, hold_allowed=False)
    assert solve_assignment([c]).choices == [("charge", -1)]
    with pytest.raises(ValueError, match="must be allowed to charge"):
        WorkerChoices([], np.zeros(0), hold_allowed=False)


@pytest.mark.parametrize("policy", ["myopic-ilp", "hf-20", "rf-20", "hf-60", "greedy", "hold", "neuradp"])
def test_every_policy_charges_an_agv_that_may_not_hold(policy: str) -> None:
    """With no order it can take, an idle AGV that may not hold is told to charge by every policy."""
    assert not hold_allowed(WH, LOW)
    far = Order("far", 99, 0.0, 15.0)  # out of reach for everyone
    wh = Warehouse.from_scenario(BASELINE)  # the shipped NeurADP model is for the full-day baseline
    state = EpochState(wh, 0, 0.0, FLEET, (far,))
    actions = validate_decision(wh, state, make_policy(policy).decide(state))
    assert actions["a0"].kind is ActionKind.CHARGE
    assert actions["h0"].kind is ActionKind.HOLD


def test_validate_decision_rejects_an_infeasible_hold() -> None:
    """An explicit hold for an AGV that may not hold is invalid; a missing decision for it becomes charge."""
    state = EpochState(WH, 0, 0.0, FLEET, ())
    with pytest.raises(InvalidDecision, match="a0 may not hold"):
        validate_decision(WH, state, Decision({"a0": HOLD}))
    assert validate_decision(WH, state, Decision({}))["a0"] is CHARGE
    assert validate_decision(WH, state, Decision({"a1": HOLD}))["a1"] is HOLD


@pytest.mark.parametrize("policy", ["hf-20", "rf-40", "greedy", "myopic-ilp"])
def test_days_starting_at_the_least_charge_never_run_flat(policy: str) -> None:
    """Every AGV starting with just enough charge to reach a charger: no battery below 0, and every charge is a
    decision."""
    epochs = OrderGenerator(SC, 3).day(0)
    fleet = [
        w.with_(battery=WH.battery_to_charger(w.node)) if w.kind is WorkerKind.AGV else w
        for w in generate_fleet(WH, 3, 0)
    ]
    r = simulate_day(WH, make_policy(policy), epochs, fleet)
    assert r.min_agv_battery >= 0.0
    assert r.charge_decisions >= SC.agvs  # each AGV had to be told to charge at epoch 0
    assert r.late == 0 and r.filled == r.accepted


def _engine(*, human: bool = True, battery: float = 2.0) -> WarehouseEngine:
    fleet = [{"id": "h0", "kind": "human", "node": 11}] if human else []
    fleet.append({"id": "a0", "kind": "agv", "node": 26, "battery": battery})
    cfg = build_config({"id": "w", "layout": "grid-10x10", "fleet": fleet, "policy": {"name": "hf-20"}})
    return WarehouseEngine(cfg, PolicyBox(make_policy("hf-20")))


def test_engine_answer_says_charge_with_the_charger() -> None:
    """The service's answer names the charge and the charger for an AGV that may not hold; it is not flagged short."""
    res = _engine().step(EpochInput(0, 0.0))
    dec = {d["worker_id"]: d for d in res.response["decisions"]}
    assert dec["a0"]["action"] == "charge" and dec["a0"]["charger"] == 9
    assert not dec["a0"]["battery_short"]


def test_engine_flags_a_reported_battery_below_the_rule() -> None:
    """A busy AGV reported with too little battery keeps its route, takes no new order and is flagged battery_short."""
    eng = _engine(human=False, battery=60.0)
    res = eng.step(EpochInput(0, 0.0, orders=(OrderIn("o1", 21),)))
    assert res.response["decisions"][0]["action"] == "assign"
    eng.state = res.state
    pos = advance(WH, res.state.workers[0], 0.0, 5.0).worker  # where the plan puts it at minute 5
    assert not pos.idle
    tel = Telemetry("a0", pos.node, pos.next_node if pos.to_next > 0 else None, pos.to_next, battery=0.1)
    res = eng.step(EpochInput(1, 5.0, orders=(OrderIn("o2", 11),), workers=(tel,)))
    dec = res.response["decisions"][0]
    assert dec["battery_short"] and dec["action"] == "hold" and dec["dropoff_eta"] is not None
    assert res.response["unassigned_order_ids"] == ["o2"]
    # an idle AGV reported unable to reach a charger: told to charge, flagged
    res = _engine().step(EpochInput(0, 0.0, workers=(Telemetry("a0", 26, battery=0.5),)))
    dec = {d["worker_id"]: d for d in res.response["decisions"]}
    assert dec["a0"]["action"] == "charge" and dec["a0"]["battery_short"]
