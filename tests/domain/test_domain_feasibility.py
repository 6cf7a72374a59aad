"""Feasible batches: the vectorised enumeration, its scalar twin and a brute-force oracle agree."""

from __future__ import annotations

import math
from functools import cache
from itertools import combinations, permutations

import numpy as np
import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from app.domain import feasibility
from app.domain.dynamics import apply_action
from app.domain.feasibility import (
    EpochOrders,
    batch_battery_need,
    battery_short,
    enumerate_batches,
    enumerate_fleet,
    hold_allowed,
    plan_route,
    remaining_route_minutes,
)
from app.domain.model import Action, ActionKind, Order, Worker, WorkerKind
from app.domain.params import BASELINE
from app.domain.warehouse import Warehouse

EPS = 1e-9


@cache
def warehouse(human_edge: float, agv_edge: float, drain: float, layout: str = "grid-10x10") -> Warehouse:
    sc = BASELINE.replace(human_edge_minutes=human_edge, agv_edge_minutes=agv_edge, battery_drain=drain, layout=layout)
    return Warehouse.from_scenario(sc)


WH = warehouse(0.5, 0.5, 0.5)
SHELVES = WH.layout.shelf_nodes


# ---------------------------------------------------------------- strategies
@cache
def authors_warehouse(layout: str) -> Warehouse:
    return Warehouse.from_scenario(BASELINE.replace(layout=layout, semantics="authors"))


def draw_worker(draw, wh: Warehouse, now: float, wid: str = "w") -> Worker:
    """A worker of ``wh`` at minute ``now`` (maybe mid-edge, with pending/on-board orders)."""
    lay = wh.layout
    shelves = lay.shelf_nodes
    kind = draw(st.sampled_from([WorkerKind.HUMAN, WorkerKind.AGV]))
    cap = draw(st.integers(1, 3))
    node = draw(st.integers(0, lay.n - 1))
    next_node, to_next = -1, 0.0
    if draw(st.booleans()):
        nbrs = [v for v, _ in lay.neighbours(node)]
        next_node = draw(st.sampled_from(nbrs))
        full = lay.edge_length(node, next_node) * wh.edge_minutes[kind]
        to_next = draw(st.sampled_from([full, full / 2, 0.125]))
    n_old = draw(st.integers(0, cap))
    n_pending = draw(st.integers(0, n_old))
    old = [
        Order(f"{wid}-old{i}", draw(st.sampled_from(shelves)), now - 5.0, now + draw(st.integers(0, 40)) * 0.5)
        for i in range(n_old)
    ]
    pending, onboard = tuple(old[:n_pending]), tuple(old[n_pending:])
    battery = float(draw(st.sampled_from([0.0, 100.0]) | st.integers(0, 100)))
    return Worker(
        wid,
        kind,
        cap,
        node,
        battery=battery if kind is WorkerKind.AGV else 100.0,
        next_node=next_node,
        to_next=to_next,
        pending=pending,
        onboard=onboard,
    )


def draw_orders(draw, wh: Warehouse, now: float, most: int = 12) -> list[Order]:
    """The epoch's new orders (some human-only, deadlines from 2.5 to 20 minutes ahead)."""
    return [
        Order(
            f"n{i}",
            draw(st.sampled_from(wh.layout.shelf_nodes)),
            now,
            now + draw(st.sampled_from([15.0, 10.0, 20.0, 5.0, 2.5])),
            draw(st.booleans()) if draw(st.booleans()) else False,
        )
        for i in range(draw(st.integers(0, most)))
    ]


@st.composite
def cases(draw):
    """A warehouse, a worker (maybe mid-edge, with pending/on-board orders), the epoch's orders and now."""
    wh = warehouse(
        draw(st.sampled_from([0.5, 1.0, 0.25])),
        draw(st.sampled_from([0.5, 1.0, 0.75])),
        draw(st.sampled_from([0.5, 0.5, 2.0, 0.0])),
        draw(st.sampled_from(["grid-10x10", "grid-10x10", "grid-20x20"])),  # one drop-off, and three
    )
    now = draw(st.integers(0, 287)) * 5.0
    worker = draw_worker(draw, wh, now)
    return wh, worker, draw_orders(draw, wh, now), now


