"""A test WMS that knows only the API documentation (docs/api.md and the tie rule of docs/layouts.md).

Nothing here comes from the service's code: the graph, the travel and battery parameters come from
``GET /v1/warehouses/{id}/layout`` and ``GET /v1/warehouses/{id}``; the shortest paths are its own
(Dijkstra from each target, equally short paths broken as docs/layouts.md says: neighbours expanded
left, up, right, down by grid position, by node id without one, the first predecessor found kept);
the orders come from its own seeded generator; its workers move by its own books.

Each epoch it posts the orders that arrived (Poisson arrivals with a late-day peak, random shelf
nodes, some ``human_only``), re-offers orders left unassigned while their deadline is still ahead
(docs: "send it again under the same id"), and either reports every worker (``telemetry``: position,
``next_node`` + ``to_next`` between nodes, AGV battery and ``charging``, ``picked``, ``delivered`` with
their minute) or sends no ``workers`` at all. Then it executes each answer literally:

* a route: the listed stops IN THE LISTED ORDER along its own shortest paths (an order is picked only
  when the worker reaches that stop of the list, never in passing), then the drop-off nearest the last
  pick-up (ties: the first listed; a worker with nothing left to pick drops at the first drop-off it
  reaches), then it stands there;
* ``charge``: go to the named charger and charge there until the next answer;
* ``hold``: keep the route (the answer lists it), or stand still (after the edge it is on) when idle.

AGVs drain ``battery_drain`` %/min except while charging (``charge_rate`` %/min up to 100 %).

The disrupted floor (its own, not the project's simulator): each edge takes its nominal time x
lognormal (sigma 0.25 humans, 0.06 AGVs); a human pauses 1-4 min with 5 % chance per epoch; one AGV is
``offline`` for 60 minutes and one human on ``break`` for 30 (they stand still; an offline AGV is
powered down and does not drain); 1 % of orders are ``cancelled`` a few epochs after they arrive
(a cancelled order on board is carried back to the drop-off and handed back, not reported delivered).
Telemetry then reports where the workers really are (``to_next`` may exceed the nominal edge).

What it reports (it asserts nothing itself): refused epochs (status and body), AGVs below 0 % by its
own books (and the lowest battery), late deliveries, lost orders (assigned, then never delivered,
cancelled or listed unassigned again), ETAs of the answer that differ from its own arrival times on a
nominal floor, routes whose listed order differs from the order the stops are passed, and answers that
cannot be executed as documented (unknown orders, a human-only order on an AGV, more than the
capacity, a charge to a node that is no charger, an order in two routes, a planned unavailable worker).
"""

from __future__ import annotations

import heapq
import math
from collections import Counter
from dataclasses import dataclass, field
from typing import Any

import httpx
import numpy as np

EPS = 1e-9
ETA_TOL = 1e-6


