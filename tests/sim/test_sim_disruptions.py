"""The disrupted floor: noisy edges, pauses, AGV faults, breaks, cancellations; literal answers."""

from __future__ import annotations

import math
import re

import numpy as np
import pytest
from typer.testing import CliRunner

from app.domain.dynamics import InvalidDecision, advance
from app.domain.feasibility import plan_route
from app.domain.model import HOLD, Action, ActionKind, Order, Worker, WorkerKind, WorkerStatus
from app.domain.params import BASELINE, DEFAULT_BATTERY_RESERVE, PRESETS, Disruptions, Scenario, ScenarioError
from app.domain.warehouse import Warehouse
from app.policies.base import Decision, EpochState
from app.policies.registry import make_policy
from sim_client.arrivals import OrderGenerator
from sim_client.fleet import generate_fleet
from sim_client.floor import Floor, FloorState
from sim_client.simulator import DayResult, simulate_day

TIMING = {"wall_s", "decide_ms_median", "decide_ms_p99"}
NEW_FIELDS = {"cancelled", "cancelled_on_board", "agvs_below_zero", "released", "pauses", "agv_faults", "human_breaks"}
#: a short day on which every kind of disruption happens
BUSY = Disruptions(
    human_edge_sigma=0.25,
    agv_edge_sigma=0.06,
    human_pause_probability=0.2,
    agv_pause_probability=0.1,
    pause_minutes=(1.0, 4.0),
    agv_faults_per_day=2,
    agv_fault_minutes=20.0,
    breaks_per_human=1,
    human_break_minutes=15.0,
    cancel_share=0.2,
)
SHORT = BASELINE.replace(name="short-disrupted", horizon_minutes=180.0, disruptions=BUSY)
SHORT_WH = Warehouse.from_scenario(SHORT)


def _figures(r: DayResult) -> dict:
    return {k: v for k, v in r.to_dict().items() if k not in TIMING}


def _day(sc: Scenario, wh: Warehouse, seed: int, day: int) -> tuple[list[list[Order]], list[Worker]]:
    return OrderGenerator(sc, seed).day(day), generate_fleet(wh, seed, day)


class Recorder:
    """A policy wrapper that keeps every state it was shown."""

    def __init__(self, inner) -> None:
        self.inner = inner
        self.name = getattr(inner, "name", "recorded")
        self.states: list[FloorState] = []

    def decide(self, state: EpochState) -> Decision:
        assert isinstance(state, FloorState)
        self.states.append(state)
        return self.inner.decide(state)


class Script:
    """A policy that answers the given epochs with actions built from the state, and holds otherwise."""

    name = "script"

    def __init__(self, plan) -> None:
        self.plan = plan
        self.states: list[FloorState] = []

    def decide(self, state: EpochState) -> Decision:
        self.states.append(state)  # type: ignore[arg-type]
        acts = self.plan(state) or {}
        return Decision({w.id: acts.get(w.id) or state.idle_action(i) for i, w in enumerate(state.workers)})


# ------------------------------------------------------------------ determinism, nominal floor
def test_same_seed_same_disrupted_day_and_another_seed_another_floor() -> None:
    """The same (scenario, seed, day) gives the same disrupted day; another seed gives another floor."""
    a = simulate_day(SHORT_WH, make_policy("hf-20"), *_day(SHORT, SHORT_WH, 2, 1), day=1)
    b = simulate_day(SHORT_WH, make_policy("hf-20"), *_day(SHORT, SHORT_WH, 2, 1), day=1)
    c = simulate_day(SHORT_WH, make_policy("hf-20"), *_day(SHORT, SHORT_WH, 3, 1), day=1)
    assert _figures(a) == _figures(b)
    assert _figures(a) != _figures(c)
    assert a.pauses > 0 and a.agv_faults == 2 and a.human_breaks == 5
    f1 = Floor(SHORT_WH, BUSY, *_day(SHORT, SHORT_WH, 2, 1), day=1)
    f2 = Floor(SHORT_WH, BUSY, *_day(SHORT, SHORT_WH, 2, 1), day=1)
    f3 = Floor(SHORT_WH, BUSY, *_day(SHORT, SHORT_WH, 3, 1), day=1)
    assert f1.outages == f2.outages and f1.cancel_epoch == f2.cancel_epoch
    assert f1.outages != f3.outages


