"""The vectorised movement (:func:`app.domain.dynamics.walk_routes`) equals :func:`walk` row by row.

Random rows (humans and AGVs, standing or on an edge, with or without orders on board, on a charge
mission or not, routes of 0 to 4 pick-ups that often lie on the way or repeat a node) under every
movement switch, on the
one-drop-off 10×10 grid and the three-drop-off 20×20 grid, at several edge times (so workers
reach nodes exactly at the end of the step too).
"""

from __future__ import annotations

from functools import cache

import numpy as np
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from app.domain.dynamics import Walk, walk, walk_routes
from app.domain.model import WorkerKind
from app.domain.params import BASELINE
from app.domain.semantics import Semantics
from app.domain.warehouse import Warehouse


@cache
def warehouse(pick_all: bool, next_edge: bool, agv_edge: float, layout: str) -> Warehouse:
    sem = Semantics(pick_all_at_node=pick_all, next_edge_at_boundary=next_edge)
    return Warehouse.from_scenario(BASELINE.replace(semantics=sem, agv_edge_minutes=agv_edge, layout=layout))


@st.composite
def cases(draw: st.DrawFn) -> tuple[Warehouse, list[tuple[WorkerKind, int, int, float, list[int], bool, bool, float]]]:
    """A warehouse and rows (kind, node, next node, minutes to it, route nodes, carrying, charging, battery)."""
    wh = warehouse(
        draw(st.booleans()),
        draw(st.booleans()),
        draw(st.sampled_from([0.5, 1.0, 1.5, 0.7])),
        draw(st.sampled_from(["grid-10x10", "grid-20x20"])),
    )
    n = wh.layout.n
    edges = sorted(wh.edge_length)
    dt = wh.scenario.epoch_minutes
    rows = []
    for _ in range(draw(st.integers(1, 6))):  # a few workers
        kind = draw(st.sampled_from([WorkerKind.HUMAN, WorkerKind.AGV]))
        if draw(st.booleans()):
            a, b = edges[draw(st.integers(0, len(edges) - 1))]
            full = wh.edge_length[(a, b)] * wh.edge_minutes[kind]
            to_next = draw(st.sampled_from([full, dt, dt + 1e-10, full / 3, 0.2 * full]))
            node, nxt = a, b
        else:
            node, nxt, to_next = draw(st.integers(0, n - 1)), -1, 0.0
        at, goal = (nxt if to_next > 0 else node), draw(st.integers(0, n - 1))
        path = [at]
        while at != goal:  # nodes on the way somewhere: pick-ups there are reached early
            at = wh.next_hop_list[at][goal]
            path.append(at)
        carrying = draw(st.booleans())
        charging = draw(st.booleans())  # a charge mission: an idle AGV's (the others show it is ignored until idle)
        battery = draw(st.floats(0.0, 100.0)) if kind is WorkerKind.AGV else 100.0
        for _ in range(draw(st.integers(1, 8))):  # several routes from the same start, as a worker's batches
            route: list[int] = []
            for _ in range(draw(st.integers(0, 4) if not charging else st.sampled_from([0, 0, 1]))):
                pick = draw(st.sampled_from(["path", "any", "repeat"]))
                if pick == "repeat" and route:
                    route.append(draw(st.sampled_from(route)))
                elif pick == "path":
                    route.append(draw(st.sampled_from(path)))
                else:
                    route.append(draw(st.integers(0, n - 1)))
            rows.append((kind, node, nxt, to_next, route, carrying and not charging, charging, battery))
    return wh, rows


def as_walk(res, r: int, length: int) -> tuple:
    """Row r of ``walk_routes``' result in :class:`Walk`'s terms (picking order by minute, then slot)."""
    picked = [(int(j), float(res.pick_minute[r, j])) for j in range(length) if res.picked[r, j]]
    picked.sort(key=lambda x: (x[1], x[0]))
    d = float(res.delivered_at[r])
    return (
        int(res.node[r]),
        int(res.next_node[r]),
        float(res.to_next[r]),
        float(res.battery[r]),
        bool(res.charging[r]),
        picked,
        [j for j in range(length) if not res.picked[r, j]],
        None if np.isnan(d) else d,
        float(res.charge_minutes[r]),
        float(res.travel_minutes[r]),
    )


