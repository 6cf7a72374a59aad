"""`POST .../epoch?explain=true`: the policy's own terms per worker, the alternatives, why orders were left."""

from __future__ import annotations

from typing import Any

import httpx
import pytest
from fastapi import FastAPI
from ops_helpers import warehouse_body

ORDERS = [
    {"id": f"o{i}", "node": n} for i, n in enumerate((88, 78, 68, 57, 47, 36, 12, 13, 14, 15, 16, 17, 18, 19, 23, 24))
]
IMPOSSIBLE = {
    "id": "late",
    "node": 89,
    "deadline": 0.5,
}  # no worker can reach node 89 and the drop-off in half a minute


def _full_fleet_body(wid: str, policy: str) -> dict[str, Any]:
    return warehouse_body(wid, policy, humans=5, agvs=5)  # the fleet the shipped NeurADP model was trained for


async def _explained(client: httpx.AsyncClient, policy: str, small: bool = False) -> dict[str, Any]:
    body = warehouse_body("w", policy) if small else _full_fleet_body("w", policy)
    assert (await client.post("/v1/warehouses", json=body)).status_code == 201
    r = await client.post(
        "/v1/warehouses/w/epoch?explain=true", json={"epoch": 0, "time": 0.0, "orders": [*ORDERS, IMPOSSIBLE]}
    )
    assert r.status_code == 200, r.text
    return r.json()


@pytest.mark.parametrize("policy", ["myopic-ilp", "neuradp"])
async def test_explanation_reproduces_the_policys_scores(client: httpx.AsyncClient, policy: str) -> None:
    """Chosen actions match the decisions and their scores add up to the ILP's objective; alternatives are ranked."""
    answer = await _explained(client, policy)
    ex = answer["explanation"]
    assert ex["basis"].endswith(f"({policy})")
    decisions = {d["worker_id"]: d for d in answer["decisions"]}
    assert [w["worker_id"] for w in ex["workers"]] == list(decisions)
    for w in ex["workers"]:
        d = decisions[w["worker_id"]]
        assert w["chosen"]["action"] == d["action"] and sorted(w["chosen"]["order_ids"]) == sorted(d["new_order_ids"])
        assert w["chosen"]["score"] == pytest.approx(w["chosen"]["immediate"] + w["chosen"]["value"])
        scores = [a["score"] for a in w["alternatives"]]
        assert len(scores) == min(3, w["candidates"] - 1) and scores == sorted(scores, reverse=True)
        for alt in w["alternatives"]:
            for oid, other in (alt.get("taken_by") or {}).items():
                assert oid in decisions[other]["new_order_ids"] and other != w["worker_id"]
    total = sum(w["chosen"]["score"] for w in ex["workers"])
    assert total == pytest.approx(answer["solve"]["objective"], abs=1e-3 * len(ex["workers"]))
    values = [w["chosen"]["value"] for w in ex["workers"]]
    if policy == "neuradp":
        assert any(abs(v) > 1e-6 for v in values)  # gamma * V(post-decision state)
    else:
        assert values == [0.0] * len(values)


async def test_unassigned_orders_say_why(client: httpx.AsyncClient) -> None:
    """An order no worker can deliver in time is 'no_feasible_worker'; a feasible one left over names its best
    worker."""
    answer = await _explained(client, "myopic-ilp", small=True)
    reasons = {u["order_id"]: u for u in answer["explanation"]["unassigned"]}
    assert set(reasons) == set(answer["unassigned_order_ids"])
    assert reasons["late"]["reason"] == "no_feasible_worker"
    lost = [u for u in reasons.values() if u["reason"] == "lost_to_better_assignment"]
    assert lost, "16 orders for 4 workers leave some feasible order over"
    ids = {d["worker_id"] for d in answer["decisions"]}
    for u in lost:
        assert u["best_worker"] in ids and u["best_score"] is not None and u["best_worker"] in u["detail"]


async def test_explain_is_off_by_default_changes_no_decision_and_reaches_the_stream(
    client: httpx.AsyncClient, app: FastAPI
) -> None:
    """Without the flag there is no explanation; with it the decisions are the same and the stream carries it."""
    for wid in ("plain", "told"):
        assert (await client.post("/v1/warehouses", json=_full_fleet_body(wid, "myopic-ilp"))).status_code == 201
    sub = app.state.hub.subscribe("told")
    body = {"epoch": 0, "time": 0.0, "orders": ORDERS}
    plain = (await client.post("/v1/warehouses/plain/epoch", json=body)).json()
    told = (await client.post("/v1/warehouses/told/epoch", params={"explain": "true"}, json=body)).json()
    assert plain["explanation"] is None and told["explanation"] is not None
    assert plain["decisions"] == told["decisions"] and plain["unassigned_order_ids"] == told["unassigned_order_ids"]
    msg = sub.queue.get_nowait()
    assert msg is not None and msg["explanation"] == told["explanation"]
    again = await client.post(
        "/v1/warehouses/told/epoch", json=body
    )  # a retry gets the stored answer, explanation included
    assert again.headers["Idempotent-Replayed"] == "true" and again.json()["explanation"] == told["explanation"]
    assert (
        await client.post("/v1/warehouses/plain/epoch?explain=maybe", json={**body, "epoch": 1, "time": 5.0})
    ).status_code == 422
