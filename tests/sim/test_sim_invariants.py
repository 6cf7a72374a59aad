"""Property-based invariants over simulated days, for several policies and scenarios.

No order is assigned twice or moved between workers; load never exceeds capacity; every
assigned order is delivered by its deadline; AGV batteries never go below 0; AGVs never
take human-only orders; time and battery figures are never NaN.
"""

from __future__ import annotations

import math
from functools import cache

from hypothesis import given, settings
from hypothesis import strategies as st

from app.domain.dynamics import advance, apply_action
from app.domain.feasibility import remaining_route_minutes
from app.domain.model import ActionKind, WorkerKind
from app.domain.params import PRESETS
from app.domain.warehouse import Warehouse
from app.policies.base import Decision, EpochState
from app.policies.registry import make_policy
from sim_client.arrivals import OrderGenerator
from sim_client.fleet import generate_fleet
from sim_client.simulator import simulate_day, validate_decision

EPS = 1e-6
SCENARIOS = ["baseline", "human-only-40", "capacity-a3-h2", "speed-h0.5-a1", "workers-0h-10a", "delay-10"]
FAST_POLICIES = ["greedy", "hf-20", "rf-20", "hf-60", "rf-40"]


@cache
def warehouse(preset: str, horizon: float) -> Warehouse:
    return Warehouse.from_scenario(PRESETS[preset].replace(horizon_minutes=horizon))


class Recorder:
    """Wraps a policy and keeps every (state, decision) pair it was asked for."""

    def __init__(self, inner) -> None:
        self.inner = inner
        self.name = inner.name
        self.log: list[tuple[EpochState, Decision]] = []

    def decide(self, state: EpochState) -> Decision:
        d = self.inner.decide(state)
        self.log.append((state, d))
        return d


@st.composite
def days(draw, policies=FAST_POLICIES, horizons=(60.0, 120.0, 180.0)):
    preset = draw(st.sampled_from(SCENARIOS))
    wh = warehouse(preset, draw(st.sampled_from(horizons)))
    seed = draw(st.integers(0, 10**6))
    day = draw(st.integers(0, 50))
    epochs = OrderGenerator(wh.scenario, seed).day(day)
    fleet = generate_fleet(wh, seed, day)
    if draw(st.booleans()):  # stress the battery rules: every AGV starts with the least charge allowed
        fleet = [
            w.with_(battery=float(math.ceil(wh.battery_to_charger(w.node)))) if w.kind is WorkerKind.AGV else w
            for w in fleet
        ]
    return wh, draw(st.sampled_from(policies)), epochs, fleet


def check_log(wh: Warehouse, log: list[tuple[EpochState, Decision]]) -> int:
    """Check per-epoch invariants over a recorded day; returns the number of orders assigned."""
    owner: dict[str, str] = {}  # order id -> the worker it was assigned to
    gone: set[str] = set()  # orders that left a worker (delivered)
    prev_held: dict[str, set[str]] = {}
    assigned = 0
    for state, decision in log:
        assert math.isfinite(state.now)
        held_now: dict[str, set[str]] = {}
        everyone: list[str] = []
        for w in state.workers:
            ids = {o.id for o in w.pending + w.onboard}
            assert len(ids) == w.load, f"worker {w.id} holds an order twice"
            assert w.load <= w.capacity, f"worker {w.id} over capacity"
            assert math.isfinite(w.battery) and 0.0 <= w.battery <= 100.0, (w.id, w.battery)
            assert math.isfinite(w.to_next) and w.to_next >= 0
            if w.to_next > 0:
                assert w.next_node in {v for v, _ in wh.layout.neighbours(w.node)}
            if w.kind is WorkerKind.AGV:
                assert not any(o.human_only for o in w.pending + w.onboard), f"AGV {w.id} holds a human-only order"
            else:
                assert w.battery == 100.0
            for oid in ids:
                assert owner.get(oid) == w.id, f"order {oid} is with {w.id} but was assigned to {owner.get(oid)}"
                assert oid not in gone, f"order {oid} came back"
                assert now_deadline_ok(state, w, oid)
            for oid in prev_held.get(w.id, set()) - ids:
                gone.add(oid)
            held_now[w.id] = ids
            everyone += ids
        assert len(everyone) == len(set(everyone)), "an order is with two workers"
        offered = {o.id for o in state.orders}
        in_decision: set[str] = set()
        for w in state.workers:
            a = decision.actions.get(w.id)
            if a is None or a.kind is not ActionKind.ASSIGN:
                continue
            for o in a.batch.orders:
                assert o.id in offered and o.id not in owner and o.id not in in_decision
                assert not (w.kind is WorkerKind.AGV and o.human_only)
                in_decision.add(o.id)
                owner[o.id] = w.id
                assigned += 1
            assert w.load + a.batch.size <= w.capacity
        # the epoch's new orders now belong to their worker's holdings for the next state
        for w in state.workers:
            prev_held[w.id] = held_now[w.id] | {oid for oid in in_decision if owner[oid] == w.id}
    return assigned


