"""The day bound (sim_client/bound.py): never below what any policy fills, exact where it should be."""

from __future__ import annotations

import itertools

import numpy as np
import pytest

from app.domain.dynamics import advance, apply_action
from app.domain.layout import grid_layout
from app.domain.model import CHARGE, HOLD, Action, ActionKind, Order, Worker, WorkerKind
from app.domain.params import PRESETS, Scenario
from app.domain.warehouse import Warehouse
from app.policies.base import EpochState
from app.policies.registry import make_policy
from sim_client.arrivals import OrderGenerator
from sim_client.bound import day_bound, idle_positions
from sim_client.bound_shares import idle_nodes, share_bound, trip_shares
from sim_client.fleet import generate_fleet
from sim_client.simulator import simulate_day

LAYOUT = grid_layout(4, 4)  # shelf nodes 4..11, drop-off 0, chargers 3 and 12


def _wh(epochs: int, **kw: object) -> Warehouse:
    sc = Scenario(name="tiny", horizon_minutes=5.0 * epochs, **kw)  # type: ignore[arg-type]
    return Warehouse(LAYOUT, sc)


def _step(wh: Warehouse, w: Worker, a: Action, now: float) -> tuple[Worker, int]:
    step = advance(wh, apply_action(wh, w, a), now, wh.scenario.epoch_minutes)
    return step.worker, sum(1 for o, at in step.delivered if at <= o.deadline + 1e-9)


def _finish(wh: Warehouse, workers: tuple[Worker, ...], t: float) -> int:
    """Orders filled while the workers finish their routes after the horizon (as the simulator does)."""
    filled = 0
    while any(not w.idle for w in workers):
        nxt = []
        for w in workers:
            if w.idle:
                nxt.append(w)
                continue
            step = advance(wh, w.with_(charging=False), t, wh.scenario.epoch_minutes)
            filled += sum(1 for o, at in step.delivered if at <= o.deadline + 1e-9)
            nxt.append(step.worker)
        workers = tuple(nxt)
        t += wh.scenario.epoch_minutes
    return filled


def best_fill(wh: Warehouse, epochs: list[list[Order]], fleet: list[Worker]) -> int:
    """The most orders any sequence of valid decisions fills (exhaustive search over joint actions)."""
    dt = wh.scenario.epoch_minutes

    def go(e: int, workers: tuple[Worker, ...]) -> int:
        if e == len(epochs):
            return _finish(wh, workers, e * dt)
        state = EpochState(wh, e, e * dt, workers, tuple(epochs[e]))
        per_worker: list[list[Action]] = []
        for i, w in enumerate(workers):
            opts = state.options[i]
            acts = [Action(ActionKind.ASSIGN, opts.batch(j)) for j in range(len(opts))]
            if state.hold_ok[i]:
                acts.append(HOLD)
            if w.kind is WorkerKind.AGV and w.idle:
                acts.append(CHARGE)
            per_worker.append(acts)
        best = 0
        for combo in itertools.product(*per_worker):
            ids = [o.id for a in combo for o in a.orders]
            if len(ids) != len(set(ids)):
                continue
            nxt, filled = [], 0
            for w, a in zip(workers, combo, strict=True):
                nw, f = _step(wh, w, a, e * dt)
                nxt.append(nw)
                filled += f
            best = max(best, filled + go(e + 1, tuple(nxt)))
        return best

    return go(0, tuple(fleet))


def _orders(e: int, nodes: list[int], delay: float, human_only: tuple[int, ...] = ()) -> list[Order]:
    return [Order(f"{e}-{j}", n, 5.0 * e, 5.0 * e + delay, human_only=j in human_only) for j, n in enumerate(nodes)]


def _fleet(rng: np.random.Generator, shelves: list[int], cap_h: int, battery: tuple[int, int]) -> list[Worker]:
    """A human of capacity ``cap_h`` and an AGV of 2 on random shelves, the AGV's battery drawn from ``battery``."""
    return [
        Worker("h0", WorkerKind.HUMAN, cap_h, int(rng.choice(shelves))),
        Worker("a0", WorkerKind.AGV, 2, int(rng.choice(shelves)), battery=float(rng.integers(*battery))),
    ]


