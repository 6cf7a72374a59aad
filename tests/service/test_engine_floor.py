"""The engine on a real floor: what a WMS reports that can happen is accepted and re-planned from, the rest refused."""

from __future__ import annotations

from dataclasses import replace
from pathlib import Path

import pytest

from app.domain.dynamics import advance, pick_order, walk
from app.domain.feasibility import EpochOrders, enumerate_batches, hold_allowed
from app.domain.model import Order, Worker, WorkerKind, WorkerStatus
from app.domain.params import Scenario
from app.domain.warehouse import Warehouse
from app.engine.config import build_config
from app.engine.core import Delivery, EpochInput, OrderIn, PolicyBox, Telemetry, WarehouseEngine
from app.engine.errors import FleetConflict, InputError, NotFound
from app.policies.registry import make_policy
from sim_client.transports import embedded_client

FLEET = [
    {"id": "h1", "kind": "human", "node": 11},
    {"id": "h2", "kind": "human", "node": 12},
    {"id": "a1", "kind": "agv", "node": 25, "battery": 80},
]


def _engine(policy: str = "myopic-ilp", **extra: object) -> WarehouseEngine:
    cfg = build_config({"id": "w", "layout": "grid-10x10", "fleet": FLEET, "policy": {"name": policy}, **extra})
    return WarehouseEngine(cfg, PolicyBox(make_policy(policy)))


def _step(eng: WarehouseEngine, inp: EpochInput, explain: bool = False) -> dict:
    result = eng.step(inp, explain=explain)
    eng.state = result.state
    return result.response


def _decision(answer: dict, wid: str) -> dict:
    return next(d for d in answer["decisions"] if d["worker_id"] == wid)


def _holder(eng: WarehouseEngine, oid: str) -> tuple[str, str] | None:
    for w in eng.state.workers:
        if any(o.id == oid for o in w.pending):
            return w.id, "pending"
        if any(o.id == oid for o in w.onboard):
            return w.id, "onboard"
    return None


def _assigned(eng: WarehouseEngine) -> dict:
    """Epoch 0 with three orders; every worker but the idle ones gets some."""
    return _step(eng, EpochInput(0, 0.0, (OrderIn("o1", 33), OrderIn("o2", 47), OrderIn("o3", 58))))


def test_a_worker_slower_than_nominal_is_accepted_and_flagged_delayed() -> None:
    """A to_next longer than the nominal edge is planned from, and the worker is flagged delayed (its drop-off is
    later)."""
    eng = _engine()
    answer = _assigned(eng)
    busy = next(d for d in answer["decisions"] if d["route"])
    w = next(x for x in eng.state.workers if x.id == busy["worker_id"])
    first = w.pending[0].node
    nxt = int(eng.wh.next_hop_list[w.node][first])
    # after 5 minutes the worker has not left its start: it is still on its first edge, 4.9 minutes from its end
    tel = Telemetry(w.id, w.node, nxt, 4.9, battery=w.battery if w.is_agv else None)
    answer = _step(eng, EpochInput(1, 5.0, (), (tel,)))
    d = _decision(answer, w.id)
    assert d["delayed"] is True
    assert d["dropoff_eta"] > busy["dropoff_eta"]
    assert [s["order_id"] for s in d["route"]] and d["route"][0]["eta"] >= 5.0 + 4.9 - 1e-9


def test_a_pick_by_another_worker_moves_the_order_to_the_picker() -> None:
    """An order given to one worker and picked by another goes on board the picker; the other's route loses it and is
    flagged."""
    eng = _engine()
    _assigned(eng)
    oid, (owner, _) = next((o.id, _holder(eng, o.id)) for w in eng.state.workers for o in w.pending)
    picker = next(w for w in eng.state.workers if w.id != owner and w.kind is WorkerKind.HUMAN and w.free > 0)
    node = next(o.node for w in eng.state.workers for o in w.pending if o.id == oid)
    answer = _step(eng, EpochInput(1, 5.0, (), (Telemetry(picker.id, node, picked=(oid,)),)))
    assert _holder(eng, oid) == (picker.id, "onboard")
    assert eng.state.orders[oid].status == "picked" and eng.state.orders[oid].worker_id == picker.id
    assert _decision(answer, owner)["rerouted"] is True
    assert oid not in [s["order_id"] for s in _decision(answer, owner)["route"]]