def oracle(wh: Warehouse, worker: Worker, new: tuple[Order, ...], now: float) -> tuple[float, tuple[str, ...]] | None:
    """Independent brute force: minutes to drop-off and route ids of the best feasible route, or None."""
    if len(new) > worker.capacity - len(worker.pending) - len(worker.onboard):
        return None
    if worker.kind is WorkerKind.AGV and any(o.human_only for o in new):
        return None
    dist = wh.layout.distance
    em = wh.edge_minutes[worker.kind]
    start, offset = (worker.next_node, worker.to_next) if worker.to_next > 0 else (worker.node, 0.0)
    pool = worker.pending + new
    best: tuple[float, tuple[str, ...]] | None = None
    best_drop = -1
    for perm in permutations(pool):
        legs = sum(dist[a.node, b.node] for a, b in zip(perm, perm[1:], strict=False))
        drop = min(wh.layout.dropoffs, key=lambda d: dist[perm[-1].node, d])  # the nearest (ties: the first listed)
        hops = dist[start, perm[0].node] + legs + dist[perm[-1].node, drop]
        minutes = offset + hops * em
        if best is None or minutes < best[0] - EPS:
            best = (minutes, tuple(o.id for o in perm))
            best_drop = drop
    assert best is not None
    deadline = min(o.deadline for o in pool + worker.onboard)
    if now + best[0] > deadline + 1e-6:
        return None
    if worker.kind is WorkerKind.AGV:
        dt = wh.scenario.epoch_minutes
        wait = math.ceil(best[0] / dt - 1e-9) * dt - best[0]  # idle at the drop-off until the next epoch
        need = wh.scenario.battery_drain * (
            best[0] + wait + wh.layout.to_charger[best_drop] * wh.edge_minutes[WorkerKind.AGV]
        )
        if need > worker.battery + 1e-6:
            return None
    return best


def all_subsets(n: int, free: int):
    for s in range(1, min(free, n) + 1):
        yield from combinations(range(n), s)


# ---------------------------------------------------------------- properties
@settings(max_examples=150, deadline=None, suppress_health_check=[HealthCheck.too_slow])
@given(cases())
def test_enumeration_matches_plan_route_and_oracle(case) -> None:
    """enumerate_batches offers exactly the batches plan_route accepts, with the same minutes and route."""
    wh, worker, new, now = case
    eo = EpochOrders.of(new)
    opts = enumerate_batches(wh, worker, eo, now)
    offered = {}
    for j in range(len(opts)):
        b = opts.batch(j)
        key = tuple(new.index(o) for o in b.orders)
        assert key not in offered, "a batch is offered twice"
        offered[key] = b
    expected = {}
    for subset in all_subsets(len(new), worker.free):
        chosen = tuple(new[i] for i in subset)
        planned = plan_route(wh, worker, chosen, now)
        ref = oracle(wh, worker, chosen, now)
        assert (planned is None) == (ref is None), (subset, planned, ref)
        if planned is not None:
            assert planned.route_minutes == pytest.approx(ref[0], abs=1e-9)
            assert tuple(o.id for o in planned.route) == ref[1]
            expected[subset] = planned
    assert set(offered) == set(expected)
    for key, b in offered.items():
        p = expected[key]
        assert b.route_minutes == pytest.approx(p.route_minutes, abs=1e-9)
        assert b.route == p.route
        assert b.orders == p.orders


@settings(max_examples=100, deadline=None)
@given(cases())
def test_every_offered_batch_respects_the_rules(case) -> None:
    """Offered batches fit the free capacity, avoid human-only orders for AGVs, meet deadlines and the battery rule."""
    wh, worker, new, now = case
    opts = enumerate_batches(wh, worker, EpochOrders.of(new), now)
    em = wh.edge_minutes[worker.kind]
    for j in range(len(opts)):
        b = opts.batch(j)
        assert 1 <= b.size <= worker.free
        assert len({o.id for o in b.orders}) == b.size
        assert sorted(o.id for o in b.route) == sorted(o.id for o in worker.pending + b.orders)
        deadline = min(o.deadline for o in b.route + worker.onboard)
        assert now + b.route_minutes <= deadline + 1e-9
        if worker.kind is WorkerKind.AGV:
            assert not any(o.human_only for o in b.orders)
            reserve = wh.layout.to_charger[wh.dropoff_for(b.route[-1].node)] * em  # from the route's drop-off
            dt = wh.scenario.epoch_minutes
            wait = math.ceil(b.route_minutes / dt - 1e-9) * dt - b.route_minutes
            assert wh.scenario.battery_drain * (b.route_minutes + wait + reserve) <= worker.battery + 1e-9
        # the route's own length equals the advertised minutes
        planned_worker = apply_action(wh, worker, Action(ActionKind.ASSIGN, b))
        assert remaining_route_minutes(wh, planned_worker) == pytest.approx(b.route_minutes, abs=1e-9)


