"""10x the paper's warehouse: layouts with several drop-offs, the scale presets and the scale pruning."""

from __future__ import annotations

import json

import numpy as np
import pytest
import torch

from app.domain.feasibility import EpochOrders, allot_orders, enumerate_batches
from app.domain.layout import Layout, LayoutError, load_layout
from app.domain.model import Order, Worker, WorkerKind
from app.domain.params import BASELINE, scenario
from app.domain.warehouse import Warehouse
from app.policies.base import EpochState, validate_decision
from app.policies.ilp import WorkerChoices, solve_assignment
from app.policies.myopic import NEAREST_ORDERS, MyopicILP
from app.policies.neuradp.model import ModelConfig, ValueNet, layout_fingerprint
from app.policies.neuradp.policy import NeurADPPolicy
from sim_client.arrivals import OrderGenerator
from sim_client.fleet import generate_fleet


def _two_drops() -> dict:
    """A line 0-1-2-3-4: drop-offs at both ends, shelves 1 and 3, a charger in the middle."""
    return {
        "name": "line",
        "nodes": [
            {"id": 0, "kind": "dropoff"},
            {"id": 1, "kind": "shelf"},
            {"id": 2, "kind": "charger"},
            {"id": 3, "kind": "shelf"},
            {"id": 4, "kind": "dropoff"},
        ],
        "edges": [[0, 1], [1, 2], [2, 3], [3, 4]],
    }


def test_every_dropoff_node_is_a_dropoff_and_routes_end_at_the_nearest() -> None:
    """Without a dropoff key every node of kind dropoff is one; each node's nearest drop-off and distance to it are
    right."""
    lay = Layout.from_dict(_two_drops())
    assert lay.dropoffs == (0, 4) and lay.dropoff == 0
    assert list(lay.nearest_dropoff) == [0, 0, 0, 4, 4]  # node 2: a tie, the first listed
    assert list(lay.to_dropoff) == [0.0, 1.0, 2.0, 1.0, 0.0]
    wh = Warehouse(lay, BASELINE.replace(layout="line", humans=1, agvs=0))
    w = Worker("h", WorkerKind.HUMAN, 2, 2)
    opts = enumerate_batches(wh, w, EpochOrders.of([Order("a", 3, 0.0, 15.0)]), 0.0)
    assert float(opts.minutes[0]) == pytest.approx(1.0)  # 2 -> 3 -> drop-off 4: two edges of 0.5 min


def test_dropoffs_json_round_trip_and_one_dropoff_layouts_keep_their_dict() -> None:
    """A layout with several drop-offs survives JSON; a one-drop-off layout's dict (and model fingerprint) has no
    dropoffs key."""
    lay = load_layout("grid-20x20")
    back = Layout.from_dict(json.loads(json.dumps(lay.to_dict())))
    assert back == lay and back.dropoffs == lay.dropoffs and len(lay.dropoffs) == 3
    base = load_layout("grid-10x10")
    assert "dropoffs" not in base.to_dict()
    # the fingerprints models trained before several drop-offs existed were saved with
    assert layout_fingerprint(Warehouse.from_scenario(BASELINE)) == "105477ad41fb7b84"
    assert layout_fingerprint(Warehouse.from_scenario(scenario("corridors"))) == "66e80ac5322f7239"


@pytest.mark.parametrize(
    ("change", "needle"),
    [
        ({"dropoffs": [1]}, "is not of kind 'dropoff'"),
        ({"dropoffs": [0, 9]}, "unknown node 9"),
        ({"dropoffs": []}, "non-empty list"),
        ({"dropoff": 4, "dropoffs": [0, 4]}, "must be the first"),
        ({"dropoffs": [0, 0]}, "twice"),
    ],
)
def test_bad_dropoffs_are_rejected(change: dict, needle: str) -> None:
    """Drop-off lists naming a non-drop-off, an unknown node, nothing, a wrong first or a node twice are refused by
    name."""
    with pytest.raises(LayoutError, match=needle):
        Layout.from_dict({**_two_drops(), **change})