def _random_day(seed: int) -> tuple[Warehouse, list[list[Order]], list[Worker]]:
    """3 epochs of 2-4 orders (30 % human-only), tight deadlines, a human of capacity 1 and an AGV of 2."""
    rng = np.random.default_rng(seed)
    delay = float(rng.choice([5.0, 7.5]))
    wh = _wh(3, humans=1, agvs=1, max_delay=delay, human_only_share=0.3, human_capacity=1)
    shelves = list(LAYOUT.shelf_nodes)
    epochs = []
    for e in range(3):
        k = int(rng.integers(2, 5))
        ho = tuple(j for j in range(k) if rng.random() < 0.3)
        epochs.append(_orders(e, [int(x) for x in rng.choice(shelves, size=k)], delay, ho))
    return wh, epochs, _fleet(rng, shelves, 1, (20, 101))


@pytest.mark.parametrize("seed", range(8))
def test_bound_is_at_least_the_exhaustive_optimum_on_random_tiny_days(seed: int) -> None:
    """On random tiny days no sequence of valid decisions fills more orders than the bound."""
    wh, epochs, fleet = _random_day(seed)
    opt = best_fill(wh, epochs, fleet)
    b = day_bound(wh, epochs, fleet)
    assert b.seen == sum(len(e) for e in epochs)
    assert opt <= b.bound <= b.seen


def test_bound_is_exact_on_a_tiny_day_where_capacity_binds() -> None:
    """A tiny day on which the best policy loses orders (capacity and deadlines bind): the bound equals it."""
    wh, epochs, fleet = _random_day(4)
    opt = best_fill(wh, epochs, fleet)
    b = day_bound(wh, epochs, fleet)
    assert opt == b.bound < b.seen


def test_bound_equals_the_orders_when_nothing_binds() -> None:
    """One order every other epoch, each reachable in time: the bound, the optimum and the orders seen agree."""
    wh = _wh(5, humans=1, agvs=0)
    epochs = [_orders(0, [5], 15.0), [], _orders(2, [9], 15.0), [], _orders(4, [6], 15.0)]
    fleet = [Worker("h0", WorkerKind.HUMAN, 2, 0)]
    b = day_bound(wh, epochs, fleet)
    assert best_fill(wh, epochs, fleet) == b.bound == 3


def test_bound_counts_the_capacity_of_one_epoch() -> None:
    """Three orders at one epoch for one human of capacity 1: only one can be taken, and the bound says 1."""
    wh = _wh(1, humans=1, agvs=0, human_capacity=1)
    epochs = [_orders(0, [4, 5, 6], 15.0)]
    fleet = [Worker("h0", WorkerKind.HUMAN, 1, 4)]
    b = day_bound(wh, epochs, fleet)
    assert best_fill(wh, epochs, fleet) == b.bound == 1


def test_bound_respects_human_only_orders_and_deadlines() -> None:
    """Human-only orders for an AGV-only fleet, and an order too far for its deadline, count zero."""
    wh = _wh(2, humans=0, agvs=1)
    epochs = [_orders(0, [5, 9], 15.0, human_only=(0, 1)), []]
    fleet = [Worker("a0", WorkerKind.AGV, 2, 5, battery=100.0)]
    b = day_bound(wh, epochs, fleet)
    assert best_fill(wh, epochs, fleet) == b.bound == 0
    wh2 = _wh(1, humans=1, agvs=0, max_delay=1.0)  # node 11 is 3 + 2 = 5 hops (2.5 min) from the drop-off
    epochs2 = [_orders(0, [11], 1.0)]
    b2 = day_bound(wh2, epochs2, [Worker("h0", WorkerKind.HUMAN, 2, 11)])
    assert b2.bound == 0 and b2.unreachable == 1