# ---------------------------------------------------------------------------------------------- the floor
class Floor:
    """The graph and the travel/battery parameters of a warehouse, as ``GET .../layout`` publishes them."""

    def __init__(self, layout: dict[str, Any]) -> None:
        self.ids = sorted(int(nd["id"]) for nd in layout["nodes"])
        self.kind = {int(nd["id"]): nd["kind"] for nd in layout["nodes"]}
        self.pos = {int(nd["id"]): (nd.get("row"), nd.get("col")) for nd in layout["nodes"]}
        self.dropoffs = [int(d) for d in layout.get("dropoffs") or [layout["dropoff"]]]
        self.chargers = [int(c) for c in layout["chargers"]]
        self.edge_minutes = {k: float(v) for k, v in layout["edge_minutes"].items()}
        self.drain = float(layout["battery_drain"])
        self.rate = float(layout["charge_rate"])
        self.epoch_minutes = float(layout["epoch_minutes"])
        self.shelves = [i for i in self.ids if self.kind[i] == "shelf"]
        self.adj: dict[int, list[tuple[int, float]]] = {i: [] for i in self.ids}
        self.length: dict[tuple[int, int], float] = {}
        for edge in layout["edges"]:
            a, b = int(edge[0]), int(edge[1])
            length = float(edge[2]) if len(edge) > 2 else 1.0
            self.adj[a].append((b, length))
            self.adj[b].append((a, length))
            self.length[(a, b)] = self.length[(b, a)] = length
        for u in self.ids:
            self.adj[u].sort(key=lambda nb, u=u: self._rank(u, nb[0]))  # type: ignore[misc]
        self.dist: dict[int, dict[int, float]] = {}
        self.hop: dict[int, dict[int, int]] = {i: {} for i in self.ids}
        for target in self.ids:
            self._search(target)

    def _rank(self, u: int, v: int) -> tuple[int, int]:
        """docs/layouts.md: neighbours expanded left, up, right, down (by grid coordinates; by node id without)."""
        (ru, cu), (rv, cv) = self.pos[u], self.pos[v]
        if None in (ru, cu, rv, cv):
            return (0, v)
        if cv < cu:
            return (0, v)
        if rv < ru:
            return (1, v)
        if cv > cu:
            return (2, v)
        return (3, v)

    def _search(self, target: int) -> None:
        """A shortest-path search from ``target``: ``hop[v][target]`` is v's first step, the first predecessor found."""
        d = {i: math.inf for i in self.ids}
        d[target] = 0.0
        self.hop[target][target] = target
        done: set[int] = set()
        heap = [(0.0, 0, target)]
        seq = 1
        while heap:
            du, _, u = heapq.heappop(heap)
            if u in done:
                continue
            done.add(u)
            for v, length in self.adj[u]:
                if du + length < d[v] - 1e-12:
                    d[v] = du + length
                    self.hop[v][target] = u
                    heapq.heappush(heap, (d[v], seq, v))
                    seq += 1
        self.dist[target] = d  # symmetric graph: dist[target][v] == dist[v][target]

    def d(self, a: int, b: int) -> float:
        return self.dist[b][a]

    def path(self, a: int, b: int) -> list[int]:
        """The nodes from ``a`` to ``b`` (both included) along the documented shortest path."""
        out = [a]
        while out[-1] != b:
            out.append(self.hop[out[-1]][b])
        return out

    def nearest_dropoff(self, node: int) -> int:
        return min(self.dropoffs, key=lambda x: (self.d(node, x), self.dropoffs.index(x)))

    def walk(
        self,
        kind: str,
        node: int,
        next_node: int | None,
        to_next: float,
        stops: list[int],
        last_pick: int | None = None,
    ) -> dict[str, Any]:
        """The nominal, literal walk from a position: the minute (from now) it reaches each stop in the listed order,
        the drop-off it ends at and when (the one nearest the last pick-up, or the first drop-off reached with
        nothing left to pick), and every (node, minute) it is at on the way (the start node when standing on it).
        ``last_pick``: where a worker carrying orders with no stop left picked last (None: nothing carried)."""
        em = self.edge_minutes[kind]
        t, here = 0.0, node
        if next_node is not None and to_next > EPS:
            t, here = to_next, next_node
        visits: list[tuple[int, float]] = [(here, t)]
        arrivals = []
        for s in stops:
            p = self.path(here, s)
            for a, b in zip(p, p[1:], strict=False):
                t += self.length[(a, b)] * em
                visits.append((b, t))
            here = s
            arrivals.append(t)
        if stops:
            last_pick = stops[-1]
        if last_pick is None:
            return {"arrivals": arrivals, "dropoff": None, "dropoff_at": None, "visits": visits}
        p = self.path(here, self.nearest_dropoff(last_pick))
        for a, b in zip(p, p[1:], strict=False):
            if a in self.dropoffs:
                break
            t += self.length[(a, b)] * em
            here = b
            visits.append((b, t))
        return {"arrivals": arrivals, "dropoff": here, "dropoff_at": t, "visits": visits}