#: figures of these days on the nominal floor, recorded with the simulator before the disrupted floor existed
NOMINAL = {
    ("hf-20", "project"): {
        "day": 1,
        "seen": 429,
        "accepted": 333,
        "filled": 333,
        "filled_humans": 213,
        "filled_agvs": 120,
        "late": 0,
        "on_board_at_end": 7,
        "mean_delivery_minutes": 9.52102102102102,
        "mean_agv_battery": 45.11354166666667,
        "min_agv_battery": 7.75,
        "mean_agvs_charging": 0.6875,
        "charge_decisions": 33,
        "fallbacks": 0,
    },
    ("myopic-ilp", "project"): {
        "day": 1,
        "seen": 429,
        "accepted": 343,
        "filled": 343,
        "filled_humans": 192,
        "filled_agvs": 151,
        "late": 0,
        "on_board_at_end": 8,
        "mean_delivery_minutes": 9.603498542274053,
        "mean_agv_battery": 44.47604166666667,
        "min_agv_battery": 3.0,
        "mean_agvs_charging": 1.0416666666666667,
        "charge_decisions": 50,
        "fallbacks": 0,
    },
    ("myopic-ilp", "authors"): {
        "day": 1,
        "seen": 429,
        "accepted": 328,
        "filled": 328,
        "filled_humans": 182,
        "filled_agvs": 146,
        "late": 0,
        "on_board_at_end": 0,
        "mean_delivery_minutes": 9.577743902439025,
        "mean_agv_battery": 28.939583333333335,
        "min_agv_battery": 1.5,
        "mean_agvs_charging": 0.5208333333333334,
        "charge_decisions": 25,
        "fallbacks": 0,
    },
}


@pytest.mark.parametrize(("policy", "semantics"), sorted(NOMINAL))
def test_without_disruptions_the_day_is_unchanged(policy: str, semantics: str) -> None:
    """With disruptions=None (or all-zero Disruptions) a day's figures are those recorded before the disrupted floor."""
    sc = BASELINE.replace(horizon_minutes=240.0, semantics=semantics)
    wh = Warehouse.from_scenario(sc)
    r = _figures(simulate_day(wh, make_policy(policy), *_day(sc, wh, 3, 1), day=1))
    assert {k: v for k, v in r.items() if k not in NEW_FIELDS} == NOMINAL[(policy, semantics)]
    assert all(r[k] == 0 for k in NEW_FIELDS)
    zero = sc.replace(disruptions=Disruptions())
    wz = Warehouse.from_scenario(zero)
    assert _figures(simulate_day(wz, make_policy(policy), *_day(zero, wz, 3, 1), day=1)) == r


# ------------------------------------------------------------------ movement
def test_edge_noise_makes_edges_slower_and_faster_than_nominal() -> None:
    """Lognormal edge factors (mean 1) fall above and below 1, so a noisy worker is not where the nominal one is."""
    d = Disruptions(human_edge_sigma=0.25)
    sc = BASELINE.replace(disruptions=d)
    wh = Warehouse.from_scenario(sc)
    fleet = [Worker("h0", WorkerKind.HUMAN, 2, 11)]
    floor = Floor(wh, d, [[]], fleet, day=0, seed=7)
    f = floor.edge_factor("h0")
    assert f is not None
    xs = np.array([f(0, 1) for _ in range(4000)])
    assert xs.min() < 0.8 and xs.max() > 1.25 and abs(xs.mean() - 1.0) < 0.02
    assert Floor(wh, Disruptions(), [[]], fleet, 0, 7).edge_factor("h0") is None  # sigma 0: nominal edges
    # one epoch along a long route: the noisy worker ends elsewhere than the nominal one
    far = Order("far", 88, 0.0, 60.0)
    w = fleet[0].with_(pending=(far,))
    nominal = advance(wh, w, 0.0, 5.0).worker
    ends = set()
    for seed in range(5):
        step, paused = Floor(wh, d, [[]], fleet, day=0, seed=seed).step(w, 0, 0.0, 5.0)
        assert not paused
        ends.add((step.worker.node, step.worker.next_node, round(step.worker.to_next, 9)))
    assert (nominal.node, nominal.next_node, round(nominal.to_next, 9)) not in ends
    assert len(ends) > 1


