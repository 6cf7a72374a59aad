"""A literal WMS: a client of the dispatch service that knows nothing of the simulator.

It reads the warehouse's graph and travel parameters back from the API
(``GET /v1/warehouses/{id}/layout``), computes its own shortest paths (Dijkstra from each
target, equal-length paths broken by the rule published in docs/layouts.md: neighbours
expanded left, up, right, down, the first predecessor kept) and keeps its own battery
books. It moves its workers exactly as the answers say and nothing else:

* ``route``: walk to each listed pick-up in order along shortest paths, picking there (and
  every order of the route waiting at a node reached on the way, the project semantics),
  then go to the drop-off and drop everything; then stand there;
* ``charge``: walk to the named ``charger`` and charge there until the next answer;
* ``hold``: keep the route it has; an idle worker stands where it is (after the edge it is
  on); a charge mission ends.

AGVs drain ``battery_drain`` %/minute except while charging (``charge_rate`` %/minute, at
most 100 %). Every epoch it posts the orders that arrived and, in ``telemetry`` mode, each
worker's position, battery, charge flag and what it picked and dropped; without telemetry it
sends no worker at all (the service must then rely on its own plan).

What it counts: AGVs whose battery went below 0 %, orders dropped off after their deadline,
orders never dropped off, orders handed out twice, and answers it could not execute.
"""

from __future__ import annotations

import heapq
from dataclasses import dataclass, field
from typing import Any

import httpx

EPS = 1e-9


@dataclass
class FloorWorker:
    id: str
    kind: str
    node: int
    battery: float = 100.0
    next_node: int | None = None
    to_next: float = 0.0
    pending: list[str] = field(default_factory=list)
    onboard: list[str] = field(default_factory=list)
    charging: bool = False
    charger: int | None = None
    picked: list[str] = field(default_factory=list)
    delivered: list[tuple[str, float]] = field(default_factory=list)


@dataclass
class Tally:
    """What a literal day produced."""

    epochs: int = 0
    orders_sent: int = 0
    assigned: int = 0
    delivered: int = 0
    late: int = 0
    undelivered: int = 0
    assigned_twice: int = 0
    agvs_below_zero: set[str] = field(default_factory=set)
    min_battery: float = 100.0
    charge_decisions: int = 0
    not_executable: list[str] = field(default_factory=list)

    def as_dict(self) -> dict[str, Any]:
        return {
            "epochs": self.epochs,
            "orders_sent": self.orders_sent,
            "assigned": self.assigned,
            "delivered": self.delivered,
            "late": self.late,
            "undelivered": self.undelivered,
            "assigned_twice": self.assigned_twice,
            "agvs_below_zero": len(self.agvs_below_zero),
            "min_battery": round(self.min_battery, 3),
            "charge_decisions": self.charge_decisions,
            "not_executable": len(self.not_executable),
        }


class Floor:
    """The graph and the travel/battery parameters, as the API publishes them."""

    def __init__(self, layout: dict[str, Any]) -> None:
        self.n = len(layout["nodes"])
        self.dropoff = int(layout["dropoff"])
        self.chargers = [int(c) for c in layout["chargers"]]
        self.edge_minutes = {k: float(v) for k, v in layout["edge_minutes"].items()}
        self.drain = float(layout["battery_drain"])
        self.rate = float(layout["charge_rate"])
        self.epoch_minutes = float(layout["epoch_minutes"])
        pos = {int(nd["id"]): (nd.get("row"), nd.get("col")) for nd in layout["nodes"]}
        adj: list[list[tuple[int, float]]] = [[] for _ in range(self.n)]
        self.length: dict[tuple[int, int], float] = {}
        for a, b, length in layout["edges"]:
            a, b, length = int(a), int(b), float(length)
            adj[a].append((b, length))
            adj[b].append((a, length))
            self.length[(a, b)] = self.length[(b, a)] = length

        def rank(u: int, v: int) -> tuple[int, int]:
            (ru, cu), (rv, cv) = pos[u], pos[v]
            if None in (ru, cu, rv, cv):
                return (0, v)
            if cv < cu:
                return (0, v)  # left
            if rv < ru:
                return (1, v)  # up
            if cv > cu:
                return (2, v)  # right
            return (3, v)  # down

        for u in range(self.n):
            adj[u].sort(key=lambda nb, u=u: rank(u, nb[0]))
        self.dist = [[float("inf")] * self.n for _ in range(self.n)]
        self.hop = [[-1] * self.n for _ in range(self.n)]
        for target in range(self.n):  # one search from each target: hop[v][target] = first step from v
            d = [float("inf")] * self.n
            d[target] = 0.0
            self.hop[target][target] = target
            done = [False] * self.n
            heap = [(0.0, 0, target)]
            seq = 1
            while heap:
                du, _, u = heapq.heappop(heap)
                if done[u]:
                    continue
                done[u] = True
                for v, length in adj[u]:
                    if du + length < d[v] - 1e-9:
                        d[v] = du + length
                        self.hop[v][target] = u
                        heapq.heappush(heap, (d[v], seq, v))
                        seq += 1
            for v in range(self.n):
                self.dist[v][target] = d[v]

    def to_charger(self, node: int) -> float:
        """AGV minutes from ``node`` to its nearest charger."""
        return min(self.dist[node][c] for c in self.chargers) * self.edge_minutes["agv"]