def test_a_delivery_without_its_pick_implies_the_pick() -> None:
    """A delivery reported for an order still planned (never reported picked) closes it as delivered at its minute."""
    eng = _engine()
    _assigned(eng)
    w = next(x for x in eng.state.workers if x.pending)
    oid = w.pending[0].id
    _step(
        eng,
        EpochInput(
            1, 5.0, (), (Telemetry(w.id, 0, battery=w.battery if w.is_agv else None, delivered=(Delivery(oid, 4.0),)),)
        ),
    )
    rec = eng.state.orders[oid]
    assert rec.status == "delivered" and rec.delivered_at == 4.0 and rec.picked_at is not None
    assert _holder(eng, oid) is None


def test_what_cannot_happen_is_refused_naming_the_field() -> None:
    """An unknown order, one on board another worker, one claimed by two workers and a non-adjacent next node are
    422s."""
    eng = _engine()
    _assigned(eng)
    w = next(x for x in eng.state.workers if x.pending)
    other = next(x for x in eng.state.workers if x.id != w.id and x.kind is WorkerKind.HUMAN)
    oid = w.pending[0].id
    cases = [
        (Telemetry(other.id, other.node, picked=("nope",)), ("body", "workers", 0, "picked"), "unknown order"),
        (Telemetry(other.id, 11, 99, 1.0), ("body", "workers", 0, "next_node"), "no edge"),
    ]
    for tel, loc, words in cases:
        with pytest.raises(InputError) as exc:
            eng.step(EpochInput(1, 5.0, (), (tel,)))
        assert exc.value.errors[0][0] == loc and words in exc.value.errors[0][1]
    both = (Telemetry(w.id, w.node, picked=(oid,), battery=w.battery), Telemetry(other.id, other.node, picked=(oid,)))
    with pytest.raises(InputError, match="also reported by worker"):
        eng.step(EpochInput(1, 5.0, (), both))
    _step(eng, EpochInput(1, 5.0, (), (Telemetry(w.id, w.node, picked=(oid,), battery=w.battery),)))
    with pytest.raises(InputError, match="on board worker"):
        eng.step(EpochInput(2, 10.0, (), (Telemetry(other.id, other.node, picked=(oid,)),)))


def test_an_offline_worker_gets_no_order_and_its_unpicked_orders_are_replanned_or_released() -> None:
    """An AGV reported offline holds, gets no new order, stands still, and each of its unpicked orders goes to another
    worker in the same epoch or is released with reason worker_unavailable; back to available it is planned again."""
    eng = _engine()
    _assigned(eng)
    agv = next(w for w in eng.state.workers if w.kind is WorkerKind.AGV)
    had = [o.id for o in agv.pending]
    assert had, "the AGV should have been given orders at epoch 0"
    inp = EpochInput(
        1, 1.0, (OrderIn("n1", 44),), (Telemetry(agv.id, agv.node, battery=agv.battery, status=WorkerStatus.OFFLINE),)
    )
    answer = _step(eng, inp, explain=True)
    d = _decision(answer, agv.id)
    assert d["action"] == "hold" and d["new_order_ids"] == [] and d["route"] == [] and d["status"] == "offline"
    given = {o for x in answer["decisions"] for o in x["new_order_ids"]}
    for oid in had:
        assert oid in given or oid in answer["unassigned_order_ids"]
        if oid in answer["unassigned_order_ids"]:
            why = next(u for u in answer["explanation"]["unassigned"] if u["order_id"] == oid)
            assert why["reason"] == "worker_unavailable"
    frozen = next(w for w in eng.state.workers if w.id == agv.id)
    assert advance(eng.wh, frozen, 1.0, 5.0).worker == frozen
    answer = _step(eng, EpochInput(2, 6.0, (), ()))  # not reported: it keeps its status
    assert _decision(answer, agv.id)["status"] == "offline"
    answer = _step(eng, EpochInput(3, 11.0, (OrderIn("n2", 35),), (Telemetry(agv.id, agv.node, battery=agv.battery),)))
    assert _decision(answer, agv.id)["status"] == "available"


