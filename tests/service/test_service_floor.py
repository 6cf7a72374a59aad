"""What a real floor does, posted as docs/api.md allows, and the answer docs/api.md promises.

One test per finding of the issue. Each posts what workers on a real floor report ("When the floor differs
from the plan", "Fleet changes") and checks the documented answer; the positions and ETAs come from the
literal WMS's own shortest paths (docs/layouts.md's tie rule), never from the service's code.
"""

from __future__ import annotations

import re
from collections.abc import Iterator
from pathlib import Path
from typing import Any

import httpx
import pytest
from literal_wms import Floor, LiteralWMS, OrderStream, create_warehouse
from service_helpers import thread_mode_client

ETA_TOL = 1e-6


@pytest.fixture(scope="module")
def api(tmp_path_factory: pytest.TempPathFactory) -> Iterator[httpx.Client]:
    with thread_mode_client(Path(tmp_path_factory.mktemp("floor")) / "floor.db") as c:
        yield c


@pytest.fixture(scope="module")
def grid(api: httpx.Client) -> Floor:
    create_warehouse(api, "floor-layout", [{"id": "h0", "kind": "human", "node": 11}], "greedy")
    return Floor(api.get("/v1/warehouses/floor-layout/layout").json())


def _epoch(api: httpx.Client, wid: str, body: dict[str, Any], expect: int = 200) -> dict[str, Any]:
    r = api.post(f"/v1/warehouses/{wid}/epoch", json=body)
    assert r.status_code == expect, f"posted {body}\nanswered {r.status_code} {r.text[:1500]}"
    return r.json()


def _of(answer: dict[str, Any], worker: str) -> dict[str, Any]:
    return next(d for d in answer["decisions"] if d["worker_id"] == worker)


def _routed(answer: dict[str, Any]) -> dict[str, str]:
    """order id -> the worker whose route lists it."""
    return {s["order_id"]: d["worker_id"] for d in answer["decisions"] for s in d["route"]}


def _owner(answer: dict[str, Any], order: str) -> str:
    owners = [w for o, w in _routed(answer).items() if o == order]
    assert owners, f"{order} is in no route: {answer['decisions']}"
    return owners[0]


def _series(api: httpx.Client, name: str, **labels: str) -> float:
    """The sum of the GET /metrics series ``name`` whose labels include ``labels`` (0 when absent)."""
    total = 0.0
    for m in re.finditer(rf"^{name}\{{([^}}]*)\}} (\S+)$", api.get("/metrics").text, re.M):
        have = dict(re.findall(r'(\w+)="([^"]*)"', m.group(1)))
        if all(have.get(k) == v for k, v in labels.items()):
            total += float(m.group(2))
    return total


def _events(api: httpx.Client, wid: str, event: str) -> float:
    """``dispatch_floor_events_total{warehouse=wid, event=event}`` (docs/api.md, "When the floor differs")."""
    return _series(api, "dispatch_floor_events_total", warehouse=wid, event=event)


def _workers(api: httpx.Client, wid: str) -> dict[str, dict[str, Any]]:
    r = api.get(f"/v1/warehouses/{wid}/workers")
    assert r.status_code == 200, r.text
    body = r.json()
    items = body["workers"] if isinstance(body, dict) else body
    return {w["id"]: w for w in items}


