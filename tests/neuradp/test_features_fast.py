"""The fast post-decision states of the NeurADP features equal apply_action + advance on every candidate.

``build_candidates`` moves every candidate row of an epoch at once
(:func:`app.domain.dynamics.walk_routes`) and never builds a ``Worker`` per candidate; these
tests check it against the reference (``apply_action`` + ``advance`` on each candidate, then the
features of those workers) on random states under every semantics switch that moves workers
and the authors' semantics, at capacities 2 to 4, on layouts with one, three and five
drop-offs, and over simulated days (identical actions).
"""

from __future__ import annotations

from functools import cache

import numpy as np
import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

import app.policies.neuradp.policy as policy_module
from app.domain.dynamics import advance, apply_action
from app.domain.feasibility import remaining_route_minutes
from app.domain.model import CHARGE, HOLD, Action, ActionKind, Order, Worker, WorkerKind
from app.domain.params import BASELINE
from app.domain.semantics import AUTHORS, Semantics
from app.domain.warehouse import Warehouse
from app.policies.base import Decision, EpochState
from app.policies.neuradp.features import (
    KIND_ASSIGN,
    KIND_CHARGE,
    Candidates,
    build_candidates,
    features_of_workers,
    fleet_context,
)
from app.policies.neuradp.policy import NeurADPPolicy
from sim_client.arrivals import OrderGenerator
from sim_client.fleet import generate_fleet
from sim_client.simulator import simulate_day


@cache
def warehouse(
    pick_all: bool, next_edge: bool, agv_edge: float, capacity: int, layout: str = "grid-10x10", authors: bool = False
) -> Warehouse:
    """A floor with the movement switches given, or the authors' semantics (every switch theirs)."""
    sem = AUTHORS if authors else Semantics(pick_all_at_node=pick_all, next_edge_at_boundary=next_edge)
    return Warehouse.from_scenario(
        BASELINE.replace(
            semantics=sem, agv_edge_minutes=agv_edge, human_capacity=capacity, agv_capacity=capacity, layout=layout
        )
    )


def reference_features(state: EpochState, c: Candidates) -> tuple[list[Worker], np.ndarray, np.ndarray]:
    """Post-decision workers and features of every row by apply_action + advance on the row's action (an assign on
    its enumerated route: the plan then lists the same stops in pick order, app.domain.dynamics.pick_order)."""
    wh, dt = state.warehouse, state.warehouse.scenario.epoch_minutes
    posts: list[Worker] = []
    rest = np.empty(len(c))
    for r in range(len(c)):
        w = state.workers[int(c.worker[r])]
        if c.kind[r] == KIND_ASSIGN:
            a = Action(ActionKind.ASSIGN, state.options[int(c.worker[r])].batch(int(c.batch[r])))
            rest[r] = max(0.0, float(a.batch.route_minutes) - dt)  # type: ignore[union-attr]
        else:
            a = CHARGE if c.kind[r] == KIND_CHARGE else HOLD
        planned = w.with_(pending=a.batch.route, charging=False) if a.batch is not None else apply_action(wh, w, a)
        pw = advance(wh, planned, state.now, dt).worker
        if c.kind[r] != KIND_ASSIGN:
            rest[r] = remaining_route_minutes(wh, pw)
        posts.append(pw)
    is_agv = np.array([state.workers[int(i)].kind is WorkerKind.AGV for i in c.worker], dtype=bool)
    cap = np.array([state.workers[int(i)].capacity for i in c.worker], dtype=np.float64)
    nodes, floats = features_of_workers(wh, is_agv, cap, posts, rest, state.now + dt, fleet_context(state))
    return posts, nodes, floats