@st.composite
def fleets(draw):
    """A warehouse (project or authors semantics), several workers of all kinds and states, the epoch's orders."""
    if draw(st.booleans()):
        wh = warehouse(
            draw(st.sampled_from([0.5, 1.0])),
            draw(st.sampled_from([0.5, 0.75])),
            draw(st.sampled_from([0.5, 2.0, 0.0])),
            draw(st.sampled_from(["grid-10x10", "grid-20x20"])),
        )
    else:
        wh = authors_warehouse(draw(st.sampled_from(["grid-10x10", "grid-20x20"])))
    now = draw(st.integers(0, 287)) * 5.0
    workers = [draw_worker(draw, wh, now, f"w{i}") for i in range(draw(st.integers(1, 6)))]
    return wh, workers, draw_orders(draw, wh, now, 14), now


def _same_options(a, b) -> None:
    assert a.worker is b.worker and a.epoch_orders is b.epoch_orders
    for f in ("members", "sizes", "minutes", "routes"):
        x, y = getattr(a, f), getattr(b, f)
        assert x.dtype == y.dtype and x.shape == y.shape and x.tobytes() == y.tobytes(), f


@pytest.mark.parametrize("split_rows", [feasibility.SPLIT_ROWS, 0])
@settings(max_examples=100, deadline=None, suppress_health_check=[HealthCheck.too_slow])
@given(fleets(), st.sampled_from([None, 1, 2]), st.booleans())
def test_enumerate_fleet_is_enumerate_batches_worker_by_worker(split_rows, fleet, max_size, pruned) -> None:
    """enumerate_fleet gives every worker the arrays it gets enumerated alone (enumerate_batches), bit for bit
    (pruning too), with both kinds routed together and (split_rows 0) each kind apart."""
    wh, workers, new, now = fleet
    eo = EpochOrders.of(new)
    only = [np.arange(i % 3, len(new), 2, dtype=np.int64) for i in range(len(workers))] if pruned else None
    default, feasibility.SPLIT_ROWS = feasibility.SPLIT_ROWS, split_rows
    try:
        got = enumerate_fleet(wh, workers, eo, now, only=only, max_size=max_size)
    finally:
        feasibility.SPLIT_ROWS = default
    assert len(got) == len(workers)
    for i, (w, opts) in enumerate(zip(workers, got, strict=True)):
        ref = enumerate_batches(wh, w, eo, now, only=None if only is None else only[i], max_size=max_size)
        _same_options(ref, opts)


# ---------------------------------------------------------------- examples
def _order(oid: str, node: int, now: float = 0.0, delay: float = 15.0, human_only: bool = False) -> Order:
    return Order(oid, node, now, now + delay, human_only)


def test_human_only_orders_never_go_to_agvs() -> None:
    """An AGV is never offered a human-only order, a human is."""
    orders = [_order("a", 11, human_only=True), _order("b", 12), _order("c", 13, human_only=True)]
    eo = EpochOrders.of(orders)
    agv = Worker("a0", WorkerKind.AGV, 2, 1)
    human = Worker("h0", WorkerKind.HUMAN, 2, 1)
    agv_sets = set(enumerate_batches(WH, agv, eo, 0.0).order_sets())
    assert agv_sets == {(1,)}
    assert (0,) in set(enumerate_batches(WH, human, eo, 0.0).order_sets())
    assert plan_route(WH, agv, [orders[0]], 0.0) is None


def test_capacity_limits_batch_size() -> None:
    """Batches never exceed the free capacity; a full worker gets none."""
    orders = [_order(str(i), 11 + i) for i in range(4)]
    eo = EpochOrders.of(orders)
    for cap in (1, 2, 3):
        w = Worker("h", WorkerKind.HUMAN, cap, 1)
        opts = enumerate_batches(WH, w, eo, 0.0)
        assert int(opts.sizes.max()) == cap
    busy = Worker("h", WorkerKind.HUMAN, 2, 1, onboard=(_order("x", 11),), pending=(_order("y", 12),))
    assert len(enumerate_batches(WH, busy, eo, 0.0)) == 0
    assert plan_route(WH, busy, [orders[0]], 0.0) is None
    half = Worker("h", WorkerKind.HUMAN, 2, 1, onboard=(_order("x", 11),))
    assert set(enumerate_batches(WH, half, eo, 0.0).sizes.tolist()) == {1}