@pytest.mark.parametrize(
    ("name", "workers", "nodes", "drops"), [("scale-50x100", 50, 400, 3), ("scale-100x200", 100, 900, 5)]
)
def test_scale_presets_build(name: str, workers: int, nodes: int, drops: int) -> None:
    """The scale presets build a warehouse of the stated size whose generated days average about 2 orders per worker and
    epoch."""
    sc = scenario(name)
    wh = Warehouse.from_scenario(sc)
    assert sc.workers == workers and wh.layout.n == nodes and len(wh.layout.dropoffs) == drops
    assert len(wh.layout.chargers) >= 4
    per_epoch = np.mean([len(e) for e in OrderGenerator(sc, 0).day(0)])
    assert 1.8 * workers <= per_epoch <= 2.1 * workers
    assert np.isfinite(wh.layout.to_dropoff).all()


def _epoch(name: str, epoch: int = 168) -> EpochState:
    sc = scenario(name)
    wh = Warehouse.from_scenario(sc)
    orders = OrderGenerator(sc, 0).day(0)[epoch]
    return EpochState(wh, epoch, epoch * sc.epoch_minutes, tuple(generate_fleet(wh, 0, 0)), tuple(orders))


def test_allotment_spreads_orders_over_workers_standing_together() -> None:
    """Workers on one node get different orders from the allotment, each at most per_worker, each order at most m
    workers."""
    wh = Warehouse.from_scenario(scenario("scale-50x100"))
    workers = [Worker(f"h{i}", WorkerKind.HUMAN, 2, 0) for i in range(6)]
    orders = [Order(f"o{k}", int(n), 0.0, 15.0) for k, n in enumerate(wh.layout.shelf_nodes[:40])]
    eo = EpochOrders.of(orders)
    singles = [enumerate_batches(wh, w, eo, 0.0, max_size=1) for w in workers]
    allotted = allot_orders(singles, len(orders), 5)
    assert all(len(a) == 5 for a in allotted)
    counts = np.bincount(np.concatenate(allotted), minlength=len(orders))
    assert counts.max() <= 2  # m = max(2, ceil(6 * 5 / reachable))
    assert len(set(np.concatenate(allotted).tolist())) >= 15  # not the same five for everyone


def test_options_for_is_exact_at_the_paper_size() -> None:
    """At most NEAREST_ORDERS orders in an epoch: the pruned options are the exact enumeration itself."""
    st = _epoch("baseline")
    assert len(st.orders) <= NEAREST_ORDERS
    assert st.options_for(NEAREST_ORDERS) is st.options


def test_column_cap_only_bites_above_the_limit() -> None:
    """max_columns leaves a model under the limit exact and caps each worker's batches above it."""
    rng = np.random.default_rng(0)
    ws = [
        WorkerChoices([(int(a),) for a in rng.choice(30, 12, replace=False)], rng.uniform(1, 10, 12)) for _ in range(10)
    ]
    exact = solve_assignment(ws)
    assert solve_assignment(ws, max_columns=120).choices == exact.choices
    capped = solve_assignment(ws, max_columns=80)  # 80 // 10 = 8 per worker
    best8 = [set(np.argsort(-w.batch_scores, kind="stable")[:8].tolist()) for w in ws]
    assert all(k != "assign" or j in best8[i] for i, (k, j) in enumerate(capped.choices))
    assert capped.objective <= exact.objective + 1e-9