@st.composite
def states(draw: st.DrawFn) -> EpochState:
    """A random epoch: one or two workers anywhere (standing or on an edge, with pending and on-board orders)."""
    wh = warehouse(
        draw(st.booleans()),
        draw(st.booleans()),
        draw(st.sampled_from([1.0, 0.5, 1.5])),
        draw(st.sampled_from([2, 3, 4])),
        draw(
            st.sampled_from(["grid-10x10", "grid-20x20", "grid-30x30"])
        ),  # one drop-off, three (scale-50x100), five (scale-100x200)
        draw(st.booleans()),  # the authors' semantics
    )
    n = wh.layout.n
    edges = sorted(wh.edge_length)
    now = draw(st.sampled_from([0.0, 300.0, 715.0]))
    uid = iter(range(10_000))

    # orders often wait on the next-hop path of the first worker towards some node (pick-all on the way)
    path: list[int] = []

    def order(node: int | None = None) -> Order:
        if node is None:
            node = draw(st.sampled_from(path)) if path and draw(st.booleans()) else draw(st.integers(0, n - 1))
        return Order(f"o{next(uid)}", node, now, now + draw(st.floats(5.0, 60.0)), draw(st.booleans()))

    workers = []
    for wi in range(draw(st.integers(1, 2))):
        kind = draw(st.sampled_from([WorkerKind.HUMAN, WorkerKind.AGV]))
        cap = wh.scenario.human_capacity if kind is WorkerKind.HUMAN else wh.scenario.agv_capacity
        if draw(st.booleans()):
            a, b = edges[draw(st.integers(0, len(edges) - 1))]
            full = wh.edge_length[(a, b)] * wh.edge_minutes[kind]
            node, nxt, to_next = a, b, draw(st.floats(0.01, 1.0)) * full
        else:
            node, nxt, to_next = draw(st.integers(0, n - 1)), -1, 0.0
        if not path:
            at, goal = (nxt if to_next > 0 else node), draw(st.integers(0, n - 1))
            path.append(at)
            while at != goal:
                at = wh.next_hop_list[at][goal]
                path.append(at)
        k_old = draw(st.integers(0, cap - 1))
        k_on = draw(st.integers(0, cap - 1 - k_old))
        pending = tuple(order() for _ in range(k_old))
        onboard = tuple(order() for _ in range(k_on))
        battery = draw(st.floats(30.0, 100.0)) if kind is WorkerKind.AGV else 100.0
        charging = kind is WorkerKind.AGV and not pending and not onboard and draw(st.booleans())
        workers.append(Worker(f"w{wi}", kind, cap, node, battery, nxt, to_next, pending, onboard, charging))
    # new orders, some sharing nodes with each other and with pending orders (pick-all cases)
    new = []
    for _ in range(draw(st.integers(1, 7))):
        near = [o.node for w in workers for o in w.pending] + [o.node for o in new]
        same = near and draw(st.booleans())
        new.append(order(draw(st.sampled_from(near)) if same else None))
    return EpochState(wh, int(now // 5), now, tuple(workers), tuple(new))


@settings(max_examples=200, deadline=None, suppress_health_check=[HealthCheck.too_slow])
@given(states())
def test_fast_post_states_equal_apply_action_advance(state: EpochState) -> None:
    """On random states under every movement switch or the authors' semantics (capacity 2-4; one, three or five
    drop-offs), each candidate's post-decision worker and features equal the reference."""
    c = build_candidates(state, state.warehouse.scenario.beta, keep_post=True)
    posts, nodes, floats = reference_features(state, c)
    assert c.post == posts
    assert np.array_equal(c.nodes, nodes)
    assert np.array_equal(c.floats, floats)


class Recorder:
    """Wraps a policy and records every action it takes."""

    def __init__(self, policy: NeurADPPolicy) -> None:
        self.policy, self.name = policy, policy.name
        self.log: list[tuple[int, str, str, tuple[str, ...]]] = []

    def decide(self, state: EpochState) -> Decision:
        d = self.policy.decide(state)
        self.log.extend(
            (state.epoch, wid, a.kind.value, tuple(o.id for o in a.orders)) for wid, a in sorted(d.actions.items())
        )
        return d


@pytest.mark.parametrize(
    "changes",
    [
        {},
        {"semantics": AUTHORS},
        {"layout": "grid-20x20", "human_capacity": 3, "agv_capacity": 3},  # three drop-offs, capacity 3
    ],
    ids=["baseline", "authors", "grid-20x20-capacity-3"],
)
def test_day_identical_actions_with_reference_features(baseline: Warehouse, random_net, monkeypatch, changes) -> None:
    """A simulated morning (baseline, authors' semantics, three drop-offs at capacity 3) gives identical NeurADP actions
    with the fast features and with apply_action + advance per candidate."""
    wh = Warehouse.from_scenario(baseline.scenario.replace(horizon_minutes=150.0, **changes))
    net = random_net(wh, 5)
    gen = OrderGenerator(wh.scenario, 0)

    def run() -> tuple[list, dict]:
        rec = Recorder(NeurADPPolicy(net))
        r = simulate_day(wh, rec, gen.day(2), generate_fleet(wh, 0, 2), day=2)  # type: ignore[arg-type]
        return rec.log, {
            k: v for k, v in r.to_dict().items() if k not in {"decide_ms_median", "decide_ms_p99", "wall_s"}
        }

    fast_log, fast_day = run()

    def reference(state: EpochState, beta: float, **kw: object) -> Candidates:
        c = build_candidates(state, beta, **kw)  # type: ignore[arg-type]
        _, c.nodes, c.floats = reference_features(state, c)
        return c

    monkeypatch.setattr(policy_module, "build_candidates", reference)
    ref_log, ref_day = run()
    assert fast_log == ref_log and len({a[2] for a in fast_log}) > 1
    assert fast_day == ref_day and fast_day["filled"] > 0


def test_late_stop_picked_on_the_way_walks_the_whole_route() -> None:
    """A batch whose first unreachable stop is picked on the way (pick-all) still gets the post-decision state of its
    whole route."""
    wh = warehouse(True, False, 0.5, 4)
    w = Worker("h", WorkerKind.HUMAN, 4, 64)
    orders = tuple(Order(f"o{i}", node, 0.0, 60.0) for i, node in enumerate([61, 91, 84, 50]))
    state = EpochState(wh, 0, 0.0, (w,), orders)
    routes = [[o.node for o in state.options[0].batch(j).route] for j in range(len(state.options[0]))]
    assert [61, 91, 50] in routes  # the case: 91 lies past the epoch's reach but on the way to 61
    c = build_candidates(state, wh.scenario.beta, keep_post=True)
    posts, nodes, floats = reference_features(state, c)
    assert c.post == posts
    assert np.array_equal(c.nodes, nodes) and np.array_equal(c.floats, floats)