def test_agv_battery_must_cover_route_wait_and_trip_to_charger() -> None:
    """An AGV needs battery for the route, the wait at the drop-off until the next epoch and drop-off -> nearest
    charger."""
    order = _order("o", 11)  # from node 1: 1->11 (1 hop), 11->1->0 (2 hops): 3 hops = 1.5 min
    eo = EpochOrders.of([order])
    route_minutes = 1.5
    wait = 5.0 - route_minutes  # dropped at minute 1.5, decided for again at minute 5
    reserve = WH.to_charger_minutes[WorkerKind.AGV][0]  # 9 hops = 4.5 min
    need = 0.5 * (route_minutes + wait + reserve)
    assert need == 4.75
    assert batch_battery_need(WH, route_minutes) == pytest.approx(need)
    ok = Worker("a", WorkerKind.AGV, 2, 1, battery=need)
    short = Worker("a", WorkerKind.AGV, 2, 1, battery=need - 0.01)
    assert len(enumerate_batches(WH, ok, eo, 0.0)) == 1
    assert plan_route(WH, ok, [order], 0.0).route_minutes == route_minutes
    assert len(enumerate_batches(WH, short, eo, 0.0)) == 0
    assert plan_route(WH, short, [order], 0.0) is None
    # a human has no battery rule
    assert len(enumerate_batches(WH, Worker("h", WorkerKind.HUMAN, 2, 1, battery=0.0), eo, 0.0)) == 1


def test_deadlines_are_checked_for_old_and_new_orders() -> None:
    """A batch is infeasible if it makes any pending or on-board order late, or misses its own deadline."""
    now = 100.0
    far = _order("far", 99, now)  # 0 -> 99 -> 0: 36 hops = 18 min > 15
    assert plan_route(WH, Worker("h", WorkerKind.HUMAN, 2, 0), [far], now) is None
    near = _order("near", 11, now)
    tight = Order("tight", 12, now - 10, now + 2.0)  # on board, due in 2 minutes
    w = Worker("h", WorkerKind.HUMAN, 3, 1, onboard=(tight,))
    # without the new order: 1 -> 0 is 0.5 min, fine; with it 1->11->1->0 is 1.5 min, still fine
    assert plan_route(WH, w, [near], now) is not None
    w2 = w.with_(onboard=(Order("tight", 12, now - 10, now + 1.0),))
    assert plan_route(WH, w2, [near], now) is None
    assert len(enumerate_batches(WH, w2, EpochOrders.of([near]), now)) == 0


def test_best_permutation_is_kept() -> None:
    """With two pending pick-ups the route visits them in the order that drops off soonest."""
    a, b = _order("a", 81), _order("b", 11)
    w = Worker("h", WorkerKind.HUMAN, 2, 1)
    batch = plan_route(WH, w, [a, b], 0.0)
    brute = min(
        WH.travel(WorkerKind.HUMAN, 1, x.node)
        + WH.travel(WorkerKind.HUMAN, x.node, y.node)
        + WH.travel(WorkerKind.HUMAN, y.node, 0)
        for x, y in ((a, b), (b, a))
    )
    assert batch.route_minutes == brute


def test_mid_edge_worker_starts_from_next_node() -> None:
    """A worker between nodes plans from its next node, adding the minutes still to travel."""
    o = _order("o", 12)
    w = Worker("h", WorkerKind.HUMAN, 2, 1, next_node=2, to_next=0.25)
    b = plan_route(WH, w, [o], 0.0)
    assert b.route_minutes == 0.25 + WH.travel(WorkerKind.HUMAN, 2, 12) + WH.travel(WorkerKind.HUMAN, 12, 0)
    opts = enumerate_batches(WH, w, EpochOrders.of([o]), 0.0)
    assert float(opts.minutes[0]) == b.route_minutes


def test_empty_inputs() -> None:
    """No orders gives no batches; plan_route of nothing for an idle worker is None."""
    w = Worker("h", WorkerKind.HUMAN, 2, 1)
    assert len(enumerate_batches(WH, w, EpochOrders.of([]), 0.0)) == 0
    assert plan_route(WH, w, [], 0.0) is None
    assert remaining_route_minutes(WH, w) == 0.0