@pytest.mark.parametrize("name", ["scale-50x100", "scale-100x200"])
def test_a_peak_decision_at_scale_is_feasible(name: str) -> None:
    """Myopic-ILP and NeurADP answer a peak epoch of the scale preset with a valid decision that assigns orders, within
    the solver's bound."""
    st = _epoch(name)
    wh = st.warehouse
    torch.manual_seed(0)
    net = ValueNet(ModelConfig.for_warehouse(wh))
    torch.nn.init.normal_(net.mlp[-1].weight, std=0.05)
    for pol in (MyopicILP(time_limit_s=2.0), NeurADPPolicy(net, time_limit_s=2.0)):
        fresh = EpochState(wh, st.epoch, st.now, st.workers, st.orders)
        d = pol.decide(fresh)
        actions = validate_decision(wh, fresh, d)
        assert (
            sum(len(a.orders) for a in actions.values()) >= scenario(name).workers // 2
        )  # at least one order per two workers
        if not d.fallback:  # (whether the search finds a solution in time depends on the machine)
            # CP-SAT scales float coefficients to integers: its bound and the objective agree to ~1e-9 relative
            assert (
                d.bound is not None
                and d.objective is not None
                and d.bound >= d.objective - 1e-6 * max(1.0, abs(d.objective))
            )


def _greedy_reference(workers: list[WorkerChoices]) -> list[tuple[str, int]]:
    """The greedy rule spelled out: candidates by (-gain, worker, batch), take what still fits."""
    cands = []
    for wi, wc in enumerate(workers):
        kind, base = wc.default
        cands += [(float(s) - base, wi, "assign", j) for j, s in enumerate(wc.batch_scores)]
        if wc.charge_score is not None and kind == "hold":
            cands.append((wc.charge_score - base, wi, "charge", -1))
    cands.sort(key=lambda c: (-c[0], c[1], c[3]))
    out, done, used = [(wc.default[0], -1) for wc in workers], set(), set()
    for gain, wi, kind, j in cands:
        if gain <= 0 or wi in done:
            continue
        orders = [int(o) for o in workers[wi].batches[j] if o >= 0] if kind == "assign" else []
        if any(o in used for o in orders):
            continue
        used.update(orders)
        out[wi] = (kind, j)
        done.add(wi)
    return out


@pytest.mark.parametrize("seed", range(5))
def test_greedy_assignment_follows_the_rule(seed: int) -> None:
    """The vectorised greedy answer equals the rule spelled out, on random workers with ties, charges and no-hold
    AGVs."""
    from app.policies.ilp import greedy_assignment

    rng = np.random.default_rng(seed)
    ws = []
    for _ in range(12):
        m = int(rng.integers(0, 8))
        batches = np.full((m, 2), -1, dtype=np.int64)
        for j in range(m):
            k = int(rng.integers(1, 3))
            batches[j, :k] = rng.choice(10, k, replace=False)
        scores = rng.integers(-3, 6, m).astype(np.float64)  # integers: many ties
        hold_ok = bool(rng.random() < 0.8)
        charge = float(rng.integers(-1, 3)) if (not hold_ok or rng.random() < 0.5) else None
        ws.append(WorkerChoices(batches, scores, 0.0, charge, hold_ok))
    choices, _ = greedy_assignment(ws)
    assert choices == _greedy_reference(ws)


def test_explain_names_orders_left_out_by_the_pruning() -> None:
    """With more than NEAREST_ORDERS orders, an order feasible for a worker but in no worker's candidates is explained
    as pruned."""
    from app.engine.explain import explain_epoch

    wh = Warehouse.from_scenario(BASELINE)
    workers = (Worker("h0", WorkerKind.HUMAN, 2, 0), Worker("h1", WorkerKind.HUMAN, 2, 0))
    orders = tuple(Order(f"o{k}", int(n), 0.0, 15.0) for k, n in enumerate(wh.layout.shelf_nodes[:40]))
    st = EpochState(wh, 0, 0.0, workers, orders)
    pol = MyopicILP()
    d = pol.decide(st)
    actions = validate_decision(wh, st, d)
    out = explain_epoch(pol, st, actions, d)
    candidates = {st.orders[int(i)].id for o in st.options_for(NEAREST_ORDERS) for i in o.members[: len(o), 0]}
    pruned = {u["order_id"] for u in out["unassigned"] if u["reason"] == "pruned"}
    assert pruned and not pruned & candidates
    feasible = {st.orders[int(i)].id for o in st.options for i in o.members[: len(o), 0]}
    assert pruned <= feasible