def of_walk(w: Walk) -> tuple:
    return (
        w.node,
        w.next_node,
        w.to_next,
        w.battery,
        w.charging,
        w.picked,
        w.left,
        w.delivered_at,
        w.charge_minutes,
        w.travel_minutes,
    )


@settings(max_examples=250, deadline=None, suppress_health_check=[HealthCheck.too_slow])
@given(cases())
def test_walk_routes_equals_walk_row_by_row(case) -> None:
    """Every row's position, edge, minutes, battery, charging, picks (with their minutes and order), drop-off, charge
    minutes and travel equal walk's, bit for bit."""
    wh, rows = case
    dt = wh.scenario.epoch_minutes
    width = max(1, max(len(r[4]) for r in rows))
    routes = np.full((len(rows), width), -1, dtype=np.int64)
    for i, r in enumerate(rows):
        routes[i, : len(r[4])] = r[4]
    res = walk_routes(
        wh,
        np.array([r[0] is WorkerKind.AGV for r in rows]),
        np.array([r[1] for r in rows]),
        np.array([r[2] for r in rows]),
        np.array([r[3] for r in rows]),
        routes,
        np.array([r[5] for r in rows]),
        np.array([r[6] for r in rows]),
        np.array([r[7] for r in rows]),
        dt,
    )
    for i, (kind, node, nxt, to_next, route, carrying, charging, battery) in enumerate(rows):
        ref = walk(wh, kind, node, nxt, to_next, route, carrying, charging, battery, dt)
        assert as_walk(res, i, len(route)) == of_walk(ref), (i, rows[i])


def test_walk_routes_covers_the_rules() -> None:
    """On hand-made rows the rules' cases occur and match walk: a pick on the way before the head, a drop-off within the
    step, a node reached exactly at the step's end (rule 2: on the next edge), a step ending mid-edge, an AGV's drain, a
    charge at the charger."""
    wh = warehouse(True, True, 0.7, "grid-10x10")
    dt = wh.scenario.epoch_minutes
    drop = wh.dropoff
    far = int(np.argmax(wh.minutes[WorkerKind.HUMAN][drop]))
    assert wh.minutes[WorkerKind.HUMAN][drop, far] > dt  # humans: 0.5 min per edge, so 10 edges end exactly at dt
    near = wh.next_hop_list[drop][far]
    beyond = wh.next_hop_list[near][far]
    charger = wh.layout.chargers[0]
    routes = np.array([[near, -1], [far, -1], [beyond, near], [far, -1], [-1, -1]])  # near lies on the way to beyond
    is_agv = np.array([False, False, False, True, True])  # AGVs: 0.7 min per edge, so the step ends mid-edge
    charging = np.array([False, False, False, False, True])
    battery = np.array([100.0, 100.0, 100.0, 50.0, 40.0])
    start = np.array([drop, drop, drop, drop, charger])
    res = walk_routes(
        wh, is_agv, start, np.full(5, -1), np.zeros(5), routes, np.zeros(5, dtype=bool), charging, battery, dt
    )
    assert res.delivered_at[0] == 2 * wh.edge_minutes[WorkerKind.HUMAN]  # one hop out and back
    assert res.next_node[1] >= 0 and res.to_next[1] == wh.edge_minutes[WorkerKind.HUMAN]  # rule 2
    assert res.picked[2].all() and res.pick_minute[2, 1] < res.pick_minute[2, 0]  # picked on the way, before the head
    assert 0 < res.to_next[3] < 0.7 and res.battery[3] == 50.0 - wh.scenario.battery_drain * dt
    assert (
        res.charge_minutes[4] == dt
        and res.charging[4]
        and res.battery[4] == min(100.0, 40.0 + wh.scenario.charge_rate * dt)
    )
    for i in range(5):
        route = [int(x) for x in routes[i] if x >= 0]
        kind = WorkerKind.AGV if is_agv[i] else WorkerKind.HUMAN
        ref = walk(wh, kind, int(start[i]), -1, 0.0, route, False, bool(charging[i]), float(battery[i]), dt)
        assert as_walk(res, i, len(route)) == of_walk(ref)