def test_a_cancelled_order_leaves_its_route_and_one_on_board_is_named_and_not_counted_as_delivered() -> None:
    """Cancelling an unpicked order takes it off its worker's route; cancelling a picked one lists it in
    cancelled_on_board, keeps it on board to the drop-off and records it as cancelled, not delivered; a delivered
    one is a 422."""
    eng = _engine()
    _assigned(eng)
    w = next(x for x in eng.state.workers if len(x.pending) >= 1)
    first = w.pending[0]
    answer = _step(eng, EpochInput(1, 5.0, (), (), (first.id,)))
    assert _holder(eng, first.id) is None and eng.state.orders[first.id].status == "cancelled"
    assert _decision(answer, w.id)["rerouted"] is True
    # a picked order cancelled: on board to the drop-off, not counted as delivered
    x = next(v for v in eng.state.workers if v.pending)
    oid = x.pending[0].id
    answer = _step(
        eng, EpochInput(2, 6.0, (), (Telemetry(x.id, x.pending[0].node, picked=(oid,), battery=x.battery),), (oid,))
    )
    assert answer["cancelled_on_board"] == [oid] and _holder(eng, oid) == (x.id, "onboard")
    assert oid not in answer["at_risk_order_ids"]
    y = next(v for v in eng.state.workers if v.id == x.id)
    _step(eng, EpochInput(3, 7.0, (), (Telemetry(y.id, 0, battery=y.battery, delivered=(Delivery(oid, 6.5),)),)))
    assert eng.state.orders[oid].status == "cancelled" and eng.state.orders[oid].delivered_at == 6.5
    with pytest.raises(InputError, match="unknown order"):
        eng.step(EpochInput(4, 8.0, (), (), ("never-seen",)))
    # reported on the drop-off without a word about it: a cancelled order on board is handed back there
    _step(eng, EpochInput(4, 8.0, (OrderIn("late-cancel", 22),)))
    z = next(v for v in eng.state.workers if any(o.id == "late-cancel" for o in v.pending))
    zid = "late-cancel"
    _step(eng, EpochInput(5, 9.0, (), (Telemetry(z.id, 22, picked=(zid,), battery=z.battery),), (zid,)))
    _step(eng, EpochInput(6, 10.0, (), (Telemetry(z.id, eng.wh.dropoff, battery=z.battery),)))
    assert _holder(eng, zid) is None and eng.state.orders[zid].status == "cancelled"


def test_fleet_changes_release_unpicked_orders_and_refuse_what_cannot_be_done() -> None:
    """PUT adds or replaces a worker (kept on-board orders; unpicked ones released and offered at the next epoch),
    DELETE removes one, and a worker carrying orders (or the last one) cannot leave."""
    eng = _engine()
    _assigned(eng)
    w = next(x for x in eng.state.workers if x.pending)
    released = [o.id for o in w.pending]
    change = eng.change_fleet(w.id, None)
    assert change.action == "removed" and [r.order.id for r in change.released] == released
    assert all(change.state.orders[i].status == "released" for i in released)
    eng = WarehouseEngine(change.config, eng.policy, change.state)
    added = eng.change_fleet("h9", {"kind": "human", "node": 0})
    assert added.action == "added" and added.worker is not None and added.config.fleet[-1].id == "h9"
    eng = WarehouseEngine(added.config, eng.policy, added.state)
    answer = _step(eng, EpochInput(1, 1.0))
    given = {o for d in answer["decisions"] for o in d["new_order_ids"]}
    assert set(released) <= given | set(answer["unassigned_order_ids"])
    assert "h9" in {d["worker_id"] for d in answer["decisions"]}
    x = next(v for v in eng.state.workers if v.pending)
    _step(
        eng, EpochInput(2, 2.0, (), (Telemetry(x.id, x.pending[0].node, picked=(x.pending[0].id,), battery=x.battery),))
    )
    with pytest.raises(FleetConflict, match="carries order"):
        eng.change_fleet(x.id, None)
    with pytest.raises(FleetConflict, match="its kind cannot change"):
        eng.change_fleet(x.id, {"kind": "agv" if x.kind is WorkerKind.HUMAN else "human", "node": 0})
    with pytest.raises(NotFound):
        eng.change_fleet("nobody", None)
    with pytest.raises(InputError, match="unknown node"):
        eng.change_fleet("h10", {"kind": "human", "node": 1000})


def test_routes_are_listed_in_the_order_the_worker_picks_them() -> None:
    """Under pick_all_at_node a stop listed after another but passed on the way to it is listed first, and walking the
    listed stops one by one picks them in that order at the same minutes."""
    wh = Warehouse.from_scenario(Scenario())
    start = 9
    found = None
    for a in range(wh.layout.n):
        path, node = [], start
        while node != a:
            node = int(wh.next_hop_list[node][a])
            path.append(node)
        mids = [n for n in path[:-1] if wh.layout.nodes[n].kind.value == "shelf"]
        if mids:
            found = (a, mids[0])
            break
    assert found is not None
    far, near = found
    w = Worker("a", WorkerKind.AGV, 2, start, pending=(Order("far", far, 0, 100), Order("near", near, 0, 100)))
    listed = pick_order(wh, w)
    assert [o.id for o in listed] == ["near", "far"]
    lit = replace(wh.scenario.semantics, pick_all_at_node=False)
    wh_literal = Warehouse(wh.layout, wh.scenario.replace(semantics=lit))
    one = walk(wh, w.kind, start, -1, 0.0, [o.node for o in w.pending], False, False, 100.0, float("inf"))
    two = walk(wh_literal, w.kind, start, -1, 0.0, [o.node for o in listed], False, False, 100.0, float("inf"))
    assert sorted(t for _, t in one.picked) == [t for _, t in two.picked]
    assert one.delivered_at == two.delivered_at