def test_trip_shares_never_exceed_a_tour() -> None:
    """The node shares of a capacity-2 kind sum to at most the shortest tour of every pair and single node."""
    wh = Warehouse.from_scenario(PRESETS["baseline"])
    T = wh.minutes[WorkerKind.AGV]
    start = T[idle_nodes(wh, WorkerKind.AGV), :].min(axis=0)
    home = T[:, wh.dropoff]
    nodes = list(wh.layout.shelf_nodes)
    pi = trip_shares(T, start, home, nodes, 2)
    for a in nodes:
        assert pi[a] <= start[a] + home[a] + 1e-9
        for b in nodes:
            tour = min(start[a] + T[a, b] + home[b], start[b] + T[b, a] + home[a])
            assert pi[a] + pi[b] <= tour + 1e-6 or a == b


def test_trip_shares_of_capacity_3_never_exceed_a_tour_of_three() -> None:
    """Capacity-3 shares (2/3 of the pair shares) sum to at most the shortest tour of every triple of nodes."""
    wh = Warehouse.from_scenario(PRESETS["capacity-a2-h3"])
    T = wh.minutes[WorkerKind.HUMAN]
    start = T[idle_nodes(wh, WorkerKind.HUMAN), :].min(axis=0)
    home = T[:, wh.dropoff]
    nodes = list(wh.layout.shelf_nodes)
    pi = trip_shares(T, start, home, nodes, 3)
    for a, b, c in itertools.combinations(nodes, 3):
        tour = min(start[x] + T[x, y] + T[y, z] + home[z] for x, y, z in itertools.permutations((a, b, c)))
        assert pi[a] + pi[b] + pi[c] <= tour + 1e-6


def test_bound_holds_for_the_benchmark_policies_on_a_generated_day() -> None:
    """On the first six hours of a generated baseline day the bound lies between what HF-20 fills and the orders
    seen."""
    sc = PRESETS["baseline"].replace(horizon_minutes=360.0)  # the bound holds over any horizon; a whole day costs 4x
    wh = Warehouse.from_scenario(sc)
    epochs = OrderGenerator(sc, 0).day(3)
    fleet = generate_fleet(wh, 0, 3)
    b = day_bound(wh, epochs, fleet, day=3)
    res = simulate_day(wh, make_policy("hf-20"), epochs, fleet, day=3)
    assert res.filled <= b.bound <= b.seen == res.seen


def _random_day2(seed: int) -> tuple[Warehouse, list[list[Order]], list[Worker]]:
    """3 short epochs, a human of capacity 1-3 and an AGV that must charge (slow, fast-draining, low battery)."""
    rng = np.random.default_rng(100 + seed)
    delay = float(rng.choice([5.0, 7.5]))
    cap_h = int(rng.integers(1, 4))
    wh = _wh(
        3,
        humans=1,
        agvs=1,
        max_delay=delay,
        human_capacity=cap_h,
        agv_edge_minutes=float(rng.choice([0.5, 1.0])),
        battery_drain=4.0,
        charge_rate=20.0,
    )
    shelves = list(LAYOUT.shelf_nodes)
    epochs = [_orders(e, [int(x) for x in rng.choice(shelves, size=int(rng.integers(2, 4)))], delay) for e in range(3)]
    return wh, epochs, _fleet(rng, shelves, cap_h, (15, 40))


@pytest.mark.parametrize("seed", range(6))
def test_bound_is_at_least_the_exhaustive_optimum_when_charging_and_triples_matter(seed: int) -> None:
    """On tiny days where the AGV must charge and the human may carry three orders, no valid play fills more than the
    bound."""
    wh, epochs, fleet = _random_day2(seed)
    opt = best_fill(wh, epochs, fleet)
    b = day_bound(wh, epochs, fleet)
    assert opt <= b.bound <= b.seen


def test_bound_counts_whole_epochs_per_trip() -> None:
    """A human busy for two epochs with a far order cannot take the next epoch's: the bound says so, the share LP does
    not."""
    wh = _wh(3, humans=1, agvs=0, human_capacity=1, human_edge_minutes=1.0)
    # node 4 is 1 hop from the drop-off; node 11 (row 2, col 3) 5 hops: a 10-minute trip; node 7 4 hops
    epochs = [_orders(0, [4], 15.0), _orders(1, [11], 15.0), _orders(2, [7], 15.0)]
    fleet = [Worker("h0", WorkerKind.HUMAN, 1, 0)]
    b = day_bound(wh, epochs, fleet)
    assert best_fill(wh, epochs, fleet) == b.bound == 2
    assert share_bound(wh, epochs, fleet).bound == 3


