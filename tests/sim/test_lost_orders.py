"""The classes of sim_client.lost_orders: why each order of an epoch was not taken."""

from __future__ import annotations

from app.domain.model import HOLD, Action, ActionKind, Order, Worker, WorkerKind
from app.domain.params import BASELINE
from app.domain.warehouse import Warehouse
from app.policies.base import Decision, EpochState
from app.policies.myopic import MyopicILP
from sim_client.lost_orders import BEYOND, CONTENDED, NO_FREE, PASSED, REACHABLE, TAKEN, Classified, classify

WH = Warehouse.from_scenario(BASELINE)
D = WH.to_dropoff_minutes[WorkerKind.HUMAN]


def _assign(state: EpochState, worker: int, order_ids: set[str]) -> Action:
    """The feasible batch of ``state.workers[worker]`` made of exactly ``order_ids``."""
    opts = state.options[worker]
    for j in range(len(opts)):
        b = opts.batch(j)
        if {o.id for o in b.orders} == order_ids:
            return Action(ActionKind.ASSIGN, b)
    raise AssertionError(f"no feasible batch {order_ids} for worker {worker}")


def test_each_order_gets_the_class_of_what_the_workers_could_do_with_it() -> None:
    """Taken, passed, contended, reachable-from-its-node and beyond-any-position orders are told apart."""
    h0, h1 = Worker("h0", WorkerKind.HUMAN, 2, 0), Worker("h1", WorkerKind.HUMAN, 2, 89)
    orders = (
        Order("take", 11, 0.0, 15.0),
        Order("cont", 10, 0.0, float(2 * D[10])),  # only from the drop-off (h0) in time
        Order("pass", 88, 0.0, 15.0),  # only h1 (near it) in time; h0's round trip is longer
        Order("reach", 55, 0.0, float(D[55])),  # only a worker standing on node 55 would make it
        Order("beyond", 55, 0.0, float(D[55]) - 0.5),  # not even from node 55
    )
    state = EpochState(WH, 0, 0.0, (h0, h1), orders)
    able = [
        {tuple(sorted(orders[i].id for i in s)) for s in opts.order_sets() if len(s) == 1} for opts in state.options
    ]
    assert able == [{("take",), ("cont",)}, {("take",), ("pass",)}]  # the premise, on the real travel times
    decision = Decision({"h0": _assign(state, 0, {"take"}), "h1": HOLD})
    assert classify(state, decision) == {TAKEN: 1, CONTENDED: 1, PASSED: 1, REACHABLE: 1, BEYOND: 1}


def test_an_order_no_worker_of_its_kind_has_room_for_has_no_free_worker() -> None:
    """A full human and an AGV facing a human-only order: no free worker, not out of reach."""
    full = Worker("h0", WorkerKind.HUMAN, 2, 0, pending=(Order("x", 11, 0.0, 15.0), Order("y", 12, 0.0, 15.0)))
    agv = Worker("a0", WorkerKind.AGV, 2, 0, battery=100.0)
    state = EpochState(WH, 0, 0.0, (full, agv), (Order("h", 13, 0.0, 15.0, human_only=True),))
    assert classify(state, Decision({"h0": HOLD, "a0": HOLD})) == {NO_FREE: 1}


def test_the_wrapper_decides_as_its_policy_and_counts_every_order_once() -> None:
    """Classified returns the inner policy's decision and counts each order of each epoch in exactly one class."""
    pol = Classified(MyopicILP(time_limit_s=1.0))
    fleet = (Worker("h0", WorkerKind.HUMAN, 2, 0), Worker("a0", WorkerKind.AGV, 2, 0, battery=100.0))
    epochs = [[Order(f"o{e}{k}", n, 5.0 * e, 5.0 * e + 15.0) for k, n in enumerate((11, 55, 89))] for e in range(3)]
    for e, orders in enumerate(epochs):
        state = EpochState(WH, e, 5.0 * e, fleet, tuple(orders))
        d = pol.decide(state)
        assert d.actions == MyopicILP(time_limit_s=1.0).decide(EpochState(WH, e, 5.0 * e, fleet, tuple(orders))).actions
    assert sum(pol.counts.values()) == 9 and pol.name == "myopic-ilp"