def test_plan_route_rejects_duplicate_orders() -> None:
    """The same order twice in one batch is infeasible."""
    o = _order("o", 11)
    assert plan_route(WH, Worker("h", WorkerKind.HUMAN, 3, 1), [o, o], 0.0) is None


def test_enumeration_arrays_are_consistent() -> None:
    """BatchOptions arrays have one row per batch with -1 padding beyond each batch's size."""
    orders = [_order(str(i), n) for i, n in enumerate([11, 21, 31, 12, 22])]
    w = Worker("h", WorkerKind.HUMAN, 3, 1)
    opts = enumerate_batches(WH, w, EpochOrders.of(orders), 0.0)
    assert opts.members.shape[0] == opts.sizes.shape[0] == opts.minutes.shape[0] == opts.routes.shape[0]
    for j in range(len(opts)):
        s = int(opts.sizes[j])
        assert (opts.members[j, s:] == -1).all()
        assert (opts.members[j, :s] >= 0).all()
    assert np.isfinite(opts.minutes).all()


# ---------------------------------------------------------------- the battery rule: hold
def test_idle_agv_may_hold_only_if_it_can_reach_a_charger_after_one_more_epoch() -> None:
    """Hold needs battery for one epoch standing plus the trip to the nearest charger: just enough passes, less
    fails."""
    node = 26  # 5 hops (2.5 min) from charger 9
    need = 0.5 * (5.0 + 2.5)
    assert hold_allowed(WH, Worker("a", WorkerKind.AGV, 2, node, battery=need))
    assert not hold_allowed(WH, Worker("a", WorkerKind.AGV, 2, node, battery=need - 0.01))
    # humans and busy AGVs always may (holding a busy worker = continuing its route)
    assert hold_allowed(WH, Worker("h", WorkerKind.HUMAN, 2, node, battery=0.0))
    busy = Worker("a", WorkerKind.AGV, 2, node, battery=0.5, pending=(_order("o", 11),))
    assert hold_allowed(WH, busy)


def test_hold_rule_mid_edge_counts_from_the_end_of_the_edge() -> None:
    """A worker between nodes cannot turn round: hold is judged from the node at the end of its edge."""
    # on edge 19 -> 29 with 0.2 min left: stands on 29 (2 hops = 1 min from charger 9) after the epoch
    w = Worker("a", WorkerKind.AGV, 2, 19, battery=0.5 * (5.0 + 1.0), next_node=29, to_next=0.2)
    assert WH.to_charger_minutes[WorkerKind.AGV][29] == pytest.approx(1.0)
    assert hold_allowed(WH, w)
    assert not hold_allowed(WH, w.with_(battery=w.battery - 0.01))
    # an edge longer than the epoch: still on it after the epoch, the rest of it counts too
    wh = Warehouse.from_scenario(BASELINE.replace(agv_edge_minutes=8.0))
    w = Worker("a", WorkerKind.AGV, 2, 19, battery=0.5 * (5.0 + 2.0 + 16.0), next_node=29, to_next=7.0)
    assert hold_allowed(wh, w)
    assert not hold_allowed(wh, w.with_(battery=w.battery - 0.01))


def test_battery_short_flags_a_reported_battery_below_the_rule() -> None:
    """An idle AGV that cannot reach a charger, or a busy one whose battery misses route + wait + charger, is short."""
    node = 26  # 2.5 min from charger 9
    assert not battery_short(WH, Worker("a", WorkerKind.AGV, 2, node, battery=1.25))
    assert battery_short(WH, Worker("a", WorkerKind.AGV, 2, node, battery=1.24))
    o = _order("o", 11)
    busy = Worker("a", WorkerKind.AGV, 2, 1, battery=4.75, pending=(o,))  # route 1.5 + wait 3.5 + charger 4.5 min
    assert not battery_short(WH, busy)
    assert battery_short(WH, busy.with_(battery=4.7))
    assert not battery_short(WH, Worker("h", WorkerKind.HUMAN, 2, node, battery=-5.0))
    # and a short busy AGV can take no new order
    assert len(enumerate_batches(WH, busy.with_(battery=4.7), EpochOrders.of([_order("p", 12)]), 0.0)) == 0
