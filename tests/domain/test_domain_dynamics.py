"""Movement, pick-up, drop-off and battery drain/charge of ``advance``/``apply_action`` (no hidden moves)."""

from __future__ import annotations

import math

import pytest
from hypothesis import assume, given, settings
from hypothesis import strategies as st

from app.domain.dynamics import InvalidDecision, advance, apply_action, pick_order, walk
from app.domain.feasibility import EpochOrders, enumerate_batches, hold_allowed, remaining_route_minutes
from app.domain.model import CHARGE, HOLD, Action, ActionKind, Batch, Order, Worker, WorkerKind
from app.domain.params import BASELINE
from app.domain.warehouse import Warehouse

WH = Warehouse.from_scenario(BASELINE)
WH_SLOW_AGV = Warehouse.from_scenario(BASELINE.replace(agv_edge_minutes=1.0))
WH_DROPS = Warehouse.from_scenario(BASELINE.replace(layout="grid-20x20"))  # three drop-offs
SHELVES = WH.layout.shelf_nodes
#: the same warehouses under the authors' semantics (pick_all_at_node, next_edge_at_boundary)
AUTHORS_OF = {
    id(w): Warehouse.from_scenario(w.scenario.replace(semantics="authors")) for w in (WH, WH_SLOW_AGV, WH_DROPS)
}


def _order(oid: str, node: int, now: float = 0.0, delay: float = 15.0) -> Order:
    return Order(oid, node, now, now + delay)


def _assign(
    wh: Warehouse, worker: Worker, orders: list[Order], now: float, *, hypothesis: bool = True
) -> tuple[Worker, Batch]:
    opts = enumerate_batches(wh, worker, EpochOrders.of(orders), now)
    want = tuple(range(len(orders)))
    sets = opts.order_sets()
    if hypothesis:
        assume(want in sets)
    j = sets.index(want)
    b = opts.batch(j)
    return apply_action(wh, worker, Action(ActionKind.ASSIGN, b)), b


def _run_until_idle(wh: Warehouse, worker: Worker, now: float, dt: float, limit: int = 1000):
    picked, delivered, batteries = [], [], []
    t = now
    for _ in range(limit):
        if worker.idle:
            break
        step = advance(wh, worker, t, dt)
        picked += step.picked
        delivered += step.delivered
        worker = step.worker
        batteries.append(worker.battery)
        t += dt
    return worker, picked, delivered, batteries


# ---------------------------------------------------------------- properties
@st.composite
def busy_workers(draw):
    wh = draw(st.sampled_from([WH, WH_SLOW_AGV, WH_DROPS]))
    kind = draw(st.sampled_from([WorkerKind.HUMAN, WorkerKind.AGV]))
    cap = draw(st.integers(1, 3))
    node = draw(st.integers(0, wh.layout.n - 1))
    nxt, rem = -1, 0.0
    if draw(st.booleans()):
        nxt = draw(st.sampled_from([v for v, _ in wh.layout.neighbours(node)]))
        rem = draw(st.sampled_from([0.125, 0.25, wh.edge_minutes[kind]]))
    now = draw(st.integers(0, 280)) * 5.0
    battery = float(draw(st.integers(40, 100))) if kind is WorkerKind.AGV else 100.0
    w = Worker("w", kind, cap, node, battery=battery, next_node=nxt, to_next=rem)
    orders = [
        _order(f"o{i}", draw(st.sampled_from(wh.layout.shelf_nodes)), now, delay=40.0)
        for i in range(draw(st.integers(1, cap)))
    ]
    return wh, w, orders, now


@settings(max_examples=80, deadline=None)
@given(busy_workers(), st.sampled_from([5.0, 1.0, 0.3, 2.5]))
def test_following_a_plan_delivers_at_the_planned_minute(case, dt) -> None:
    """A worker that follows its batch picks every order (in route order unless it picks orders at nodes it passes) and
    drops all at exactly now + route_minutes, at the drop-off nearest its last pick-up."""
    wh, w, orders, now = case
    planned, batch = _assign(wh, w, orders, now)
    end, picked, delivered, batteries = _run_until_idle(wh, planned, now, dt)
    assert end.idle
    assert sorted(o.id for o, _ in picked) == sorted(o.id for o in orders)
    if not wh.scenario.semantics.pick_all_at_node:
        assert [o.id for o, _ in picked] == [o.id for o in batch.route]  # picked in route order
    assert sorted(o.id for o, _ in delivered) == sorted(o.id for o in orders)
    for _, at in delivered:
        assert at == pytest.approx(now + batch.route_minutes, abs=1e-6)
    assert (
        end.node == wh.dropoff_for(batch.route[-1].node) and end.to_next == 0.0
    )  # the drop-off nearest the last pick-up
    if w.kind is WorkerKind.AGV:
        assert all(b >= 0.0 and math.isfinite(b) for b in batteries)
    else:
        assert all(b == 100.0 for b in batteries)