# ---------------------------------------------------------------------------------------------- (a)
def test_a_worker_slower_than_the_nominal_edge_is_accepted_and_flagged_delayed(api: httpx.Client, grid: Floor) -> None:
    """(a) A worker reported with to_next far longer than the nominal edge is accepted, keeps its order, is
    flagged delayed, and its ETAs are planned from where it really is."""
    wid = "slow"
    create_warehouse(
        api,
        wid,
        [{"id": "h0", "kind": "human", "node": 11}, {"id": "a0", "kind": "agv", "node": 85, "battery": 90.0}],
        "myopic-ilp",
    )
    o1 = {"id": "o1", "node": 48, "human_only": True, "deadline": 40.0}
    first = _epoch(api, wid, {"epoch": 0, "time": 0, "orders": [o1]})
    assert [s["order_id"] for s in _of(first, "h0")["route"]] == ["o1"], first
    path = grid.path(11, 48)
    nominal = grid.edge_minutes["human"] * grid.length[(path[1], path[2])]
    report = {"id": "h0", "node": path[1], "next_node": path[2], "to_next": 6 * nominal}  # 6x the nominal edge
    answer = _epoch(api, wid, {"epoch": 1, "time": 5, "orders": [], "workers": [report]})
    h0 = _of(answer, "h0")
    assert [s["order_id"] for s in h0["route"]] == ["o1"], f"the slow worker keeps its order: {h0}"
    assert h0["delayed"] is True, f"its drop-off is later than the last answer planned ({first['decisions']}): {h0}"
    assert h0["rerouted"] is False, f"one stop: the order of its stops cannot have changed: {h0}"
    walk = grid.walk("human", path[1], path[2], 6 * nominal, [48])
    assert abs(h0["route"][0]["eta"] - (5 + walk["arrivals"][0])) < ETA_TOL, (h0, walk)
    assert abs(h0["dropoff_eta"] - (5 + walk["dropoff_at"])) < ETA_TOL, (h0, walk)
    assert h0["dropoff_eta"] > _of(first, "h0")["dropoff_eta"], (first, answer)


# ---------------------------------------------------------------------------------------------- (b)
def test_a_pick_by_another_worker_moves_the_order_to_the_picker(api: httpx.Client, grid: Floor) -> None:
    """(b) An order picked by a worker it was not given is accepted: it goes on board of the picker, and the
    worker it was given is re-planned without it (rerouted, event picked_by_other)."""
    wid = "other-pick"
    create_warehouse(
        api, wid, [{"id": "h0", "kind": "human", "node": 31}, {"id": "h1", "kind": "human", "node": 61}], "myopic-ilp"
    )
    first = _epoch(api, wid, {"epoch": 0, "time": 0, "orders": [{"id": "o1", "node": 41, "human_only": True}]})
    given = _owner(first, "o1")
    picker = "h1" if given == "h0" else "h0"
    start = {"h0": 31, "h1": 61}[given]
    before = _events(api, wid, "picked_by_other")
    body = {
        "epoch": 1,
        "time": 5,
        "orders": [],
        "workers": [
            {"id": picker, "node": 41, "picked": ["o1"]},
            {"id": given, "node": start},  # it stood still (paused): the other one got there first
        ],
    }
    answer = _epoch(api, wid, body)
    assert "o1" not in _routed(answer), f"o1 is on board of {picker}: no route picks it again: {answer['decisions']}"
    assert _of(answer, given)["rerouted"] is True, f"{given} was re-planned without o1: {_of(answer, given)}"
    p = _of(answer, picker)
    walk = grid.walk("human", 41, None, 0.0, [], last_pick=41)
    assert p["dropoff_eta"] is not None and abs(p["dropoff_eta"] - (5 + walk["dropoff_at"])) < ETA_TOL, (
        f"{picker} carries o1 to the drop-off: {p}"
    )
    fleet = _workers(api, wid)
    assert "o1" in fleet[picker]["onboard"] and "o1" not in fleet[given]["onboard"], fleet
    assert _events(api, wid, "picked_by_other") == before + 1
    done = {"id": picker, "node": 0, "delivered": [{"id": "o1", "at": 5 + walk["dropoff_at"]}]}
    _epoch(api, wid, {"epoch": 2, "time": 10, "orders": [], "workers": [done]})


