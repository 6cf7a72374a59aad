"""The simulated floor's disruptions: noisy edges, pauses, AGV faults, breaks, cancelled orders.

:class:`Floor` is the schedule of one day's disruptions (:class:`app.domain.params.Disruptions`)
and moves workers through it; :func:`sim_client.simulator.simulate_day` plays it. Everything is
drawn with numpy Generators seeded from the day itself (its orders, its starting fleet and its
index, which the scenario, the seed and the day determine; or an explicit ``seed``), one stream
per kind of event and per worker, so the same day always gets the same floor, and one policy's
decisions never shift another worker's or another event's draws:

* **edge times**: each edge a worker enters takes its nominal minutes times a lognormal factor
  ``exp(sigma * Z - sigma^2 / 2)`` (mean 1; ``human_edge_sigma`` / ``agv_edge_sigma``), the k-th
  edge a worker enters in the day using the k-th draw of its stream. The movement is the domain's
  (:func:`app.domain.dynamics.advance` with ``edge_factor``): no second movement model.
* **pauses**: in each epoch an available worker pauses with probability
  ``human_pause_probability`` / ``agv_pause_probability``, for a uniform ``pause_minutes`` length
  at a uniform moment of the epoch: it follows its plan until then, stands still (an AGV drains
  ``battery_drain`` %/min standing, as the domain does for an idle AGV; it does not charge), then
  goes on for the rest of the epoch.
* **AGV faults** (``offline``) and **breaks** (``break``): ``agv_faults_per_day`` faults in the
  AGV fleet, each on an AGV drawn at random, and ``breaks_per_human`` breaks per human, each
  starting at the start of a random epoch of the day (one that lets it end by the horizon) and
  lasting ``agv_fault_minutes`` / ``human_break_minutes``. An unavailable worker stands still
  (the domain's ``advance``); when the outage ends within an epoch, the worker stands still until
  then and follows its plan for the rest of the epoch.
* **cancellations**: each order is cancelled with probability ``cancel_share``, at a uniform
  minute between its arrival and its deadline; the WMS reports it at the first epoch at or after
  that minute (and after the epoch the order was offered in).

:class:`FloorState` is the :class:`~app.policies.base.EpochState` the floor hands the policy:
``orders`` are what is offered (the new orders and those taken off an unavailable worker's route),
and it carries what a WMS reports about the epoch (the new orders alone, the cancelled ids, each
worker's picks and drop-offs since the last epoch), which ``sim_client.transports`` posts.
"""

from __future__ import annotations

import hashlib
import math
from collections.abc import Callable, Mapping, Sequence
from dataclasses import dataclass, field

import numpy as np

from app.domain.dynamics import StepResult, advance
from app.domain.model import EPS, Order, Worker, WorkerKind, WorkerStatus
from app.domain.params import Disruptions
from app.domain.warehouse import Warehouse
from app.policies.base import EpochState

__all__ = ["Floor", "FloorState", "Outage", "day_seed"]

#: stream ids of the floor's Generators (appended to the day's seed words)
_EDGE, _PAUSE, _FAULT, _BREAK, _CANCEL = 1, 2, 3, 4, 5
#: normal draws fetched at a time per worker (edge factors), epochs of pause draws fetched at a time after the day
_EDGE_BLOCK = 256
_PAUSE_BLOCK = 64


@dataclass(frozen=True)
class FloorState(EpochState):
    """An epoch of the simulated floor: what the policy sees, and what the WMS reports about it.

    ``orders`` (what a policy may assign) are ``new_orders`` followed by the orders taken off
    the routes of workers that are not available (offered again with their ids, arrival and
    deadline). The report: ``new_orders`` (the orders that arrived since the last epoch),
    ``cancelled`` (order ids cancelled since the last epoch that a worker had to pick or had on
    board), ``picked`` (worker id -> ids picked since the last epoch and still on board, in pick
    order) and ``delivered`` (worker id -> (id, minute) dropped off since the last epoch).
    """

    new_orders: tuple[Order, ...] = ()
    cancelled: tuple[str, ...] = ()
    picked: Mapping[str, tuple[str, ...]] = field(default_factory=dict, compare=False)
    delivered: Mapping[str, tuple[tuple[str, float], ...]] = field(default_factory=dict, compare=False)


@dataclass(frozen=True)
class Outage:
    """A worker unavailable from minute ``start`` (inclusive) to ``end`` (exclusive), with ``status``."""

    worker: str
    status: WorkerStatus
    start: float
    end: float


def day_seed(epochs: Sequence[Sequence[Order]], fleet: Sequence[Worker], day: int) -> list[int]:
    """Seed words of a day's floor: a digest of its orders, its starting fleet and its index.

    The orders and the fleet are what (scenario, seed, day) give a day, so the floor is a
    function of those three without the callers of ``simulate_day`` passing the seed."""
    h = hashlib.blake2b(digest_size=16)
    h.update(f"day {day}\n".encode())
    for e, orders in enumerate(epochs):
        for o in orders:
            h.update(f"{e} {o.id} {o.node} {o.arrival!r} {o.deadline!r} {int(o.human_only)}\n".encode())
    for w in fleet:
        h.update(f"w {w.id} {w.kind.value} {w.capacity} {w.node} {w.battery!r}\n".encode())
    d = h.digest()
    return [int.from_bytes(d[i : i + 4], "little") for i in range(0, 16, 4)]