def test_a_pause_stands_still() -> None:
    """A paused worker stands still for the pause (an AGV drains as idle), then moves nominally for the rest."""
    d = Disruptions(human_pause_probability=1.0, agv_pause_probability=1.0, pause_minutes=(5.0, 5.0))
    sc = BASELINE.replace(disruptions=d)
    wh = Warehouse.from_scenario(sc)
    far = Order("far", 88, 0.0, 60.0)
    h = Worker("h0", WorkerKind.HUMAN, 2, 11, pending=(far,))
    a = Worker("a0", WorkerKind.AGV, 2, 12, battery=80.0, pending=(far,))
    floor = Floor(wh, d, [[]], [h, a], day=0, seed=1)
    sh, paused = floor.step(h, 0, 0.0, 5.0)
    assert paused and sh.travel_minutes == 0
    assert (sh.worker.node, sh.worker.to_next, sh.worker.pending) == (11, 0.0, (far,))
    sa, paused = floor.step(a, 0, 0.0, 5.0)
    assert paused and sa.worker.node == 12 and sa.worker.battery == pytest.approx(80.0 - 5.0 * sc.battery_drain)
    assert advance(wh, h, 0.0, 5.0).worker.node != 11  # unpaused, it would have moved
    # a 2-minute pause: the worker travels the other 3 minutes, as far as 3 nominal minutes take it
    d2 = d.replace(pause_minutes=(2.0, 2.0))
    wh2 = Warehouse.from_scenario(sc.replace(disruptions=d2))
    step, paused = Floor(wh2, d2, [[]], [h], day=0, seed=1).step(h, 0, 0.0, 5.0)
    three = advance(wh2, h, 0.0, 3.0).worker
    assert paused and step.travel_minutes == pytest.approx(3.0)
    got = (step.worker.node, step.worker.next_node, step.worker.to_next)
    assert got == pytest.approx((three.node, three.next_node, three.to_next))


def _fault_seed(wh: Warehouse, d: Disruptions, epochs, fleet, lo: int, hi: int) -> tuple[int, int]:
    """A floor seed whose single fault starts at an epoch in [lo, hi], and that epoch."""
    for seed in range(500):
        (o,) = Floor(wh, d, epochs, fleet, 0, seed).outages
        if lo * 5 <= o.start <= hi * 5:
            return seed, round(o.start / 5)
    raise AssertionError("no seed found")


def test_a_faulted_agv_stands_still_for_its_minutes_and_its_orders_are_offered_again() -> None:
    """A faulted AGV is offline and stands still (battery unchanged) for the fault's minutes, and its unpicked order
    is offered again in the same epoch with its id, arrival and deadline."""
    d = Disruptions(agv_faults_per_day=1, agv_fault_minutes=15.0)
    sc = BASELINE.replace(name="fault", humans=1, agvs=1, horizon_minutes=60.0, disruptions=d)
    wh = Warehouse.from_scenario(sc)
    fleet = [Worker("h0", WorkerKind.HUMAN, 2, 88), Worker("a0", WorkerKind.AGV, 2, 11, battery=90.0)]
    x = Order("x", 65, 0.0, 15.0)  # 5.5 min from a0: still to pick when the fault starts one epoch later
    epochs: list[list[Order]] = [[] for _ in range(sc.epochs)]
    seed, s = _fault_seed(wh, d, epochs, fleet, 2, 6)
    x = Order("x", 65, (s - 1) * 5.0, (s - 1) * 5.0 + 15.0)
    epochs[s - 1] = [x]

    def plan(state: FloorState) -> dict[str, Action] | None:
        if state.epoch == s - 1:
            batch = plan_route(wh, state.workers[1], (x,), state.now)
            assert batch is not None
            return {"a0": Action(ActionKind.ASSIGN, batch)}
        return None

    pol = Script(plan)
    r = simulate_day(wh, pol, epochs, fleet, floor_seed=seed)
    at = {st.epoch: st for st in pol.states}
    agv = {e: st.workers[1] for e, st in at.items()}
    assert agv[s - 1].status is WorkerStatus.AVAILABLE
    for e in (s, s + 1, s + 2):  # 15 minutes: three epochs offline, standing where the fault caught it
        assert agv[e].status is WorkerStatus.OFFLINE
        assert (agv[e].node, agv[e].next_node, agv[e].to_next, agv[e].battery) == (
            agv[s].node,
            agv[s].next_node,
            agv[s].to_next,
            agv[s].battery,
        )
        assert agv[e].pending == ()
    assert agv[s + 3].status is WorkerStatus.AVAILABLE
    assert (agv[s].node, agv[s].to_next) != (11, 0.0)  # it had moved towards x before the fault
    assert at[s].orders == (x,) and at[s].new_orders == ()  # offered again: same id, arrival, deadline
    assert r.released == 1 and r.agv_faults == 1 and r.accepted == 1 and r.filled == 0