# ---------------------------------------------------------------------------------------------- (c)
@pytest.mark.parametrize(("kind", "status"), [("agv", "offline"), ("human", "break")])
def test_an_unavailable_worker_gets_nothing_and_its_unpicked_orders_are_re_planned(
    api: httpx.Client, grid: Floor, kind: str, status: str
) -> None:
    """(c) A worker reported offline (AGV) or on break (human) with one order picked and one not: it is told hold,
    gets no new order while unavailable (also when left out of the telemetry), its unpicked order goes to another
    worker or is released, its picked one is at risk; reported available again, it is planned again."""
    wid = f"unavailable-{status}"
    me = "a0" if kind == "agv" else "h0"
    fleet: list[dict[str, Any]] = [
        {"id": me, "kind": kind, "node": 44, **({"battery": 90.0} if kind == "agv" else {})},
        {
            "id": "a1" if kind == "human" else "h1",
            "kind": "agv" if kind == "human" else "human",
            "node": 81,
            **({"battery": 90.0} if kind == "human" else {}),
        },
        {"id": "x2", "kind": kind, "node": 88, **({"battery": 90.0} if kind == "agv" else {})},
    ]
    create_warehouse(api, wid, fleet, "myopic-ilp")
    orders = [{"id": "o1", "node": 54, "deadline": 40.0}, {"id": "o2", "node": 64, "deadline": 40.0}]
    first = _epoch(api, wid, {"epoch": 0, "time": 0, "orders": orders})
    mine = [s["order_id"] for s in _of(first, me)["route"]]
    assert mine == ["o1", "o2"], f"precondition: {me} (next to both) takes both: {first['decisions']}"
    # at minute 0.5 it picked o1 at node 54, then broke down / went on break there
    battery = {"battery": 90.0 - 0.5 * grid.drain} if kind == "agv" else {}
    body = {
        "epoch": 1,
        "time": 5,
        "orders": [{"id": "o3", "node": 55, "deadline": 40.0}],
        "workers": [{"id": me, "node": 54, "picked": ["o1"], "status": status, **battery}],
    }
    answer = _epoch(api, wid, body)
    d = _of(answer, me)
    assert d["action"] == "hold" and d["new_order_ids"] == [] and d["status"] == status, d
    assert [s["order_id"] for s in d["route"]] == [], f"an unavailable worker keeps no stop to make: {d}"
    others_new = {o for x in answer["decisions"] if x["worker_id"] != me for o in x["new_order_ids"]}
    assert "o2" in others_new or "o2" in answer["unassigned_order_ids"], (
        f"o2 (unpicked) goes to another worker's new_order_ids or is released: {answer}"
    )
    assert "o1" in answer["at_risk_order_ids"], f"o1 is on board of a worker that cannot move: {answer}"
    # left out of the telemetry it keeps its last status
    answer = _epoch(api, wid, {"epoch": 2, "time": 10, "orders": [{"id": "o4", "node": 45, "deadline": 45.0}]})
    d = _of(answer, me)
    assert d["status"] == status and d["new_order_ids"] == [] and d["action"] == "hold", d
    assert "o1" in answer["at_risk_order_ids"], answer
    # available again, where it stood: planned from there (o1 to the drop-off, a new order next to it)
    back = {"id": me, "node": 54, "status": "available", **battery}
    answer = _epoch(
        api, wid, {"epoch": 3, "time": 15, "orders": [{"id": "o5", "node": 54, "deadline": 60.0}], "workers": [back]}
    )
    d = _of(answer, me)
    assert d["status"] == "available" and d["dropoff_eta"] is not None, d
    assert d["new_order_ids"] == ["o5"], f"planned again: the order where it stands, room for one more: {answer}"
    walk = grid.walk(kind, 54, None, 0.0, [54])
    assert abs(d["route"][0]["eta"] - (15 + walk["arrivals"][0])) < ETA_TOL, (d, walk)