def test_bound_refuses_capacities_it_does_not_enumerate() -> None:
    """A capacity above 3 is refused with a message naming it, not bounded wrongly."""
    wh = _wh(1, humans=1, agvs=0, human_capacity=4)
    with pytest.raises(ValueError, match="capacity 4"):
        day_bound(wh, [_orders(0, [4], 15.0)], [Worker("h0", WorkerKind.HUMAN, 4, 0)])


def _peak(name: str, day: int, start: int = 170, n: int = 36) -> tuple[Warehouse, list[list[Order]], list[Worker]]:
    """``n`` epochs of a generated day from epoch ``start`` on (its busiest hours), moved to minute 0.

    ``name``: a preset, or ``<preset>@authors`` for it under the authors' semantics.
    """
    preset, _, semantics = name.partition("@")
    sc = PRESETS[preset] if not semantics else PRESETS[preset].replace(semantics=semantics)
    wh = Warehouse.from_scenario(sc)
    shift = start * sc.epoch_minutes
    days = OrderGenerator(sc, 0).day(day)[start : start + n]
    epochs = [[Order(o.id, o.node, o.arrival - shift, o.deadline - shift, o.human_only) for o in e] for e in days]
    return wh, epochs, generate_fleet(wh, 0, day)


def test_column_generation_reaches_the_lp_over_every_trip() -> None:
    """At the baseline's peak, pricing trips in gives the LP optimum of the model that holds every trip from the
    start."""
    wh, epochs, fleet = _peak("baseline", 1, n=24)
    gen = day_bound(wh, epochs, fleet, batch=300)
    full = day_bound(wh, epochs, fleet, generate=False)
    assert gen.columns < full.columns
    assert gen.lp == pytest.approx(full.lp, abs=1e-5)
    assert gen.bound == full.bound


def test_bound_holds_every_policy_at_the_peak_and_is_tighter_than_the_share_bound() -> None:
    """Three peak hours of a baseline day: HF-20, Myopic-ILP and NeurADP fill at most the bound, which lies below the
    old one."""
    wh, epochs, fleet = _peak("baseline", 2)
    b = day_bound(wh, epochs, fleet)
    old = share_bound(wh, epochs, fleet)
    fills = {}
    for name, kw in (("hf-20", {}), ("myopic-ilp", {"time_limit_s": 1.0}), ("neuradp", {"warehouse": wh})):
        fills[name] = simulate_day(wh, make_policy(name, **kw), epochs, fleet).filled
    assert max(fills.values()) <= b.bound < old.bound <= b.seen
    again = day_bound(wh, epochs, fleet)
    assert (again.bound, again.lp, again.columns) == (b.bound, b.lp, b.columns)


@pytest.mark.parametrize("name", ["capacity-a2-h3", "speed-h0.5-a1", "baseline@authors"])
def test_bound_holds_the_heuristic_on_peaks_of_sensitivity_rows(name: str) -> None:
    """Three peak hours with humans of capacity 3 (triples), slow AGVs (two idle levels) or the authors' rules: HF-20
    fills at most the bound."""
    wh, epochs, fleet = _peak(name, 0)
    b = day_bound(wh, epochs, fleet)
    res = simulate_day(wh, make_policy("hf-20"), epochs, fleet)
    assert res.filled <= b.bound <= b.seen


def test_idle_positions_follow_the_movement_rules() -> None:
    """An idle AGV leaves the baseline's drop-off only for the charger (one epoch away); slow AGVs also stop halfway."""
    base = idle_positions(Warehouse.from_scenario(PRESETS["baseline"]))
    assert base == {(0, -1, 0.0): 0, (9, -1, 0.0): 1}
    slow = idle_positions(Warehouse.from_scenario(PRESETS["speed-h0.5-a1"]))
    assert slow == {(0, -1, 0.0): 0, (5, -1, 0.0): 1, (9, -1, 0.0): 2}
