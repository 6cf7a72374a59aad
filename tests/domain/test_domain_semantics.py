"""The semantics switches: one constructed case per switch proving it does what it says, and (de)serialisation."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest
from typer.testing import CliRunner

from app.domain.dynamics import advance, apply_action
from app.domain.feasibility import EpochOrders, enumerate_batches, hold_allowed, plan_route
from app.domain.model import Action, ActionKind, Batch, Order, Worker, WorkerKind
from app.domain.params import BASELINE, Scenario, ScenarioError
from app.domain.semantics import AUTHORS, PROJECT, Semantics, SemanticsError
from app.domain.warehouse import Warehouse
from app.engine.config import build_config
from app.engine.errors import InputError
from app.policies.base import EpochState
from app.policies.myopic import MyopicHeuristic, MyopicILP

OFF = Semantics(
    charge_at_charger=False,
    next_edge_at_boundary=False,
    dropoff_before_day_end=False,
    battery_rule=False,
    doubled_delay=False,
    pick_all_at_node=False,
    node_set_route_tie=False,
    idle_tie="charge-first",
)


def wh_with(**switches: object) -> Warehouse:
    """The baseline warehouse with every switch off except the given ones."""
    return Warehouse.from_scenario(BASELINE.replace(semantics=OFF.replace(**switches)))


def _order(oid: str, node: int, now: float = 0.0, delay: float = 15.0) -> Order:
    return Order(oid, node, now, now + delay)


def _run(wh: Warehouse, w: Worker, route: tuple[Order, ...], dt: float):
    planned = apply_action(wh, w, Action(ActionKind.ASSIGN, Batch(route, route, 0.0)))
    return advance(wh, planned, 0.0, dt)


def test_charge_at_charger_turns_hold_into_charge() -> None:
    """Rule 1: an idle AGV standing on a charger may not hold (a policy then charges it); off, it may hold there."""
    agv = Worker("a", WorkerKind.AGV, 2, 9, battery=80.0)  # node 9 is a charger
    on, off = wh_with(charge_at_charger=True), wh_with()
    assert not hold_allowed(on, agv) and hold_allowed(off, agv)
    assert hold_allowed(on, agv.with_(node=19))  # one hop away: not standing on it
    for wh, kind in ((on, ActionKind.CHARGE), (off, ActionKind.HOLD)):
        state = EpochState(wh, 0, 0.0, (agv,), ())
        assert MyopicHeuristic("human", 20).decide(state).actions["a"].kind is kind


def test_next_edge_at_boundary_commits_the_worker_to_the_next_edge() -> None:
    """Rule 2: reaching a node of its path exactly at the epoch's end, the worker is already on the next edge."""
    w = Worker("h", WorkerKind.HUMAN, 2, 1)
    route = (_order("o", 31),)  # path 1 -> 11 -> 21 -> 31, 0.5 min per edge
    off = _run(wh_with(), w, route, 0.5).worker
    on = _run(wh_with(next_edge_at_boundary=True), w, route, 0.5).worker
    assert (off.node, off.to_next, off.start) == (11, 0.0, (11, 0.0))
    assert (on.node, on.next_node, on.to_next, on.start) == (11, 21, 0.5, (21, 0.5))
    # mid-edge at the end (not exactly on a node): both the same
    assert _run(wh_with(next_edge_at_boundary=True), w, route, 0.7).worker == _run(wh_with(), w, route, 0.7).worker
    # a worker whose plan ends at that node (the drop-off) stops there
    home = Worker("h", WorkerKind.HUMAN, 2, 1, onboard=(_order("p", 11),))
    assert advance(wh_with(next_edge_at_boundary=True), home, 0.0, 0.5).worker.start == (0, 0.0)