# ---------------------------------------------------------------------------------------------- (d)
def test_the_fleet_endpoints_add_replace_and_remove_workers_mid_day(api: httpx.Client, grid: Floor) -> None:
    """(d) PUT adds a worker mid-day (201) that then gets orders, PUT again replaces it (200) keeping what it
    carries, DELETE of a worker with an order on board or of the last worker is a 409, GET lists the fleet."""
    wid = "fleet"
    create_warehouse(api, wid, [{"id": "h0", "kind": "human", "node": 11}], "myopic-ilp")
    assert set(_workers(api, wid)) == {"h0"} and _workers(api, wid)["h0"]["status"] == "available"
    orders = [{"id": "o1", "node": 18, "human_only": True}, {"id": "o2", "node": 28, "human_only": True}]
    first = _epoch(api, wid, {"epoch": 0, "time": 0, "orders": orders})
    assert sorted(_of(first, "h0")["new_order_ids"]) == ["o1", "o2"], first
    r = api.put(f"/v1/warehouses/{wid}/workers/a9", json={"kind": "agv", "node": 45, "capacity": 2, "battery": 80.0})
    assert r.status_code == 201, r.text
    assert set(_workers(api, wid)) == {"h0", "a9"} and _workers(api, wid)["a9"]["status"] == "available"
    answer = _epoch(api, wid, {"epoch": 1, "time": 5, "orders": [{"id": "o3", "node": 55}]})
    assert _of(answer, "a9")["new_order_ids"] == ["o3"], f"h0 is full: the added AGV takes o3: {answer['decisions']}"
    eta = _of(answer, "a9")["route"][0]["eta"]
    assert abs(eta - (5 + grid.walk("agv", 45, None, 0.0, [55])["arrivals"][0])) < ETA_TOL, answer
    _epoch(
        api,
        wid,
        {
            "epoch": 2,
            "time": 10,
            "orders": [],
            "workers": [{"id": "a9", "node": 55, "battery": 80.0 - 5.5 * grid.drain, "picked": ["o3"]}],
        },
    )
    r = api.delete(f"/v1/warehouses/{wid}/workers/a9")
    assert r.status_code == 409 and "o3" in r.text, f"a9 carries o3: {r.status_code} {r.text}"
    r = api.put(f"/v1/warehouses/{wid}/workers/a9", json={"kind": "human", "node": 55, "capacity": 2})
    assert 400 <= r.status_code < 500, f"a change of kind while carrying is refused: {r.status_code} {r.text}"
    r = api.put(f"/v1/warehouses/{wid}/workers/a9", json={"kind": "agv", "node": 55, "capacity": 2, "battery": 77.0})
    assert r.status_code == 200, r.text
    assert "o3" in _workers(api, wid)["a9"]["onboard"], f"a replaced worker keeps what it carries: {_workers(api, wid)}"
    _epoch(
        api,
        wid,
        {
            "epoch": 3,
            "time": 15,
            "orders": [],
            "workers": [{"id": "a9", "node": 0, "battery": 70.0, "delivered": [{"id": "o3", "at": 14.0}]}],
        },
    )
    r = api.delete(f"/v1/warehouses/{wid}/workers/a9")
    assert 200 <= r.status_code < 300, r.text
    assert set(_workers(api, wid)) == {"h0"}
    answer = _epoch(api, wid, {"epoch": 4, "time": 20, "orders": []})
    assert [d["worker_id"] for d in answer["decisions"]] == ["h0"], answer
    r = api.delete(f"/v1/warehouses/{wid}/workers/h0")
    assert r.status_code == 409, f"the last worker cannot leave: {r.status_code} {r.text}"
    events = api.get(f"/v1/warehouses/{wid}/fleet-events")
    assert events.status_code == 200 and events.text.count('"a9"') >= 3, events.text[:1000]