def test_the_battery_reserve_is_kept_on_top_of_the_battery_rule() -> None:
    """A batch and a hold allowed without a reserve are refused with a reserve larger than the battery's slack."""
    base = Warehouse.from_scenario(Scenario())
    agv = Worker("a", WorkerKind.AGV, 2, 25, battery=12.0)
    eo = EpochOrders.of([Order("o", 33, 0.0, 15.0)])
    assert len(enumerate_batches(base, agv, eo, 0.0)) == 1
    assert hold_allowed(base, agv)
    strict = Warehouse(base.layout, base.scenario.replace(battery_reserve=10.0))
    assert len(enumerate_batches(strict, agv, eo, 0.0)) == 0
    assert not hold_allowed(strict, agv)


def test_statuses_fleet_changes_and_released_orders_survive_a_restart(tmp_path: Path) -> None:
    """A worker's status, a fleet change and the orders it released are in the database: a restarted service
    lists the new fleet, keeps the status and offers the released orders at its next epoch."""
    url = f"sqlite:///{tmp_path / 'w.db'}"
    c, _ = embedded_client(database_url=url, api_key="k" * 24)
    try:
        assert (
            c.post("/v1/warehouses", json={"id": "w", "fleet": FLEET, "policy": {"name": "myopic-ilp"}}).status_code
            == 201
        )
        first = c.post(
            "/v1/warehouses/w/epoch", json={"epoch": 0, "time": 0, "orders": [{"id": "o1", "node": 33}]}
        ).json()
        owner = next(d["worker_id"] for d in first["decisions"] if d["new_order_ids"])
        r = c.post(
            "/v1/warehouses/w/epoch",
            json={"epoch": 1, "time": 1, "workers": [{"id": "a1", "node": 25, "status": "break"}]},
        )
        assert r.status_code == 200
        if owner == "a1":
            owner = next(d["worker_id"] for d in r.json()["decisions"] if d["new_order_ids"])
        assert c.put("/v1/warehouses/w/workers/h7", json={"kind": "human", "node": 0}).status_code == 201
        assert c.delete(f"/v1/warehouses/w/workers/{owner}").status_code == 204
    finally:
        c.close()
    c, _ = embedded_client(database_url=url, api_key="k" * 24)
    try:
        fleet = {w["id"]: w for w in c.get("/v1/warehouses/w/workers").json()["workers"]}
        assert "h7" in fleet and owner not in fleet and fleet["a1"]["status"] == "break"
        events = c.get("/v1/warehouses/w/fleet-events").json()
        assert [e["action"] for e in events["items"]] == ["added", "removed"]
        assert events["items"][1]["released_order_ids"] == ["o1"]
        answer = c.post("/v1/warehouses/w/epoch", json={"epoch": 2, "time": 2}).json()
        assert "o1" in {o for d in answer["decisions"] for o in d["new_order_ids"]} | set(
            answer["unassigned_order_ids"]
        )
        assert next(d for d in answer["decisions"] if d["worker_id"] == "a1")["status"] == "break"
    finally:
        c.close()


def test_an_order_cancelled_in_the_epoch_it_arrives_is_recorded_and_never_offered(tmp_path: Path) -> None:
    """An order that arrives and is cancelled in the same request is stored as cancelled (a new row), offered to no
    worker."""
    c, _ = embedded_client(database_url=f"sqlite:///{tmp_path / 'c.db'}", api_key="k" * 24)
    try:
        assert (
            c.post("/v1/warehouses", json={"id": "w", "fleet": FLEET, "policy": {"name": "myopic-ilp"}}).status_code
            == 201
        )
        body = {
            "epoch": 0,
            "time": 0,
            "orders": [{"id": "o1", "node": 33}, {"id": "o2", "node": 47}],
            "cancelled": ["o2"],
        }
        answer = c.post("/v1/warehouses/w/epoch", json=body).json()
        assert "o2" not in {o for d in answer["decisions"] for o in d["new_order_ids"]} | set(
            answer["unassigned_order_ids"]
        )
        m = c.get("/v1/warehouses/w/metrics").json()
        assert m["orders_seen"] == 2 and m["orders_cancelled"] == 1
    finally:
        c.close()