def now_deadline_ok(state: EpochState, w, oid: str) -> bool:
    """An order a worker holds can still be dropped by its deadline on the worker's current plan."""
    deadline = next(o.deadline for o in w.pending + w.onboard if o.id == oid)
    return state.now + remaining_route_minutes(state.warehouse, w) <= deadline + EPS


def check_result(r, n_seen: int, assigned: int) -> None:
    assert r.seen == n_seen
    assert r.accepted == assigned
    assert r.late == 0
    assert r.filled == r.accepted, "an accepted order was never delivered"
    assert r.filled_humans + r.filled_agvs == r.filled
    assert r.min_agv_battery >= 0.0
    for k, v in r.to_dict().items():
        assert isinstance(v, (int, float)) and math.isfinite(v), k
    assert 0.0 <= r.mean_delivery_minutes <= 20.0


@settings(max_examples=40, deadline=None)
@given(days())
def test_simulated_days_keep_the_invariants(case) -> None:
    """Days under greedy and HF/RF policies keep every order-ownership, capacity, deadline and battery invariant."""
    wh, name, epochs, fleet = case
    rec = Recorder(make_policy(name))
    r = simulate_day(wh, rec, epochs, fleet)
    assert len(rec.log) == wh.scenario.epochs
    assigned = check_log(wh, rec.log)
    check_result(r, sum(len(e) for e in epochs), assigned)
    if wh.scenario.agvs == 0:
        assert r.filled_agvs == 0
    if wh.scenario.humans == 0:
        assert r.filled_humans == 0


@settings(max_examples=3, deadline=None)
@given(days(policies=["myopic-ilp"], horizons=(60.0,)))
def test_myopic_ilp_days_keep_the_invariants(case) -> None:
    """Days under the Myopic-ILP keep the same invariants."""
    wh, name, epochs, fleet = case
    rec = Recorder(make_policy(name))
    r = simulate_day(wh, rec, epochs, fleet)
    check_result(r, sum(len(e) for e in epochs), check_log(wh, rec.log))


@settings(max_examples=20, deadline=None)
@given(days(policies=["greedy", "hf-20", "rf-20"]))
def test_stepping_through_advance_by_hand(case) -> None:
    """Replaying a day step by step: batteries stay >= 0 even inside an epoch, AGVs keep their reserve, drops are on
    time."""
    wh, name, epochs, fleet = case
    sc = wh.scenario
    dt = sc.epoch_minutes
    policy = make_policy(name)
    workers = list(fleet)
    filled = 0
    for e in range(sc.epochs):
        now = e * dt
        state = EpochState(wh, e, now, tuple(workers), tuple(epochs[e]))
        actions = validate_decision(wh, state, policy.decide(state))
        nxt = []
        for w in workers:
            planned = apply_action(wh, w, actions[w.id])
            step = advance(wh, planned, now, dt)
            for o, at in step.delivered:
                assert at <= o.deadline + 1e-9, (o, at)
                assert o.arrival <= at
                filled += 1
            for _o, at in step.picked:
                assert now - EPS <= at <= now + dt + EPS
            out = step.worker
            assert math.isfinite(out.battery)
            if w.kind is WorkerKind.AGV:
                # lowest point of the epoch: just before charging starts (or at its end if it never charges)
                lowest = planned.battery - sc.battery_drain * (dt - step.charge_minutes)
                assert lowest >= -EPS, (w.id, planned.battery, lowest)
                assert out.battery >= 0.0
                assert reserve_ok(wh, out), (out, wh.battery_to_charger(out.node))
            nxt.append(out)
        workers = nxt
    # drain phase: finish the routes held at the horizon
    t = sc.epochs * dt
    for _ in range(20):
        if all(w.idle for w in workers):
            break
        nxt = []
        for w in workers:
            step = advance(wh, w.with_(charging=False), t, dt)
            for o, at in step.delivered:
                assert at <= o.deadline + 1e-9
                filled += 1
            nxt.append(step.worker)
        workers, t = nxt, t + dt
    assert all(w.idle for w in workers)
    r = simulate_day(wh, make_policy(name), epochs, fleet)
    assert r.filled == filled  # the simulator agrees with its own parts


def reserve_ok(wh: Warehouse, w) -> bool:
    """An AGV's battery covers the rest of its plan and the trip on to a charger."""
    sc = wh.scenario
    em = wh.edge_minutes[WorkerKind.AGV]
    start, offset = w.start
    if w.idle:
        need_minutes = offset + float(wh.to_charger_minutes[WorkerKind.AGV][start])
    else:
        need_minutes = remaining_route_minutes(wh, w) + float(wh.layout.to_charger[wh.dropoff]) * em
    return w.battery >= sc.battery_drain * need_minutes - EPS
