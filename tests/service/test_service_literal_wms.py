"""A WMS that knows only docs/api.md follows every answer literally, over real HTTP.

The client (literal_wms.py) has its own shortest paths, order generator and battery books; nothing of the
service's code. A nominal day is posted with and without telemetry; a disrupted day (its own disruptions:
slow edges, pauses, an AGV offline, a human on break, cancellations) with telemetry.
"""

from __future__ import annotations

import json
import os
import time
from collections.abc import Iterator
from pathlib import Path

import httpx
import pytest
from api_helpers import ROOT
from literal_wms import Disruption, Floor, LiteralWMS, Order, OrderStream, Report, create_warehouse, random_fleet
from service_helpers import thread_mode_client

SEED = 26
#: a full day is 288 epochs of 5 minutes; one takes 6-25 s on this shared 2-core machine (the whole set of these
#: tests 1.5-2 min). LITERAL_WMS_EPOCHS=144 posts only the first 12 h of the nominal days when time is short (the
#: horizon stays 1440 min: parameters.horizon_minutes 720 is refused for neuradp, its model was trained for 1440).
FULL_DAY = 288
NOMINAL_EPOCHS = int(os.environ.get("LITERAL_WMS_EPOCHS", str(FULL_DAY)))
REFERENCE = ROOT.parent / "shared" / "data" / "authors-baseline" / "layout.json"


@pytest.fixture(scope="module")
def served(tmp_path_factory: pytest.TempPathFactory) -> Iterator[httpx.Client]:
    with thread_mode_client(Path(tmp_path_factory.mktemp("literal")) / "literal.db") as c:
        yield c


@pytest.fixture(scope="module")
def grid(served: httpx.Client) -> Floor:
    """grid-10x10 as GET .../layout gives it (read from a one-worker warehouse)."""
    create_warehouse(served, "paths", [{"id": "h0", "kind": "human", "node": 11}], "greedy")
    return Floor(served.get("/v1/warehouses/paths/layout").json())


def _day(
    served: httpx.Client,
    grid: Floor,
    wid: str,
    policy: str,
    epochs: int,
    *,
    telemetry: bool,
    disruption: Disruption | None,
) -> Report:
    create_warehouse(served, wid, random_fleet(SEED + len(wid), grid.shelves), policy)
    wms = LiteralWMS(served, wid, telemetry=telemetry, disruption=disruption)
    start = time.perf_counter()
    report = wms.run_day(OrderStream(wms.floor, SEED, epochs), epochs)
    print(wid, f"{time.perf_counter() - start:.1f} s", json.dumps(report.summary()))
    return report


def _failures(report: Report, *, nominal: bool) -> list[str]:
    """Every documented promise the day broke, each with its evidence."""
    out = []
    if report.of("refused"):
        out.append(f"refused epochs:\n  {report.show(report.of('refused'))}")
    if report.below_zero:
        out.append(f"AGVs below 0 % (lowest {report.min_battery:.3f}):\n  {report.show(report.below_zero)}")
    if report.lost:
        out.append(f"orders lost:\n  {report.show(report.lost)}\n  {report.show(report.of('vanished'))}")
    if nominal and report.late:
        out.append(f"late on a nominal floor:\n  {report.show(report.late)}")
    other = [v for v in report.violations if v.kind not in ("refused", "vanished")]
    if other:
        out.append(f"answers that disagree with the docs:\n  {report.show(other)}")
    return out


def test_the_clients_paths_follow_the_documented_tie_rule(grid: Floor) -> None:
    """The client's own next-hop table (from GET .../layout and docs/layouts.md's rule) is the reference table."""
    if not REFERENCE.exists():
        pytest.skip(f"no reference table at {REFERENCE}")
    floor = grid
    ref = json.loads(REFERENCE.read_text())["next_hop"]
    wrong = [(a, b, floor.hop[a][b], ref[a][b]) for a in range(100) for b in range(100) if floor.hop[a][b] != ref[a][b]]
    assert wrong == [], f"{len(wrong)} next hops differ (from, to, mine, reference): {wrong[:10]}"


CASES = [(p, t) for p in ("myopic-ilp", "neuradp") for t in (True, False)]


@pytest.mark.parametrize(
    ("policy", "telemetry"), CASES, ids=[f"{p}-{'telemetry' if t else 'no-telemetry'}" for p, t in CASES]
)
def test_a_literal_day_on_a_nominal_floor_keeps_every_promise(
    served: httpx.Client, grid: Floor, policy: str, telemetry: bool
) -> None:
    """Following every answer literally on a nominal floor for a whole day: every epoch 2xx, no AGV below
    0 %, every assigned order delivered by its deadline, none lost, every ETA the literal arrival, every route listed
    in the order its stops are passed."""
    wid = f"nominal-{policy}-{'t' if telemetry else 'n'}"
    report = _day(served, grid, wid, policy, NOMINAL_EPOCHS, telemetry=telemetry, disruption=None)
    assert report.epochs_posted == NOMINAL_EPOCHS and report.assigned > 0 and report.eta_checked > 0, report.summary()
    failures = _failures(report, nominal=True)
    assert not failures, "\n".join(failures)


@pytest.mark.parametrize("policy", ["myopic-ilp", "neuradp"])
def test_a_literal_day_on_a_disrupted_floor_is_answered_and_safe(
    served: httpx.Client, grid: Floor, policy: str
) -> None:
    """A full day on the client's own disrupted floor (slow edges, pauses, an AGV offline, a human on break,
    cancellations) reported as it happens: no epoch refused, no AGV below 0 %, no assigned order lost."""
    disruption = Disruption(seed=SEED)
    report = _day(served, grid, f"disrupted-{policy}", policy, FULL_DAY, telemetry=True, disruption=disruption)
    assert report.epochs_posted == FULL_DAY and report.assigned > 0, report.summary()
    print(
        f"late deliveries on the disrupted floor: {len(report.late)} of {report.delivered}; "
        f"lowest AGV battery {report.min_battery:.2f} %"
    )
    failures = _failures(report, nominal=False)
    assert not failures, "\n".join(failures)


def test_the_client_flags_a_route_listed_out_of_pick_order_and_a_wrong_eta(served: httpx.Client, grid: Floor) -> None:
    """The client's own checks bite: a route listing 43 before 13 from node 3 (13 lies on the way) is reported as
    out of pick order, an ETA off by a minute as an ETA mismatch (a made-up answer, not the service's)."""
    create_warehouse(served, "self-check", [{"id": "a0", "kind": "agv", "node": 3, "battery": 90.0}], "greedy")
    wms = LiteralWMS(served, "self-check", telemetry=False)
    for oid, node in (("far", 43), ("near", 13)):
        wms.orders[oid] = Order(oid, node, 100.0, False)
    em = grid.edge_minutes["agv"]
    route = [{"order_id": "far", "node": 43, "eta": 4 * em}, {"order_id": "near", "node": 13, "eta": 6 * em + 1.0}]
    decision = {
        "worker_id": "a0",
        "action": "assign",
        "new_order_ids": ["far", "near"],
        "route": route,
        "dropoff_eta": 10 * em,
        "charger": None,
    }
    wms.follow(0, 0.0, {"epoch": 0, "time": 0.0, "decisions": [decision], "unassigned_order_ids": []}, {"far", "near"})
    kinds = [v.kind for v in wms.report.violations]
    assert "route_order" in kinds and kinds.count("eta") == 2, wms.report.show(wms.report.violations)