@settings(max_examples=80, deadline=None)
@given(busy_workers(), st.sampled_from([0.25, 0.5, 1.3, 2.0, 4.75]), st.sampled_from([0.25, 1.0, 3.7, 5.0]))
def test_advance_composes(case, a, b) -> None:
    """Advancing a then b minutes ends in the same state, picks and drops as advancing a + b at once."""
    wh, w, orders, now = case
    w = w.with_(battery=100.0)  # plenty of charge
    planned, _ = _assign(wh, w, orders, now)
    one = advance(wh, planned, now, a + b)
    first = advance(wh, planned, now, a)
    second = advance(wh, first.worker, now + a, b)
    x, y = one.worker, second.worker
    assert (x.node, x.next_node) == (y.node, y.next_node)
    assert x.to_next == pytest.approx(y.to_next, abs=1e-9)
    assert x.pending == y.pending and x.onboard == y.onboard
    assert x.battery == pytest.approx(y.battery, abs=1e-9)
    assert [o.id for o, _ in one.picked] == [o.id for o, _ in first.picked + second.picked]
    assert [t for _, t in one.picked] == pytest.approx([t for _, t in first.picked + second.picked])
    assert [o.id for o, _ in one.delivered] == [o.id for o, _ in first.delivered + second.delivered]
    assert one.travel_minutes == pytest.approx(first.travel_minutes + second.travel_minutes)


@settings(max_examples=60, deadline=None)
@given(
    st.sampled_from(SHELVES + (0, 9, 90, 95)),
    st.floats(0.0, 100.0, allow_nan=False),
    st.integers(1, 40),
    st.sampled_from([HOLD, CHARGE]),
)
def test_idle_agv_battery_never_negative(node, battery, epochs, action) -> None:
    """An idle AGV that starts able to reach a charger and follows the battery rule never drops below 0."""
    need = WH.battery_to_charger(node)
    w = Worker("a", WorkerKind.AGV, 2, node, battery=max(battery, need))
    now = 0.0
    for _ in range(epochs):
        w = apply_action(WH, w, action if hold_allowed(WH, w) else CHARGE)
        step = advance(WH, w, now, 5.0)
        w = step.worker
        assert 0.0 <= w.battery <= 100.0 and math.isfinite(w.battery)
        assert math.isfinite(w.to_next) and w.to_next >= 0
        if not w.charging:
            # an idle AGV not heading to a charger always keeps enough to reach one
            assert w.battery >= WH.battery_to_charger(w.node) - 1e-9
        now += 5.0


# ---------------------------------------------------------------- examples
def test_idle_human_stays_put() -> None:
    """An idle human holding stays where it is and nothing changes."""
    w = Worker("h", WorkerKind.HUMAN, 2, 55)
    step = advance(WH, apply_action(WH, w, HOLD), 0.0, 5.0)
    assert step.worker == w
    assert step.travel_minutes == 0.0 and not step.picked and not step.delivered


def test_idle_agv_drains_half_a_percent_per_minute() -> None:
    """An idle AGV with plenty of charge stays put and loses 0.5 % per minute."""
    w = Worker("a", WorkerKind.AGV, 2, 55, battery=80.0)
    step = advance(WH, w, 0.0, 5.0)
    assert step.worker.node == 55
    assert step.worker.battery == pytest.approx(77.5)
    assert step.charge_minutes == 0.0


def test_charge_mission_travels_then_charges_at_five_percent() -> None:
    """A charging AGV one hop from its charger drains on the way, then charges 5 %/min for the rest of the epoch."""
    w = apply_action(WH, Worker("a", WorkerKind.AGV, 2, 19, battery=50.0), CHARGE)
    assert w.charging
    step = advance(WH, w, 0.0, 5.0)
    assert step.worker.node == 9
    assert step.charge_minutes == pytest.approx(4.5)
    assert step.worker.battery == pytest.approx(50.0 - 0.5 * 0.5 + 5.0 * 4.5)
    assert step.worker.charging
    # charging is capped at 100 %
    full = advance(WH, step.worker.with_(battery=95.0), 5.0, 5.0)
    assert full.worker.battery == 100.0