# ---------------------------------------------------------------------------------------------- (e)
def test_cancelled_orders_leave_the_routes_or_are_listed_on_board(api: httpx.Client, grid: Floor) -> None:
    """(e) A cancelled assigned, unpicked order leaves every route; a cancelled picked one is listed in
    cancelled_on_board; cancelling a delivered order is a 422."""
    wid = "cancel"
    create_warehouse(
        api, wid, [{"id": "h0", "kind": "human", "node": 31}, {"id": "h1", "kind": "human", "node": 71}], "myopic-ilp"
    )
    orders = [{"id": "o1", "node": 41, "human_only": True}, {"id": "o2", "node": 81, "human_only": True}]
    first = _epoch(api, wid, {"epoch": 0, "time": 0, "orders": orders})
    w1, w2 = _owner(first, "o1"), _owner(first, "o2")
    starts = {"h0": 31, "h1": 71}
    telemetry = {w1: {"id": w1, "node": 41, "picked": ["o1"]}}  # o1 picked; o2's worker has not reached it
    if w2 != w1:
        telemetry[w2] = {"id": w2, "node": starts[w2]}
    before = (_events(api, wid, "cancelled"), _events(api, wid, "cancelled_on_board"))
    answer = _epoch(
        api, wid, {"epoch": 1, "time": 5, "orders": [], "workers": list(telemetry.values()), "cancelled": ["o1", "o2"]}
    )
    assert "o2" not in _routed(answer) and "o1" not in _routed(answer), answer["decisions"]
    assert answer["cancelled_on_board"] == ["o1"], f"o1 was on board of {w1}: {answer}"
    # o2 counts as `cancelled`, o1 as `cancelled_on_board` (whether o1 also counts as `cancelled` the docs leave open)
    assert _events(api, wid, "cancelled") >= before[0] + 1, _events(api, wid, "cancelled")
    assert _events(api, wid, "cancelled_on_board") == before[1] + 1, _events(api, wid, "cancelled_on_board")
    # a delivered order cannot be cancelled
    third = _epoch(api, wid, {"epoch": 2, "time": 10, "orders": [{"id": "o3", "node": 21, "human_only": True}]})
    w3 = _owner(third, "o3")
    _epoch(
        api,
        wid,
        {
            "epoch": 3,
            "time": 15,
            "orders": [],
            "workers": [{"id": w3, "node": 0, "delivered": [{"id": "o3", "at": _of(third, w3)["dropoff_eta"]}]}],
        },
    )
    r = api.post(f"/v1/warehouses/{wid}/epoch", json={"epoch": 4, "time": 20, "orders": [], "cancelled": ["o3"]})
    assert r.status_code == 422, f"o3 was delivered: {r.status_code} {r.text}"


@pytest.mark.parametrize("telemetry", [False, True], ids=["no-telemetry", "telemetry"])
def test_a_cancelled_order_on_board_is_handed_back_at_the_drop_off(
    api: httpx.Client, grid: Floor, telemetry: bool
) -> None:
    """(e) A cancelled order already on board is carried to the drop-off and handed back there ("the WMS takes it
    back at the drop-off"): from then on the worker carries nothing and has its whole capacity again."""
    wid = f"hand-back-{'t' if telemetry else 'n'}"
    create_warehouse(api, wid, [{"id": "a0", "kind": "agv", "node": 31, "battery": 80.0}], "myopic-ilp")
    first = _epoch(api, wid, {"epoch": 0, "time": 0, "orders": [{"id": "o1", "node": 41}]})
    assert _of(first, "a0")["new_order_ids"] == ["o1"], first
    at41 = {"id": "a0", "node": 41, "battery": 80.0 - 5 * grid.drain, "picked": ["o1"]}  # picked, then waited there
    answer = _epoch(api, wid, {"epoch": 1, "time": 5, "orders": [], "workers": [at41], "cancelled": ["o1"]})
    assert answer["cancelled_on_board"] == ["o1"], answer
    back = grid.walk("agv", 41, None, 0.0, [], last_pick=41)["dropoff_at"]
    assert abs(_of(answer, "a0")["dropoff_eta"] - (5 + back)) < ETA_TOL, f"o1 goes back to the drop-off: {answer}"
    body: dict[str, Any] = {"epoch": 2, "time": 10, "orders": [{"id": "o2", "node": 11}, {"id": "o3", "node": 21}]}
    if telemetry:  # at the drop-off since minute 5 + back, o1 handed back (not a delivery: it was cancelled)
        body["workers"] = [{"id": "a0", "node": 0, "battery": 80.0 - 10 * grid.drain}]
    answer = _epoch(api, wid, body)
    a0 = _of(answer, "a0")
    carried = _workers(api, wid)["a0"]["onboard"]
    assert "o1" not in carried, f"o1 was handed back at the drop-off at minute {5 + back:g}; a0 carries {carried}: {a0}"
    assert sorted(a0["new_order_ids"]) == ["o2", "o3"], f"a0 carries nothing: room for two: {answer}"