# ---------------------------------------------------------------------------------------------- orders
class OrderStream:
    """Its own seeded orders: Poisson arrivals per epoch with a late-day peak, uniform shelf nodes, some human-only."""

    def __init__(
        self,
        floor: Floor,
        seed: int,
        epochs: int,
        *,
        base_rate: float = 3.0,
        peak_rate: float = 5.0,
        human_only_share: float = 0.15,
        shelves: list[int] | None = None,
    ) -> None:
        self.floor, self.epochs = floor, epochs
        self.shelves = shelves or floor.shelves
        self.rng = np.random.default_rng(seed)
        self.base, self.peak, self.human_only = base_rate, peak_rate, human_only_share
        self.count = 0

    def rate(self, epoch: int) -> float:
        x = epoch / max(1, self.epochs)
        return self.base + self.peak * math.exp(-(((x - 0.75) / 0.1) ** 2))

    def epoch(self, epoch: int, now: float, max_delay: float) -> list[dict[str, Any]]:
        out = []
        for _ in range(int(self.rng.poisson(self.rate(epoch)))):
            self.count += 1
            o: dict[str, Any] = {"id": f"o{self.count}", "node": int(self.rng.choice(self.shelves))}
            if self.rng.random() < self.human_only:
                o["human_only"] = True
            if self.count % 2 == 0:  # half say their deadline, half take the documented default (arrival + max delay)
                o["deadline"] = now + max_delay
            out.append(o)
        return out


# ---------------------------------------------------------------------------------------------- the books
@dataclass
class Worker:
    id: str
    kind: str
    capacity: int
    node: int
    battery: float = 100.0
    next_node: int | None = None
    to_next: float = 0.0
    status: str = "available"
    stops: list[tuple[str, int]] = field(default_factory=list)  # unpicked stops, in the listed order
    onboard: list[str] = field(default_factory=list)
    charger: int | None = None
    charging: bool = False
    pause: float = 0.0
    last_pick: int | None = None
    picked: list[str] = field(default_factory=list)
    delivered: list[tuple[str, float]] = field(default_factory=list)


@dataclass
class Order:
    id: str
    node: int
    deadline: float
    human_only: bool
    state: str = "open"  # open, assigned, onboard, delivered, released, cancelled, returned
    owner: str | None = None
    ever_assigned: bool = False
    cancel_at: int | None = None
    delivered_at: float | None = None


@dataclass
class Violation:
    epoch: int | None
    kind: str
    detail: str

    def __str__(self) -> str:
        return f"[epoch {self.epoch}] {self.kind}: {self.detail}"


@dataclass
class Report:
    """What one literal day produced: counters, and every disagreement between the answers and the docs."""

    mode: str
    epochs_posted: int = 0
    epochs_answered: int = 0
    orders_sent: int = 0
    offers: int = 0
    assigned: int = 0
    delivered: int = 0
    cancelled: int = 0
    cancelled_on_board: int = 0
    released: int = 0
    min_battery: float = 100.0
    eta_checked: int = 0
    flags: Counter = field(default_factory=Counter)
    violations: list[Violation] = field(default_factory=list)
    late: list[str] = field(default_factory=list)
    lost: list[str] = field(default_factory=list)
    below_zero: list[str] = field(default_factory=list)

    def add(self, epoch: int | None, kind: str, detail: str) -> None:
        self.violations.append(Violation(epoch, kind, detail))

    def of(self, *kinds: str) -> list[Violation]:
        return [v for v in self.violations if v.kind in kinds]

    def summary(self) -> dict[str, Any]:
        return {
            "mode": self.mode,
            "epochs": f"{self.epochs_answered}/{self.epochs_posted}",
            "orders_sent": self.orders_sent,
            "offers": self.offers,
            "assigned": self.assigned,
            "delivered": self.delivered,
            "late": len(self.late),
            "lost": len(self.lost),
            "released": self.released,
            "cancelled": self.cancelled,
            "cancelled_on_board": self.cancelled_on_board,
            "agvs_below_zero": len({b.split(" ")[0] for b in self.below_zero}),
            "min_battery": round(self.min_battery, 3),
            "eta_checked": self.eta_checked,
            "flags": dict(self.flags),
            "violations": dict(Counter(v.kind for v in self.violations)),
        }

    def show(self, items: list[Any], n: int = 8) -> str:
        return "\n  ".join(str(x) for x in items[:n]) + (f"\n  ... {len(items) - n} more" if len(items) > n else "")