def test_charge_mission_longer_than_an_epoch() -> None:
    """An AGV far from a charger ends the epoch on the way there, having only drained."""
    wh = WH_SLOW_AGV  # 1 min per edge: node 55 is 9 minutes from either charger
    w = apply_action(wh, Worker("a", WorkerKind.AGV, 2, 55, battery=50.0), CHARGE)
    step = advance(wh, w, 0.0, 5.0)
    assert step.charge_minutes == 0.0
    assert step.worker.battery == pytest.approx(47.5)
    assert step.worker.charging
    assert wh.layout.to_charger[step.worker.start[0]] == 4


def test_hold_ends_a_charge_mission() -> None:
    """Holding an AGV that was charging ends its charge mission."""
    w = Worker("a", WorkerKind.AGV, 2, 9, battery=50.0, charging=True)
    assert not apply_action(WH, w, HOLD).charging
    step = advance(WH, apply_action(WH, w, HOLD), 0.0, 5.0)
    assert step.worker.battery == pytest.approx(47.5)


def test_no_hidden_charge_the_decision_must_say_charge() -> None:
    """An idle AGV low on battery does not head for a charger on its own: hold is refused, and charge gets it there."""
    node = 26  # 5 hops (2.5 min) from charger 9: needs 1.25 %
    assert WH.battery_to_charger(node) == pytest.approx(1.25)
    w = Worker("a", WorkerKind.AGV, 2, node, battery=2.0)
    step = advance(WH, w, 0.0, 5.0)
    assert step.worker.node == node and not step.worker.charging  # it stays: the floor moves only as told
    assert not hold_allowed(WH, w)
    step = advance(WH, apply_action(WH, w, CHARGE), 0.0, 5.0)
    assert step.worker.node == 9
    assert step.worker.battery == pytest.approx(2.0 - 0.5 * 2.5 + 5.0 * 2.5)


def test_mid_edge_worker_keeps_travelling() -> None:
    """A worker between nodes cannot turn back: it finishes the edge first, or stays on it if dt is shorter."""
    w = Worker("h", WorkerKind.HUMAN, 2, 1, next_node=2, to_next=0.3, pending=(_order("o", 12),))
    short = advance(WH, w, 0.0, 0.2)
    assert (short.worker.node, short.worker.next_node) == (1, 2)
    assert short.worker.to_next == pytest.approx(0.1)
    long = advance(WH, w, 0.0, 0.55)
    assert (long.worker.node, long.worker.next_node) == (2, 12)
    assert long.worker.to_next == pytest.approx(0.25)


def test_pick_at_current_node_and_drop_off() -> None:
    """An order at the worker's own node is picked at once; all on board are dropped together at the drop-off."""
    a, b = _order("a", 10), _order("b", 10)
    w = Worker("h", WorkerKind.HUMAN, 2, 10, pending=(a, b))
    step = advance(WH, w, 0.0, 5.0)
    assert [(o.id, t) for o, t in step.picked] == [("a", 0.0), ("b", 0.0)]
    assert [(o.id, t) for o, t in step.delivered] == [("a", 0.5), ("b", 0.5)]
    assert step.worker.idle and step.worker.node == 0
    # passing the drop-off with a pick-up still pending drops nothing
    c = _order("c", 11)
    w2 = Worker("h", WorkerKind.HUMAN, 2, 10, pending=(c,), onboard=(a,))
    s2 = advance(WH, w2, 0.0, 0.6)  # 10 -> 0 at 0.5, on its way to 1
    assert not s2.delivered and s2.worker.onboard == (a,)


def test_apply_action_rejects_impossible_actions() -> None:
    """Charge for a human or a busy AGV and an assign without orders raise InvalidDecision."""
    with pytest.raises(InvalidDecision, match="only AGVs charge"):
        apply_action(WH, Worker("h", WorkerKind.HUMAN, 2, 1), CHARGE)
    with pytest.raises(InvalidDecision, match="cannot charge"):
        apply_action(WH, Worker("a", WorkerKind.AGV, 2, 1, pending=(_order("o", 11),)), CHARGE)
    with pytest.raises(InvalidDecision, match="without orders"):
        apply_action(WH, Worker("h", WorkerKind.HUMAN, 2, 1), Action(ActionKind.ASSIGN, None))


def test_assign_replaces_route_and_ends_charging() -> None:
    """Assigning a batch sets the pending route to the batch's route and ends a charge mission."""
    w = Worker("a", WorkerKind.AGV, 2, 19, battery=90.0, charging=True)
    planned, batch = _assign(WH, w, [_order("o", 18)], 0.0, hypothesis=False)
    assert planned.pending == batch.route and not planned.charging
    assert remaining_route_minutes(WH, planned) == batch.route_minutes