# ---------------------------------------------------------------------------------------------- (f)
@pytest.mark.parametrize("policy", ["myopic-ilp", "neuradp"])
def test_without_telemetry_routes_are_listed_in_pick_order_and_every_order_is_delivered(
    api: httpx.Client, grid: Floor, policy: str
) -> None:
    """(f) Telemetry omitted, orders crowded into two aisles (a path to one stop passes the others' nodes):
    every route is listed in the order its stops are passed, every ETA is the literal one, every assigned order
    is delivered by its deadline, none lost (the 49-orders-a-day finding)."""
    wid = f"pick-order-{policy}"
    fleet = [{"id": f"h{i}", "kind": "human", "node": n} for i, n in enumerate((3, 6, 93))]
    fleet += [{"id": f"a{i}", "kind": "agv", "node": n, "battery": 100.0} for i, n in enumerate((3, 6, 96))]
    create_warehouse(api, wid, fleet, policy)
    wms = LiteralWMS(api, wid, telemetry=False)
    aisles = [n for n in grid.shelves if n % 10 in (3, 6)]
    epochs = 36
    report = wms.run_day(OrderStream(wms.floor, 49, epochs, base_rate=4.0, peak_rate=3.0, shelves=aisles), epochs)
    print(policy, report.summary())
    assert report.assigned > 50 and report.flags["crossing"] > 10, (
        f"the finding's case is exercised: {report.summary()}"
    )
    assert not report.of("route_order"), report.show(report.of("route_order"))
    assert not report.lost, f"{report.show(report.lost)}\n{report.show(report.of('vanished'))}"
    assert not report.late, report.show(report.late)
    assert not report.violations, report.show(report.violations)


# ---------------------------------------------------------------------------------------------- (g)
def test_a_delivery_reported_without_its_pick_is_accepted(api: httpx.Client, grid: Floor) -> None:
    """(g) A delivery reported without its pick implies the pick: accepted, the order is done (nothing left on
    board, on time in the metrics); reporting it delivered again is a 422."""
    wid = "no-pick"
    create_warehouse(api, wid, [{"id": "h0", "kind": "human", "node": 31}], "myopic-ilp")
    first = _epoch(api, wid, {"epoch": 0, "time": 0, "orders": [{"id": "o1", "node": 41}]})
    assert _of(first, "h0")["new_order_ids"] == ["o1"], first
    at = grid.walk("human", 31, None, 0.0, [41])["dropoff_at"]
    answer = _epoch(
        api,
        wid,
        {
            "epoch": 1,
            "time": 5,
            "orders": [],
            "workers": [{"id": "h0", "node": 0, "delivered": [{"id": "o1", "at": at}]}],
        },
    )
    h0 = _of(answer, "h0")
    assert h0["route"] == [] and h0["dropoff_eta"] is None and h0["action"] == "hold", h0
    assert _workers(api, wid)["h0"]["onboard"] == []
    assert _series(api, "dispatch_orders_total", warehouse=wid, outcome="delivered_on_time") == 1.0
    r = api.post(
        f"/v1/warehouses/{wid}/epoch",
        json={
            "epoch": 2,
            "time": 10,
            "orders": [],
            "workers": [{"id": "h0", "node": 0, "delivered": [{"id": "o1", "at": 9.0}]}],
        },
    )
    assert r.status_code == 422, f"an order delivered twice: {r.status_code} {r.text}"