def test_cancellations_remove_unpicked_orders_and_on_board_ones_are_not_filled() -> None:
    """A cancelled order still to pick leaves the route; one on board goes to the drop-off, neither filled nor late."""
    d = Disruptions(cancel_share=1.0)
    sc = BASELINE.replace(name="cancel", humans=1, agvs=0, horizon_minutes=30.0, disruptions=d)
    wh = Warehouse.from_scenario(sc)
    fleet = [Worker("h0", WorkerKind.HUMAN, 2, 11)]
    here = Order("here", 11, 0.0, 15.0)  # picked at minute 0 where the worker stands
    far = Order("far", 65, 0.0, 15.0)  # 5.5 min away: still to pick at epoch 1
    epochs: list[list[Order]] = [[here, far]] + [[] for _ in range(sc.epochs - 1)]
    seed = next(s for s in range(500) if set(Floor(wh, d, epochs, fleet, 0, s).cancel_epoch.values()) == {1})

    def plan(state: FloorState) -> dict[str, Action] | None:
        if state.epoch == 0:
            batch = plan_route(wh, state.workers[0], (here, far), 0.0)
            assert batch is not None
            return {"h0": Action(ActionKind.ASSIGN, batch)}
        return None

    pol = Script(plan)
    r = simulate_day(wh, pol, epochs, fleet, floor_seed=seed)
    st = pol.states[1]
    assert set(st.cancelled) == {"here", "far"}
    assert st.workers[0].pending == () and [o.id for o in st.workers[0].onboard] == ["here"]
    assert (r.cancelled, r.cancelled_on_board, r.filled, r.late, r.accepted) == (2, 1, 0, 0, 2)
    # without the cancellations both are filled
    nominal = simulate_day(Warehouse.from_scenario(sc.replace(disruptions=None)), Script(plan), epochs, fleet)
    assert (nominal.filled, nominal.cancelled) == (2, 0)


# ------------------------------------------------------------------ literal answers
def test_the_floor_follows_the_answers_route_as_listed_and_refuses_another_set() -> None:
    """With Decision.routes the worker picks in the listed order (not the planned one); other orders are refused."""
    sc = BASELINE.replace(horizon_minutes=30.0)
    wh = Warehouse.from_scenario(sc)
    fleet = [Worker("h0", WorkerKind.HUMAN, 2, 11)]
    a, b = Order("a", 12, 0.0, 30.0), Order("b", 31, 0.0, 30.0)
    epochs: list[list[Order]] = [[a, b]] + [[] for _ in range(sc.epochs - 1)]
    batch = plan_route(wh, fleet[0], (a, b), 0.0)
    assert batch is not None
    listed = tuple(reversed(batch.route))

    class Literal:
        name = "literal"

        def __init__(self, route) -> None:
            self.route = route
            self.picks: list[tuple[str, ...]] = []

        def decide(self, state: EpochState) -> Decision:
            assert isinstance(state, FloorState)
            self.picks.append(state.picked.get("h0", ()))
            if state.epoch == 0:
                return Decision({"h0": Action(ActionKind.ASSIGN, batch)}, routes={"h0": self.route})
            return Decision({"h0": HOLD})

    pol = Literal(listed)
    r = simulate_day(wh, pol, epochs, fleet)
    first = next(p for p in pol.picks if p)
    assert first[0] == listed[0].id != batch.route[0].id
    assert r.filled == 2
    with pytest.raises(InvalidDecision, match="is not the orders"):
        simulate_day(wh, Literal((a,)), epochs, fleet)