def test_dropoff_before_day_end_refuses_batches_past_minute_1441() -> None:
    """Rule 3: at the last epoch a batch dropping off at minute 1,441 or later is infeasible; off, deadlines alone
    decide."""
    now = 1435.0
    w = Worker("h", WorkerKind.HUMAN, 2, 0)
    fits, late = _order("fits", 41, now), _order("late", 51, now)  # round trips of 5 and 6 minutes
    on, off = wh_with(dropoff_before_day_end=True), wh_with()
    assert plan_route(on, w, (fits,), now) is not None
    assert plan_route(on, w, (late,), now) is None
    assert plan_route(off, w, (late,), now) is not None
    assert enumerate_batches(on, w, EpochOrders.of([fits, late]), now).order_sets() == [(0,)]
    assert len(enumerate_batches(off, w, EpochOrders.of([fits, late]), now)) == 3


def test_battery_rule_adds_the_wait_until_the_next_epoch() -> None:
    """Rule 4: with the rule an AGV's batch needs battery for the wait at the drop-off too (4.75 % here, 3 %
    without)."""
    agv = Worker("a", WorkerKind.AGV, 2, 1, battery=4.0)
    eo = EpochOrders.of([_order("o", 11)])  # route 1.5 min, wait 3.5 min, drop-off -> charger 4.5 min
    assert len(enumerate_batches(wh_with(battery_rule=True), agv, eo, 0.0)) == 0
    assert len(enumerate_batches(wh_with(), agv, eo, 0.0)) == 1
    assert len(enumerate_batches(wh_with(battery_rule=True), agv.with_(battery=4.75), eo, 0.0)) == 1


def test_doubled_delay_subtracts_the_time_to_the_next_node_again() -> None:
    """Rule 5: Myopic-ILP's batch score loses the minutes to the worker's next node a second time."""
    w = Worker("h", WorkerKind.HUMAN, 2, 1, next_node=11, to_next=0.3)
    orders = (_order("o", 21),)
    scores = {}
    for sw in (False, True):
        wh = wh_with(doubled_delay=sw)
        state = EpochState(wh, 0, 0.0, (w,), orders)
        scores[sw] = MyopicILP().choices(state)[0].batch_scores
        minutes = state.options[0].minutes
        assert np.allclose(scores[sw], 30.0 - minutes - (0.3 if sw else 0.0))


def test_pick_all_at_node_picks_orders_waiting_at_a_passed_node() -> None:
    """Rule 6: passing a node with an order of its route, the worker picks it there; off, only the head of its route."""
    w = Worker("h", WorkerKind.HUMAN, 2, 1)
    route = (_order("far", 31), _order("near", 21))  # 21 lies on the way 1 -> 31
    on = _run(wh_with(pick_all_at_node=True), w, route, 5.0)
    off = _run(wh_with(), w, route, 5.0)
    assert [(o.id, t) for o, t in on.picked] == [("near", 1.0), ("far", 1.5)]
    assert [(o.id, t) for o, t in off.picked] == [("far", 1.5), ("near", 2.0)]


def test_node_set_route_tie_takes_the_first_permutation_of_the_node_set() -> None:
    """Rule 7: between equal-time routes the authors' first permutation of the set of nodes wins; off, the order
    list's."""
    w = Worker("h", WorkerKind.HUMAN, 2, 0)
    orders = (_order("a", 15), _order("b", 17))  # both visiting orders take 9 minutes from the drop-off
    assert list({15, 17}) == [17, 15]  # Python's set order: 17 first
    for wh, first in ((wh_with(node_set_route_tie=True), "b"), (wh_with(), "a")):
        opts = enumerate_batches(wh, w, EpochOrders.of(orders), 0.0)
        j = opts.order_sets().index((0, 1))
        assert [o.id for o in opts.batch(j).route][0] == first
        planned = plan_route(wh, w, orders, 0.0)
        assert planned is not None and planned.route == opts.batch(j).route and planned.route_minutes == 9.0


@pytest.mark.parametrize(("tie", "kind"), [("charge-first", ActionKind.CHARGE), ("stay-first", ActionKind.HOLD)])
def test_idle_tie_decides_myopic_ilp_idle_agv(tie: str, kind: ActionKind) -> None:
    """The Myopic-ILP tie rule: an idle AGV with nothing to take charges (charge-first) or stays (stay-first)."""
    wh = wh_with(idle_tie=tie)
    agv = Worker("a", WorkerKind.AGV, 2, 55, battery=80.0)
    state = EpochState(wh, 0, 0.0, (agv,), ())
    assert MyopicILP().decide(state).actions["a"].kind is kind