class Floor:
    """One day's disruptions: who is unavailable when, who pauses, which orders are cancelled, edge noise.

    ``epochs`` and ``fleet`` are the day's (the orders per epoch and the starting workers);
    ``seed`` (seed words) defaults to :func:`day_seed`. Nothing here depends on the decisions
    taken, except how many edge factors a worker uses (the k-th edge it enters gets its k-th draw).
    """

    def __init__(
        self,
        wh: Warehouse,
        disruptions: Disruptions,
        epochs: Sequence[Sequence[Order]],
        fleet: Sequence[Worker],
        day: int,
        seed: Sequence[int] | int | None = None,
    ) -> None:
        self.wh = wh
        self.d = disruptions
        sc = wh.scenario
        self.dt = float(sc.epoch_minutes)
        self.n_epochs = min(len(epochs), sc.epochs)
        words = list(day_seed(epochs, fleet, day) if seed is None else ([seed] if isinstance(seed, int) else seed))
        self._words = [int(w) for w in words]
        self.index = {w.id: i for i, w in enumerate(fleet)}
        self.kinds = [w.kind for w in fleet]
        self.ids = [w.id for w in fleet]
        d = disruptions
        # edge factors: one stream per worker
        self._sigma = [d.human_edge_sigma if k is WorkerKind.HUMAN else d.agv_edge_sigma for k in self.kinds]
        self._edge_rng = [self._rng(_EDGE, i) for i in range(len(fleet))]
        self._edge_buf: list[np.ndarray] = [np.empty(0) for _ in fleet]
        self._edge_pos = [0] * len(fleet)
        self._edge_fns = [self._edge_fn(i) for i in range(len(fleet))]
        # pauses: per worker, per epoch (u_pause, u_length, u_offset), drawn in epoch order
        self._p_pause = np.array(
            [d.human_pause_probability if k is WorkerKind.HUMAN else d.agv_pause_probability for k in self.kinds]
        )
        self._pause_rng = [self._rng(_PAUSE, i) for i in range(len(fleet))]
        self._pause_u = np.stack([g.random((max(self.n_epochs, 1), 3)) for g in self._pause_rng]) if fleet else None
        # outages
        self.outages: list[Outage] = self._outages()
        self._by_worker: dict[str, list[tuple[float, float, WorkerStatus]]] = {}
        for o in self.outages:
            self._by_worker.setdefault(o.worker, []).append((o.start, o.end, o.status))
        for spans in self._by_worker.values():
            spans.sort()
        # cancellations: order id -> report epoch, and report epoch -> order ids (in day order)
        self.cancel_epoch: dict[str, int] = {}
        self._cancels: dict[int, list[str]] = {}
        if d.cancel_share > 0:
            self._draw_cancellations(epochs)

    def _draw_cancellations(self, epochs: Sequence[Sequence[Order]]) -> None:
        """Which orders the WMS cancels, and the epoch it reports each (after its own, within its window)."""
        g = self._rng(_CANCEL)
        for e, orders in enumerate(epochs[: self.n_epochs]):
            if not orders:
                continue
            u = g.random((len(orders), 2))
            for order, (u_cancel, u_minute) in zip(orders, u, strict=True):
                if u_cancel >= self.d.cancel_share:
                    continue
                minute = order.arrival + float(u_minute) * max(0.0, order.deadline - order.arrival)
                k = max(e + 1, math.ceil(minute / self.dt - 1e-9))
                self.cancel_epoch[order.id] = k
                self._cancels.setdefault(k, []).append(order.id)

    # ------------------------------------------------------------------ draws
    def _rng(self, stream: int, *more: int) -> np.random.Generator:
        return np.random.default_rng([*self._words, stream, *more])

    def _edge_fn(self, i: int) -> Callable[[int, int], float] | None:
        sigma = self._sigma[i]
        if sigma <= 0:
            return None
        shift = sigma * sigma / 2.0

        def factor(a: int, b: int) -> float:
            pos = self._edge_pos[i]
            buf = self._edge_buf[i]
            if pos >= len(buf):
                buf = self._edge_buf[i] = np.exp(sigma * self._edge_rng[i].standard_normal(_EDGE_BLOCK) - shift)
                pos = 0
            self._edge_pos[i] = pos + 1
            return float(buf[pos])

        return factor

    def edge_factor(self, worker_id: str) -> Callable[[int, int], float] | None:
        """The worker's edge factor function (None: nominal edges)."""
        return self._edge_fns[self.index[worker_id]]

    def _outages(self) -> list[Outage]:
        d, dt, n = self.d, self.dt, self.n_epochs
        out: list[Outage] = []

        def start_epoch(g: np.random.Generator, minutes: float) -> int:
            last = max(0, n - math.ceil(minutes / dt - 1e-9))  # the latest start that ends by the horizon
            return int(g.integers(0, last + 1))

        agvs = [i for i, k in enumerate(self.kinds) if k is WorkerKind.AGV]
        if d.agv_faults_per_day and agvs:
            g = self._rng(_FAULT)
            for _ in range(d.agv_faults_per_day):
                who = agvs[int(g.integers(0, len(agvs)))]
                s = start_epoch(g, d.agv_fault_minutes) * dt
                out.append(Outage(self.ids[who], WorkerStatus.OFFLINE, s, s + d.agv_fault_minutes))
        if d.breaks_per_human:
            for i, k in enumerate(self.kinds):
                if k is not WorkerKind.HUMAN:
                    continue
                g = self._rng(_BREAK, i)
                for _ in range(d.breaks_per_human):
                    s = start_epoch(g, d.human_break_minutes) * dt
                    out.append(Outage(self.ids[i], WorkerStatus.BREAK, s, s + d.human_break_minutes))
        return out

    def _pause_row(self, i: int, epoch: int) -> np.ndarray:
        assert self._pause_u is not None
        while epoch >= self._pause_u.shape[1]:  # after the day (the wind-down): further blocks, in order
            more = np.stack([g.random((_PAUSE_BLOCK, 3)) for g in self._pause_rng])
            self._pause_u = np.concatenate([self._pause_u, more], axis=1)
        return self._pause_u[i, epoch]

    # ------------------------------------------------------------------ the schedule
    def status(self, worker_id: str, minute: float) -> tuple[WorkerStatus, float]:
        """The worker's status at ``minute`` and the minute it is available again (inf when available)."""
        spans = self._by_worker.get(worker_id, ())
        hit = [(e, st) for s, e, st in spans if s <= minute + EPS and minute < e - EPS]
        if not hit:
            return WorkerStatus.AVAILABLE, math.inf
        status = hit[0][1]
        until = max(e for e, _ in hit)
        for s, e, _ in spans:  # overlapping or back-to-back outages: available once the last of them ends
            if s <= until + EPS and e > until:
                until = e
        return status, until

    def with_status(self, workers: Sequence[Worker], minute: float) -> list[Worker]:
        """The workers with the status the schedule gives them at ``minute``."""
        out = []
        for w in workers:
            st, _ = self.status(w.id, minute)
            out.append(w if w.status is st else w.with_(status=st))
        return out

    def cancellations(self, epoch: int) -> list[str]:
        """The order ids the WMS reports cancelled at ``epoch`` (whatever became of the orders)."""
        return self._cancels.get(epoch, [])

    def pause(self, worker: Worker, epoch: int) -> tuple[float, float] | None:
        """(minute within the epoch it starts, its length) of the worker's pause in ``epoch``, or None."""
        i = self.index[worker.id]
        p = self._p_pause[i]
        if p <= 0:
            return None
        u_pause, u_len, u_off = self._pause_row(i, epoch)
        if u_pause >= p:
            return None
        lo, hi = self.d.pause_minutes
        length = min(self.dt, lo + float(u_len) * (hi - lo))
        return float(u_off) * (self.dt - length), length

    # ------------------------------------------------------------------ moving
    def step(self, worker: Worker, epoch: int, now: float, dt: float) -> tuple[StepResult, bool]:
        """Move ``worker`` (its plan already set) ``dt`` minutes from ``now`` on this floor.

        Returns the step (picks, drop-offs and the worker at the end, as :func:`advance` gives
        them) and whether the worker paused."""
        wh = self.wh
        ef = self.edge_factor(worker.id)
        if not worker.available:
            _, until = self.status(worker.id, now)
            still = min(dt, until - now)
            first = advance(wh, worker, now, still)  # an unavailable worker stands still (the domain's rule)
            if still >= dt - EPS:
                return first, False
            back = first.worker.with_(status=WorkerStatus.AVAILABLE)
            return _join(first, advance(wh, back, now + still, dt - still, ef)), False
        pause = self.pause(worker, epoch)
        if pause is None:
            return advance(wh, worker, now, dt, ef), False
        off, length = pause
        parts: list[StepResult] = []
        w = worker
        if off > EPS:
            parts.append(advance(wh, w, now, off, ef))
            w = parts[-1].worker
        parts.append(StepResult(self._stand(w, length)))
        w = parts[-1].worker
        rest = dt - off - length
        if rest > EPS:
            parts.append(advance(wh, w, now + off + length, rest, ef))
        res = parts[0]
        for p in parts[1:]:
            res = _join(res, p)
        return res, True

    def _stand(self, w: Worker, minutes: float) -> Worker:
        """The worker after standing still ``minutes`` (an AGV drains as the domain drains an idle AGV)."""
        if w.kind is not WorkerKind.AGV:
            return w
        b = w.battery - self.wh.scenario.battery_drain * minutes
        return w.with_(battery=max(0.0, b) if b > -1e-6 else b)


def _join(a: StepResult, b: StepResult) -> StepResult:
    """Two consecutive steps of one worker as one."""
    return StepResult(
        b.worker,
        a.picked + b.picked,
        a.delivered + b.delivered,
        a.charge_minutes + b.charge_minutes,
        a.travel_minutes + b.travel_minutes,
        a.visited + b.visited,
    )