def test_tiny_to_next_is_planned_and_moved_alike() -> None:
    """A worker a hair's breadth from its next node is planned and moved from the same place."""
    from app.domain.feasibility import plan_route

    w = Worker("h", WorkerKind.HUMAN, 2, 11, next_node=1, to_next=1e-12)
    batch = plan_route(WH, w, [_order("o", 12)], 0.0)
    step = advance(WH, w.with_(pending=batch.route), 0.0, 5.0)
    assert [t for _, t in step.delivered] == [pytest.approx(batch.route_minutes, abs=1e-6)]


def test_worker_with_equals_dataclasses_replace_and_refuses_unknown_fields() -> None:
    """``Worker.with_`` gives what ``dataclasses.replace`` gives (equal, same hash) for any changed fields, and an
    unknown field is a TypeError."""
    import dataclasses

    w = Worker("a1", WorkerKind.AGV, 2, 5, 80.0, 6, 0.25, (_order("o1", 7),), (_order("o2", 8),), False)
    for changes in (
        {},
        {"node": 6, "next_node": -1, "to_next": 0.0},
        {"pending": (), "onboard": (), "charging": True, "battery": 12.5},
    ):
        a, b = w.with_(**changes), dataclasses.replace(w, **changes)  # type: ignore[arg-type]
        assert a == b and hash(a) == hash(b) and repr(a) == repr(b)
    assert w.with_(node=1) is not w and w.node == 5
    with pytest.raises(TypeError, match="no field 'nod'"):
        w.with_(nod=1)


# ---------------------------------------------------------------- shortcuts against walk
def _walk_pick_order(wh: Warehouse, worker: Worker) -> tuple[Order, ...]:
    """pick_order's reference: walk the route with no time limit until the listed order is the pick order."""
    route = worker.pending
    if len(route) < 2 or not wh.scenario.semantics.pick_all_at_node:
        return route
    for _ in range(len(route)):
        args = (worker.kind, worker.node, worker.next_node, worker.to_next, [o.node for o in route])
        w = walk(wh, *args, bool(worker.onboard), False, worker.battery, float("inf"))
        picked = tuple(route[i] for i, _ in w.picked) + tuple(route[i] for i in w.left)
        if picked == route:
            break
        route = picked
    return route


@settings(max_examples=150, deadline=None)
@given(busy_workers(), st.lists(st.integers(0, 10**6), min_size=1, max_size=3), st.booleans())
def test_pick_order_is_the_order_walk_picks(case, picks, authors) -> None:
    """pick_order (the nodes visited, no walk) lists the orders exactly as walk picks them, repeated stops too,
    under the project's and the authors' semantics."""
    wh, w, _, now = case
    if authors:
        wh = AUTHORS_OF[id(wh)]
    shelves = wh.layout.shelf_nodes
    nodes = [shelves[p % len(shelves)] for p in picks]
    nodes += nodes[: len(picks) - 1]  # stops listed twice: picked together at the first visit
    route = tuple(_order(f"p{i}", n, now, 40.0) for i, n in enumerate(nodes))
    planned = w.with_(pending=route, capacity=len(route))
    assert pick_order(wh, planned) == _walk_pick_order(wh, planned)


@settings(max_examples=100, deadline=None)
@given(
    st.sampled_from([WH, WH_SLOW_AGV, WH_DROPS, *AUTHORS_OF.values()]),
    st.sampled_from([WorkerKind.HUMAN, WorkerKind.AGV]),
    st.integers(0, 399),
    st.floats(0.0, 100.0),
    st.sampled_from([0.0, 1e-10]),
    st.sampled_from([5.0, 1.0, 0.3]),
)
def test_advance_of_an_idle_worker_is_walks_step(wh, kind, node, battery, to_next, dt) -> None:
    """An idle worker standing still steps as walk moves it: same place, battery, visited node, nothing picked."""
    node %= wh.layout.n
    w = Worker("w", kind, 2, node, battery=battery, next_node=-1 if to_next == 0 else node, to_next=to_next)
    step = advance(wh, w, 100.0, dt)
    ref = walk(wh, kind, w.node, w.next_node, w.to_next, [], False, False, w.battery, dt)
    assert (step.picked, step.delivered, step.visited) == ([], [], ref.visited)
    assert (step.charge_minutes, step.travel_minutes) == (ref.charge_minutes, ref.travel_minutes)
    expected = w.with_(node=ref.node, next_node=ref.next_node, to_next=ref.to_next, battery=ref.battery)
    assert step.worker == expected.with_(charging=ref.charging)