class LiteralWMS:
    """Drives one warehouse of the service over HTTP and executes its answers literally."""

    def __init__(self, client: httpx.Client, warehouse_id: str, fleet: list[dict[str, Any]], order_nodes: dict[str, int], *, telemetry: bool) -> None:
        self.client = client
        self.order_nodes = order_nodes
        self.wid = warehouse_id
        self.telemetry = telemetry
        r = client.get(f"/v1/warehouses/{warehouse_id}/layout")
        r.raise_for_status()
        self.floor = Floor(r.json())
        self.workers = {w["id"]: FloorWorker(w["id"], w["kind"], int(w["node"]), float(w.get("battery", 100.0))) for w in fleet}
        self.deadline: dict[str, float] = {}
        self.ever_assigned: set[str] = set()
        self.tally = Tally()

    # ------------------------------------------------------------------ the epoch exchange
    def epoch(self, epoch: int, now: float, orders: list[dict[str, Any]]) -> dict[str, Any]:
        body: dict[str, Any] = {"epoch": epoch, "time": now, "orders": orders}
        if self.telemetry:
            body["workers"] = [self._report(w) for w in self.workers.values()]
        for w in self.workers.values():
            w.picked, w.delivered = [], []
        for o in orders:
            self.deadline[o["id"]] = float(o["deadline"])
        r = self.client.post(f"/v1/warehouses/{self.wid}/epoch", json=body)
        if r.status_code != 200:
            raise AssertionError(f"epoch {epoch}: {r.status_code} {r.text[:500]}")
        answer = r.json()
        self.tally.epochs += 1
        self.tally.orders_sent += len(orders)
        self._follow(answer)
        return answer

    def _report(self, w: FloorWorker) -> dict[str, Any]:
        t: dict[str, Any] = {"id": w.id, "node": w.node}
        if w.to_next > EPS:
            t["next_node"], t["to_next"] = w.next_node, w.to_next
        if w.kind == "agv":
            t["battery"], t["charging"] = w.battery, w.charging
        if w.picked:
            t["picked"] = list(w.picked)
        if w.delivered:
            t["delivered"] = [{"id": i, "at": at} for i, at in w.delivered]
        return t

    def _follow(self, answer: dict[str, Any]) -> None:
        seen_now: set[str] = set()
        for d in answer["decisions"]:
            w = self.workers[d["worker_id"]]
            for oid in d["new_order_ids"]:
                if oid in self.ever_assigned or oid in seen_now:
                    self.tally.assigned_twice += 1
                seen_now.add(oid)
            self.ever_assigned.update(d["new_order_ids"])
            self.tally.assigned += len(d["new_order_ids"])
            route = [s["order_id"] for s in d["route"]]
            unknown = [i for i in route if i not in self.deadline]
            if unknown:
                self.tally.not_executable.append(f"{w.id}: route names unknown orders {unknown}")
            # literal: the pick-ups still to make are the route's (an order already on board is not picked twice)
            w.pending = [i for i in route if i not in w.onboard and i in self.deadline]
            if d["action"] == "charge":
                self.tally.charge_decisions += 1
                if w.kind != "agv" or w.pending or w.onboard or d["charger"] not in self.floor.chargers:
                    self.tally.not_executable.append(f"{w.id}: charge while busy or to no charger ({d['charger']})")
                w.charging, w.charger = True, d["charger"]
            else:
                if d["action"] == "assign" and not d["new_order_ids"]:
                    self.tally.not_executable.append(f"{w.id}: assign without orders")
                w.charging, w.charger = False, None

    # ------------------------------------------------------------------ moving the floor
    def advance(self, now: float, dt: float) -> None:
        """Every worker carries out its plan for ``dt`` minutes from minute ``now``."""
        for w in self.workers.values():
            self._move(w, now, dt)

    def finish(self, now: float, limit_minutes: float = 600.0) -> None:
        """After the last answer: workers finish the routes they hold (idle ones stand still); then count the undelivered."""
        t = now
        while any(w.pending or w.onboard for w in self.workers.values()) and t < now + limit_minutes:
            for w in self.workers.values():
                if w.pending or w.onboard:
                    w.charging = False
                    self._move(w, t, self.floor.epoch_minutes)
            t += self.floor.epoch_minutes
        self.tally.undelivered = len(self.ever_assigned) - self.tally.delivered

    def _arrive(self, w: FloorWorker, node: int, at: float) -> None:
        here = [i for i in w.pending if self._node_of(i) == node]
        if here:
            w.pending = [i for i in w.pending if i not in here]
            w.onboard.extend(here)
            w.picked.extend(here)
        if node == self.floor.dropoff and not w.pending and w.onboard:
            for oid in w.onboard:
                w.delivered.append((oid, at))
                self.tally.delivered += 1
                if at > self.deadline[oid] + 1e-6:
                    self.tally.late += 1
            w.onboard = []

    def _node_of(self, oid: str) -> int:
        return self.order_nodes[oid]

    def _move(self, w: FloorWorker, now: float, dt: float) -> None:
        f = self.floor
        em = f.edge_minutes[w.kind]
        t = 0.0
        if w.to_next > EPS:
            if w.to_next > dt + EPS:
                w.to_next -= dt
                t = dt
            else:
                t = w.to_next
                w.node, w.next_node, w.to_next = int(w.next_node or 0), None, 0.0
                self._arrive(w, w.node, now + t)
        else:
            w.next_node, w.to_next = None, 0.0
            self._arrive(w, w.node, now)
        charge_minutes = 0.0
        while t < dt - EPS:
            if w.pending:
                target = self._node_of(w.pending[0])
            elif w.onboard:
                target = f.dropoff
            elif w.charging and w.charger is not None:
                target = w.charger
                if w.node == target:
                    charge_minutes = dt - t
                    break
            else:
                break
            if w.node == target:
                self._arrive(w, w.node, now + t)
                continue
            step = f.hop[w.node][target]
            e = f.length[(w.node, step)] * em
            if t + e > dt + EPS:
                w.next_node, w.to_next = step, t + e - dt
                t = dt
                break
            t += e
            w.node = step
            self._arrive(w, w.node, now + t)
        if w.kind == "agv":
            lowest = w.battery - f.drain * (dt - charge_minutes)  # charging only ever ends an epoch
            if lowest < -1e-6:
                self.tally.agvs_below_zero.add(w.id)
            self.tally.min_battery = min(self.tally.min_battery, lowest)
            w.battery = min(100.0, lowest + f.rate * charge_minutes) if charge_minutes > 0 else lowest


def run_day(
    client: httpx.Client,
    warehouse_id: str,
    fleet: list[dict[str, Any]],
    orders_by_epoch: list[list[dict[str, Any]]],
    *,
    first_epoch: int = 0,
    epochs: int | None = None,
    telemetry: bool,
) -> Tally:
    """Run epochs ``first_epoch .. first_epoch + epochs - 1`` of a day literally; the workers then finish their routes."""
    wms = LiteralWMS(client, warehouse_id, fleet, {o["id"]: int(o["node"]) for day in orders_by_epoch for o in day}, telemetry=telemetry)
    dt = wms.floor.epoch_minutes
    last = len(orders_by_epoch) if epochs is None else min(len(orders_by_epoch), first_epoch + epochs)
    for e in range(first_epoch, last):
        now = e * dt
        wms.epoch(e, now, orders_by_epoch[e])
        wms.advance(now, dt)
    wms.finish(last * dt)
    return wms.tally