# ------------------------------------------------------------------ scenario files
def test_disruptions_table_loads_and_bad_values_are_refused(tmp_path) -> None:
    """A [disruptions] table loads (over a preset's) and round-trips; bad or unknown keys are refused by name."""
    p = tmp_path / "noisy.toml"
    p.write_text(
        'preset = "baseline-disrupted"\nname = "noisy"\n[disruptions]\nhuman_edge_sigma = 0.4\n'
        "pause_minutes = [2, 3]\ncancel_share = 0.05\n"
    )
    sc = Scenario.from_file(p)
    base = PRESETS["baseline-disrupted"].disruptions
    assert base is not None
    assert sc.disruptions == base.replace(human_edge_sigma=0.4, pause_minutes=(2.0, 3.0), cancel_share=0.05)
    assert Scenario.from_dict(sc.to_dict()) == sc
    assert "disruptions" not in BASELINE.to_dict()  # a nominal scenario keeps the dict it had
    j = tmp_path / "j.json"
    j.write_text('{"name": "j", "disruptions": {"agv_faults_per_day": 2, "agv_fault_minutes": 30}}')
    assert Scenario.from_file(j).disruptions == Disruptions(agv_faults_per_day=2, agv_fault_minutes=30.0)
    bad = {
        "colour = 1": "unknown key(s) colour",
        "human_edge_sigma = -0.1": "human_edge_sigma must lie in [0, 3]",
        "agv_pause_probability = 1.5": "agv_pause_probability must lie in [0, 1]",
        "pause_minutes = [3, 1]": "pause_minutes must be [min, max] with 0 < min <= max",
        "pause_minutes = [1, 6]": "pause_minutes must not exceed one epoch",
        "pause_minutes = 2": "pause_minutes must be [min, max] minutes",
        "agv_faults_per_day = 1.5": "agv_faults_per_day must be an integer",
        "human_break_minutes = 0": "human_break_minutes must be a positive number of minutes",
        'cancel_share = "some"': "cancel_share must be a finite number",
    }
    for line, msg in bad.items():
        p.write_text(f'name = "bad"\n[disruptions]\n{line}\n')
        with pytest.raises(ScenarioError, match=re.escape(f"scenario 'bad': disruptions: {msg}")):
            Scenario.from_file(p)
    with pytest.raises(ScenarioError, match="disruptions: must be a table"):
        Scenario.from_dict({"name": "x", "disruptions": 3})


def test_the_preset_is_listed_and_kept_out_of_the_service_and_the_model_key() -> None:
    """baseline-disrupted is the baseline plus the issue's disruptions, listed by `sim_client scenarios`; neither the
    service's warehouse nor the NeurADP key sees them, so the shipped baseline model serves it."""
    from app.policies.neuradp.model import check_model, read_model, scenario_key
    from sim_client.cli import app
    from sim_client.transports import warehouse_definition

    sc = PRESETS["baseline-disrupted"]
    assert (
        sc.battery_reserve == DEFAULT_BATTERY_RESERVE
    )  # the service's default reserve (docs/results.md, "The real floor")
    assert sc.replace(disruptions=None, name="baseline", description="", battery_reserve=0.0) == BASELINE
    assert sc.disruptions == Disruptions(0.25, 0.06, 0.05, 0.0, (1.0, 4.0), 1, 60.0, 1, 30.0, 0.01)
    res = CliRunner().invoke(app, ["scenarios"], env={"COLUMNS": "400"})
    assert res.exit_code == 0 and "baseline-disrupted" in res.output
    wh = Warehouse.from_scenario(sc)
    fleet = generate_fleet(wh, 0, 0)
    definition = warehouse_definition(wh, EpochState(wh, 0, 0.0, tuple(fleet), ()), "hf-20", None, "w")
    assert "disruptions" not in str(definition) and "sigma" not in str(definition)
    assert scenario_key(wh) == scenario_key(Warehouse.from_scenario(BASELINE)) | {"name": "baseline-disrupted"}
    net, meta = read_model(None)
    check_model(net, meta, wh)  # the shipped baseline model is accepted (raises otherwise)


# ------------------------------------------------------------------ through the service
def test_a_disrupted_day_through_the_embedded_service() -> None:
    """A disrupted day through the embedded service: every epoch answered (status, cancellations sent), no AGV < 0 %."""
    from sim_client.transports import make_dispatcher

    sc = SHORT.replace(horizon_minutes=150.0)
    wh = Warehouse.from_scenario(sc)
    epochs, fleet = _day(sc, wh, 2, 1)
    bodies: list[dict] = []
    with make_dispatcher("hf-20", "embedded") as disp:
        original = disp.epoch_body

        def keep(state: EpochState) -> dict:
            body = original(state)
            bodies.append(body)
            return body

        disp.epoch_body = keep  # type: ignore[method-assign]
        r = simulate_day(wh, disp, epochs, fleet, day=1)
        assert len(disp.latencies_ms) == sc.epochs
    assert r.agvs_below_zero == 0 and r.min_agv_battery >= 0
    statuses = {t.get("status") for b in bodies for t in b["workers"]}
    assert {"offline", "break", "available"} <= statuses
    assert 0 < sum(len(b.get("cancelled", ())) for b in bodies) <= r.cancelled  # the rest: after the last epoch
    assert r.filled > 0 and r.pauses > 0 and math.isfinite(r.mean_delivery_minutes)