@dataclass
class Disruption:
    """The disrupted floor's own dice."""

    seed: int = 7
    sigma: dict[str, float] = field(default_factory=lambda: {"human": 0.25, "agv": 0.06})
    pause_chance: float = 0.05
    pause_minutes: tuple[float, float] = (1.0, 4.0)
    offline_minutes: float = 60.0
    break_minutes: float = 30.0
    offline_from: float = 0.35  # share of the day
    break_from: float = 0.55
    cancel_share: float = 0.01


# ---------------------------------------------------------------------------------------------- the WMS
class LiteralWMS:
    """Drives one warehouse of the service over HTTP and executes its answers literally."""

    def __init__(
        self,
        client: httpx.Client,
        warehouse_id: str,
        *,
        telemetry: bool = True,
        disruption: Disruption | None = None,
    ) -> None:
        if disruption is not None and not telemetry:
            raise ValueError("the disrupted floor reports where its workers really are: it needs telemetry")
        self.client, self.wid, self.telemetry, self.disruption = client, warehouse_id, telemetry, disruption
        layout = client.get(f"/v1/warehouses/{warehouse_id}/layout")
        layout.raise_for_status()
        self.floor = Floor(layout.json())
        wh = client.get(f"/v1/warehouses/{warehouse_id}")
        wh.raise_for_status()
        info = wh.json()
        self.max_delay = float(info["parameters"]["max_delay"])
        self.workers = {
            w["id"]: Worker(w["id"], w["kind"], int(w["capacity"]), int(w["node"]), float(w.get("battery", 100.0)))
            for w in info["fleet"]
        }
        self.orders: dict[str, Order] = {}
        self.epoch_index = -1
        self.now = 0.0
        self.rng = np.random.default_rng(disruption.seed if disruption else 0)
        self.unavailable: dict[str, tuple[str, float]] = {}  # worker -> (status, until minute)
        self.report = Report(
            mode=("disrupted" if disruption else "nominal") + (" telemetry" if telemetry else " no telemetry")
        )

    # ------------------------------------------------------------------ the exchange
    def telemetry_of(self, w: Worker) -> dict[str, Any]:
        t: dict[str, Any] = {"id": w.id, "node": w.node}
        if w.next_node is not None and w.to_next > EPS:
            t["next_node"], t["to_next"] = w.next_node, w.to_next
        if w.kind == "agv":
            t["battery"], t["charging"] = w.battery, w.charging
        if self.disruption is not None:
            t["status"] = w.status
        if w.picked:
            t["picked"] = list(w.picked)
        if w.delivered:
            t["delivered"] = [{"id": i, "at": at} for i, at in w.delivered]
        return t

    def post(self, body: dict[str, Any]) -> httpx.Response:
        return self.client.post(f"/v1/warehouses/{self.wid}/epoch", json=body)

    def step(self, epoch: int, now: float, new_orders: list[dict[str, Any]]) -> dict[str, Any] | None:
        """One epoch: post, follow the answer, move the floor for one epoch. The answer, or None when refused."""
        self.epoch_index, self.now = epoch, now
        if self.disruption is not None:
            self._set_statuses(epoch, now)
        offers = list(new_orders)
        for new in new_orders:
            deadline = float(new.get("deadline", now + self.max_delay))
            self.orders[new["id"]] = Order(new["id"], int(new["node"]), deadline, bool(new.get("human_only", False)))
            if self.disruption is not None and self.rng.random() < self.disruption.cancel_share:
                self.orders[new["id"]].cancel_at = epoch + int(self.rng.integers(1, 4))
        offered = {o["id"] for o in offers}
        for o in self.orders.values():  # docs: an order left unassigned is not kept; send it again under the same id
            if (
                o.state in ("open", "released")
                and o.id not in offered
                and o.deadline >= now + 2 * self.floor.epoch_minutes
            ):
                offers.append({"id": o.id, "node": o.node, "human_only": o.human_only, "deadline": o.deadline})
        cancelled = [
            o.id
            for o in self.orders.values()
            if o.cancel_at is not None and o.cancel_at <= epoch and o.state in ("assigned", "onboard")
        ]
        body: dict[str, Any] = {"epoch": epoch, "time": now, "orders": offers}
        if self.telemetry:
            body["workers"] = [self.telemetry_of(w) for w in self.workers.values()]
        if cancelled:
            body["cancelled"] = cancelled
        self.report.epochs_posted += 1
        self.report.orders_sent += len(new_orders)
        self.report.offers += len(offers)
        r = self.post(body)
        if not 200 <= r.status_code < 300:  # nothing was written: what it reported is reported again next epoch
            self.report.add(epoch, "refused", f"{r.status_code} {r.text[:600]} <- request {_short(body)}")
            for oid in offered:
                self.orders[oid].state = "released"
            self.advance(now, self.floor.epoch_minutes)
            return None
        for w in self.workers.values():
            w.picked, w.delivered = [], []
        answer = r.json()
        self.report.epochs_answered += 1
        self._cancel(epoch, cancelled, answer)
        self.follow(epoch, now, answer, {o["id"] for o in offers})
        self.advance(now, self.floor.epoch_minutes)
        return answer

    def _cancel(self, epoch: int, cancelled: list[str], answer: dict[str, Any]) -> None:
        on_board_listed = set(answer.get("cancelled_on_board") or [])
        for oid in cancelled:
            o = self.orders[oid]
            self.report.cancelled += 1
            if o.state == "onboard":
                self.report.cancelled_on_board += 1
                if oid not in on_board_listed:
                    self.report.add(
                        epoch,
                        "cancel",
                        f"{oid} was on board of {o.owner}, not in cancelled_on_board {sorted(on_board_listed)}",
                    )
            elif oid in on_board_listed:
                self.report.add(epoch, "cancel", f"{oid} was not picked, yet listed in cancelled_on_board")
            o.state = "cancelled" if o.state == "assigned" else "returned"
            if o.state == "cancelled" and o.owner is not None:
                w = self.workers[o.owner]
                w.stops = [s for s in w.stops if s[0] != oid]

    def follow(self, epoch: int, now: float, answer: dict[str, Any], offered: set[str]) -> None:
        """Take each decision as the worker's plan, checking it can be executed as the docs say."""
        rep = self.report
        if answer.get("epoch") != epoch or abs(float(answer.get("time", -1)) - now) > ETA_TOL:
            rep.add(epoch, "answer", f"answer names epoch {answer.get('epoch')} time {answer.get('time')}")
        decisions = {d["worker_id"]: d for d in answer["decisions"]}
        if set(decisions) != set(self.workers) or len(decisions) != len(answer["decisions"]):
            rep.add(epoch, "answer", f"decisions for {sorted(decisions)} (fleet {sorted(self.workers)})")
        unassigned = set(answer.get("unassigned_order_ids") or [])
        in_route: dict[str, str] = {}
        for wid, d in decisions.items():
            w = self.workers.get(wid)
            if w is None:
                continue
            for flag in ("rerouted", "delayed", "battery_short"):
                if d.get(flag):
                    rep.flags[flag] += 1
            rep.flags[d["action"]] += 1
            if "status" in d and d["status"] != w.status:
                rep.add(epoch, "status", f"{wid} reported {w.status!r}, decision says {d['status']!r}")
            stops: list[tuple[str, int]] = []
            for s in d["route"]:
                oid, node = s["order_id"], int(s["node"])
                o = self.orders.get(oid)
                problem = None
                if o is None:
                    problem = "an order never sent"
                elif o.node != node:
                    problem = f"node {node}, the order is at {o.node}"
                elif o.state in ("delivered", "cancelled", "returned"):
                    problem = f"an order already {o.state}"
                elif o.state == "onboard":
                    problem = f"an order already on board of {o.owner}"
                elif oid in in_route:
                    problem = f"an order also routed to {in_route[oid]}"
                elif o.human_only and w.kind != "human":
                    problem = "a human-only order on an AGV"
                if problem:
                    rep.add(epoch, "route", f"{wid}'s route lists {oid}: {problem}; decision {d}")
                    continue
                in_route[oid] = wid
                stops.append((oid, node))
            if not set(d["new_order_ids"]) <= {s["order_id"] for s in d["route"]}:
                rep.add(epoch, "route", f"{wid}: new_order_ids not in its route; decision {d}")
            if len(stops) + len(w.onboard) > w.capacity:
                rep.add(epoch, "route", f"{wid} carries {w.onboard} and is given {stops}: over capacity {w.capacity}")
            if d["action"] == "assign" and not d["new_order_ids"]:
                rep.add(epoch, "route", f"{wid}: assign without new orders; decision {d}")
            if d["action"] == "charge":
                if w.kind != "agv" or d["charger"] not in self.floor.chargers:
                    rep.add(epoch, "charge", f"{wid} ({w.kind}) sent to charge at {d['charger']}")
                elif stops or w.onboard:
                    rep.add(epoch, "charge", f"{wid} sent to charge with stops {stops} and on board {w.onboard}")
                w.charger = d["charger"]
            else:
                w.charger = None
                w.charging = False
            if w.status != "available" and (d["action"] != "hold" or d["new_order_ids"] or stops):
                rep.add(epoch, "unavailable", f"{wid} is {w.status}, yet decision {d}")
            self._check_route(epoch, now, w, stops, d)
            w.stops = stops
        # the books of every order: assigned to whom, released, or vanished
        for oid, wid in in_route.items():
            o = self.orders[oid]
            if not o.ever_assigned:
                rep.assigned += 1
            o.ever_assigned, o.state, o.owner = True, "assigned", wid
        for o in self.orders.values():
            if o.state == "assigned" and o.id not in in_route:
                if o.id in unassigned:
                    o.state, o.owner = "released", None
                    rep.released += 1  # an assigned order released (an unavailable worker's, say)
                else:
                    o.state = "vanished"
                    rep.add(epoch, "vanished", f"{o.id} (assigned to {o.owner}) is in no route and not unassigned")
        for oid in offered - set(in_route):
            self.orders[oid].state = "released"
            if oid not in unassigned:
                rep.add(epoch, "answer", f"{oid} offered, neither routed nor listed in unassigned_order_ids")

    def _check_route(self, epoch: int, now: float, w: Worker, stops: list[tuple[str, int]], d: dict[str, Any]) -> None:
        """The listed order is the order the stops are passed; on a nominal floor the ETAs are the literal arrivals."""
        if (not stops and not w.onboard) or w.status != "available":
            return
        last = w.last_pick if w.last_pick is not None else w.node
        walk = self.floor.walk(w.kind, w.node, w.next_node, w.to_next, [n for _, n in stops], last_pick=last)
        here = w.next_node if (w.next_node is not None and w.to_next > EPS) else w.node
        nodes = {n for _, n in stops}
        if any(m in self.floor.path(here, n)[:-1] for n in nodes for m in nodes - {n}):
            self.report.flags["crossing"] += 1  # a route where one stop lies on the way to another: order matters
        for j, (oid, node) in enumerate(stops):
            early = [tau for n, tau in walk["visits"] if n == node and tau < walk["arrivals"][j] - EPS]
            if early:
                self.report.add(
                    epoch,
                    "route_order",
                    f"{w.id} is at {oid}'s node {node} at +{early[0]:g} min, before "
                    f"its turn (stop {j + 1}, +{walk['arrivals'][j]:g}); from {_pos(w)}; decision {d}",
                )
        if self.disruption is not None:
            return
        self.report.eta_checked += 1
        for j, s in enumerate(d["route"][: len(stops)]):
            mine = now + walk["arrivals"][j]
            if s.get("eta") is None or abs(float(s["eta"]) - mine) > ETA_TOL:
                self.report.add(
                    epoch,
                    "eta",
                    f"{w.id} stop {s['order_id']}: answer eta {s.get('eta')}, literal arrival "
                    f"{mine:g} from {_pos(w)}; decision {d}",
                )
        mine = now + walk["dropoff_at"]
        if d.get("dropoff_eta") is None or abs(float(d["dropoff_eta"]) - mine) > ETA_TOL:
            self.report.add(
                epoch,
                "eta",
                f"{w.id} dropoff_eta {d.get('dropoff_eta')}, literal arrival {mine:g} "
                f"from {_pos(w)} carrying {w.onboard}; decision {d}",
            )

    # ------------------------------------------------------------------ the disrupted floor's statuses
    def _set_statuses(self, epoch: int, now: float) -> None:
        dis = self.disruption
        assert dis is not None
        for wid, (_, until) in list(self.unavailable.items()):
            if now >= until - EPS:
                self.workers[wid].status = "available"
                del self.unavailable[wid]
        day = self.day_minutes
        for kind, share, status, minutes in (
            ("agv", dis.offline_from, "offline", dis.offline_minutes),
            ("human", dis.break_from, "break", dis.break_minutes),
        ):
            start = math.floor(share * day / self.floor.epoch_minutes) * self.floor.epoch_minutes
            if abs(now - start) < EPS:
                cands = [w for w in self.workers.values() if w.kind == kind and w.status == "available"]
                if cands:  # the busiest one: the interesting case (unpicked orders to re-plan)
                    w = max(cands, key=lambda w: (len(w.stops), len(w.onboard)))
                    w.status = status
                    self.unavailable[w.id] = (status, now + minutes)

    day_minutes: float = 1440.0

    # ------------------------------------------------------------------ moving the floor
    def advance(self, now: float, dt: float, only_busy: bool = False) -> None:
        for w in self.workers.values():
            if only_busy and not (w.stops or w.onboard):
                continue
            self._move(w, now, dt)

    def _edge_minutes(self, w: Worker, a: int, b: int) -> float:
        e = self.floor.length[(a, b)] * self.floor.edge_minutes[w.kind]
        if self.disruption is not None:
            e *= float(self.rng.lognormal(0.0, self.disruption.sigma[w.kind]))
        return e

    def _target(self, w: Worker) -> int | None:
        if w.stops:
            return w.stops[0][1]
        if w.onboard:
            return self._dropoff_of(w)
        return w.charger

    def _dropoff_of(self, w: Worker) -> int:
        return self.floor.nearest_dropoff(w.last_pick if w.last_pick is not None else w.node)

    def _arrive(self, w: Worker, at: float) -> None:
        while w.stops and w.stops[0][1] == w.node:
            oid = w.stops.pop(0)[0]
            w.onboard.append(oid)
            w.picked.append(oid)
            w.last_pick = w.node
            o = self.orders[oid]
            o.state = "onboard"
        if not w.stops and w.onboard and w.node in self.floor.dropoffs:
            for oid in w.onboard:
                o = self.orders[oid]
                if o.state == "returned":
                    continue  # cancelled on board: handed back, not a delivery
                o.state, o.delivered_at = "delivered", at
                w.delivered.append((oid, at))
                self.report.delivered += 1
                if at > o.deadline + ETA_TOL:
                    self.report.late.append(f"{oid} by {w.id}: deadline {o.deadline:g}, delivered {at:g}")
            w.onboard = []

    def _move(self, w: Worker, now: float, dt: float) -> None:
        t, charge_minutes, powered = 0.0, 0.0, True
        w.charging = False
        if w.status != "available":
            powered = w.status != "offline"
            t = dt
        elif (
            self.disruption is not None
            and w.kind == "human"
            and w.pause <= EPS
            and self.rng.random() < self.disruption.pause_chance
        ):
            w.pause = float(self.rng.uniform(*self.disruption.pause_minutes))
        if w.pause > EPS and t < dt:
            used = min(w.pause, dt)
            w.pause -= used
            t += used
        guard = 0
        while t < dt - EPS:
            guard += 1
            if guard > 10_000:
                raise RuntimeError(f"{w.id} does not move: {w}")
            if w.next_node is not None and w.to_next > EPS:
                if t + w.to_next > dt + EPS:
                    w.to_next -= dt - t
                    t = dt
                    break
                t += w.to_next
                w.node, w.next_node, w.to_next = w.next_node, None, 0.0
                self._arrive(w, now + t)
                continue
            w.next_node, w.to_next = None, 0.0
            self._arrive(w, now + t)
            target = self._target(w)
            if target is None:
                break
            if w.node == target:
                if not w.stops and not w.onboard:  # at the charger of a charge decision
                    charge_minutes = dt - t
                    w.charging = True
                    break
                continue
            step = self.floor.hop[w.node][target]
            w.next_node, w.to_next = step, self._edge_minutes(w, w.node, step)
        if w.kind == "agv":
            lowest = w.battery - (self.floor.drain * (dt - charge_minutes) if powered else 0.0)
            self.report.min_battery = min(self.report.min_battery, lowest)
            if lowest < -ETA_TOL:
                self.report.below_zero.append(f"{w.id} {lowest:.3f} % at minute {now + dt - charge_minutes:g}")
                lowest = 0.0  # reported, then the books go on from a flat battery (a battery is never reported below 0)
            w.battery = min(100.0, max(0.0, lowest) + self.floor.rate * charge_minutes)

    # ------------------------------------------------------------------ a day
    def finish(self, now: float, limit_minutes: float = 240.0) -> Report:
        """After the last answer the workers finish the routes they hold; then the lost orders are counted."""
        t = now
        for w in self.workers.values():
            w.charger, w.status = None, "available"
        while any(w.stops or w.onboard for w in self.workers.values()) and t < now + limit_minutes:
            self.advance(t, self.floor.epoch_minutes, only_busy=True)
            t += self.floor.epoch_minutes
        for o in self.orders.values():
            if o.ever_assigned and o.state in ("assigned", "onboard", "vanished"):
                self.report.lost.append(f"{o.id} ({o.state}, last owner {o.owner}, deadline {o.deadline:g})")
        return self.report

    def run_day(self, stream: OrderStream, epochs: int) -> Report:
        dt = self.floor.epoch_minutes
        self.day_minutes = epochs * dt
        for e in range(epochs):
            now = e * dt
            self.step(e, now, stream.epoch(e, now, self.max_delay))
        return self.finish(epochs * dt)