def test_presets_and_overrides() -> None:
    """The project preset keeps artefacts off and adopts rules 1, 4, 6; authors turns all seven on; bad input names the
    problem."""
    assert Semantics() == PROJECT and PROJECT.charge_at_charger and PROJECT.battery_rule and PROJECT.pick_all_at_node
    assert not (PROJECT.doubled_delay or PROJECT.next_edge_at_boundary or PROJECT.node_set_route_tie)
    assert all(v for k, v in AUTHORS.to_dict().items() if k not in ("name", "idle_tie"))
    custom = Semantics.of({"preset": "authors", "idle_tie": "charge-first"})
    assert custom.name == "custom" and custom.doubled_delay and custom.idle_tie == "charge-first"
    with pytest.raises(SemanticsError, match="unknown semantics 'paper'"):
        Semantics.of("paper")
    with pytest.raises(SemanticsError, match="unknown switch"):
        Semantics.of({"teleport": True})
    with pytest.raises(SemanticsError, match="idle_tie must be one of"):
        Semantics.of({"idle_tie": "coin"})
    with pytest.raises(SemanticsError, match="pick_all_at_node must be true or false"):
        Semantics.of({"pick_all_at_node": "yes"})


def test_scenario_files_and_round_trip(tmp_path: Path) -> None:
    """A scenario file sets semantics by name or table; to_dict/from_dict carry it; a bad one is a ScenarioError."""
    p = tmp_path / "a.toml"
    p.write_text('preset = "delay-10"\nsemantics = "authors"\n')
    sc = Scenario.from_file(p)
    assert sc.semantics == AUTHORS and sc.max_delay == 10.0
    assert Scenario.from_dict(sc.to_dict()) == sc
    p.write_text('[semantics]\npreset = "authors"\nidle_tie = "charge-first"\n')
    assert Scenario.from_file(p).semantics == AUTHORS.replace(name="custom", idle_tie="charge-first")
    assert Scenario.from_dict(BASELINE.to_dict()).semantics == PROJECT
    with pytest.raises(ScenarioError, match="unknown semantics"):
        BASELINE.replace(semantics="nope")


def test_warehouse_definition_carries_semantics() -> None:
    """The service's warehouse parameters accept semantics by name or table, and reject an unknown one naming the
    field."""
    fleet = [{"id": "h", "kind": "human", "node": 11}]
    cfg = build_config({"id": "w", "fleet": fleet, "parameters": {"semantics": "authors"}, "policy": {"name": "hf-20"}})
    assert cfg.warehouse.scenario.semantics == AUTHORS
    cfg = build_config(
        {"id": "w", "fleet": fleet, "parameters": {"semantics": {"doubled_delay": True}}, "policy": {"name": "hf-20"}}
    )
    assert cfg.warehouse.scenario.semantics == PROJECT.replace(name="custom", doubled_delay=True)
    assert (
        build_config({"id": "w", "fleet": fleet, "policy": {"name": "hf-20"}}).warehouse.scenario.semantics == PROJECT
    )
    with pytest.raises(InputError) as exc:
        build_config({"id": "w", "fleet": fleet, "parameters": {"semantics": "x"}, "policy": {"name": "hf-20"}})
    assert "semantics" in str(exc.value.errors)


def test_cli_semantics_option_rejects_an_unknown_name() -> None:
    """`sim_client replay --semantics bogus` exits 2 with a one-line error naming the option."""
    from sim_client.cli import app

    res = CliRunner().invoke(app, ["replay", "--days", "1", "--semantics", "bogus", "--no-db"])
    assert res.exit_code == 2
    assert "--semantics" in res.output and "unknown semantics 'bogus'" in res.output and "Traceback" not in res.output