def _pos(w: Worker) -> str:
    return f"node {w.node}" + (
        f" -> {w.next_node} ({w.to_next:g} min left)" if w.next_node is not None and w.to_next > EPS else ""
    )


def _short(body: dict[str, Any]) -> str:
    s = str(body)
    return s if len(s) < 600 else s[:600] + "..."


def create_warehouse(
    client: httpx.Client,
    wid: str,
    fleet: list[dict[str, Any]],
    policy: str,
    *,
    layout: str | dict[str, Any] = "grid-10x10",
    parameters: dict[str, Any] | None = None,
) -> dict[str, Any]:
    body: dict[str, Any] = {"id": wid, "layout": layout, "fleet": fleet, "policy": {"name": policy}}
    if parameters:
        body["parameters"] = parameters
    r = client.post("/v1/warehouses", json=body)
    if r.status_code != 201:
        raise AssertionError(f"creating {wid}: {r.status_code} {r.text[:600]}")
    return r.json()


def random_fleet(seed: int, floor_shelves: list[int], humans: int = 5, agvs: int = 5) -> list[dict[str, Any]]:
    """Humans and AGVs on random shelf nodes, AGV batteries 20-100 %."""
    rng = np.random.default_rng(seed)
    fleet: list[dict[str, Any]] = [
        {"id": f"h{i}", "kind": "human", "node": int(rng.choice(floor_shelves))} for i in range(humans)
    ]
    fleet += [
        {"id": f"a{i}", "kind": "agv", "node": int(rng.choice(floor_shelves)), "battery": float(rng.integers(20, 101))}
        for i in range(agvs)
    ]
    return fleet
