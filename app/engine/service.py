"""The dispatch service: every served warehouse's engine, its persistence and its stream.

* ``create`` / ``delete`` warehouses (definition checked by ``build_config``, stored in one
  transaction with the starting fleet);
* ``post_epoch``: the idempotency rules (same index + same body -> the stored answer; same
  index + another body, an older index, or a time that does not move forward -> 409), then
  the engine's step in a worker thread, one database transaction for the request, answer,
  orders, worker states and progress, and only after the commit the new state is swapped
  in and the answer published on the stream;
* ``load_all`` at start-up rebuilds every warehouse from the database (restart safety).

Several replicas, one truth (PostgreSQL): the database is the state. An epoch runs inside one
transaction that first locks the warehouse's row (``SELECT ... FOR UPDATE``), so one epoch per
warehouse runs at a time across processes; under that lock the replica compares its in-memory
copy with the row (creation time, last epoch) and reloads the state another replica committed,
checks idempotency against the stored epochs (a retry on any replica gets the stored answer),
decides, writes and commits. Reads refresh a stale copy the same way (``fresh``). A replica
killed mid-epoch leaves nothing: its transaction is rolled back and the lock released. On
SQLite the row lock does not exist: one process is supported (``--workers 1``).

Nothing slow runs on the event loop: the epoch's transaction, layout building (every
shortest path) and database work run in a pool of ``DISPATCH_DECISION_THREADS`` worker threads;
the decision itself (the policy's enumeration, scoring and ILP: the engine's ``step``) runs in
decision worker processes (``DISPATCH_DECISION_MODE=process``, app.engine.workers: the
transaction's thread waits for it; the commit stays here) or, in ``thread`` mode, in that same
thread (the policy's Python then holds the GIL the event loop needs). ``/healthz``, reads and
other warehouses' epochs are answered while one epoch is solved. Each warehouse has its own
lock: one epoch per warehouse at a time, in order.

The policies are built and pooled by app.engine.provider; answers are encoded by app.engine.wire.
"""

from __future__ import annotations

import asyncio
import functools
import logging
import time
from collections.abc import Callable, Mapping
from concurrent.futures import ThreadPoolExecutor
from typing import Any, TypeVar

from sqlalchemy.exc import IntegrityError
from sqlalchemy.orm import Session, sessionmaker

from app.db import service_repo as repo
from app.db.service_models import ServiceOrder, ServiceWarehouse
from app.domain.model import Order, Worker
from app.engine.config import WarehouseConfig, build_config, with_fleet
from app.engine.core import (
    EngineState,
    EpochInput,
    EpochOutcome,
    OrderRecord,
    WarehouseEngine,
    restore_state,
    worker_position,
)
from app.engine.errors import EpochConflict, InputError, UnknownWarehouse, WarehouseExists
from app.engine.provider import PolicyProvider
from app.engine.sync import Delta, ReloadStats, delta_applies, delta_state
from app.engine.wire import encode, request_hash
from app.engine.workers import DecisionWorkers
from app.settings import Settings

T = TypeVar("T")

log = logging.getLogger("dispatch.service")

Publish = Callable[..., None]  # (warehouse, message[, previous epoch, fleet change: what an epoch's message follows])
EpochHook = Callable[["WarehouseEngine", EpochOutcome, float], None]  # (engine, result, seconds) after the commit


def worker_row(w: Worker) -> dict[str, Any]:
    return {
        "worker_id": w.id,
        "node": w.node,
        "next_node": w.next_node,
        "to_next": w.to_next,
        "battery": w.battery,
        "charging": w.charging,
        "pending": [o.id for o in w.pending],
        "onboard": [o.id for o in w.onboard],
        "status": w.status.value,
    }


def order_row(r: OrderRecord) -> dict[str, Any]:
    o = r.order
    return {
        "order_id": o.id,
        "node": o.node,
        "arrival": o.arrival,
        "deadline": o.deadline,
        "human_only": o.human_only,
        "status": r.status,
        "worker_id": r.worker_id,
        "epoch": r.epoch,
        "picked_at": r.picked_at,
        "delivered_at": r.delivered_at,
        "at_risk": r.at_risk,
    }


def _record(row: ServiceOrder) -> OrderRecord:
    return OrderRecord(
        Order(row.order_id, row.node, row.arrival, row.deadline, row.human_only),
        row.status,
        row.epoch,
        worker_id=row.worker_id,
        picked_at=row.picked_at,
        delivered_at=row.delivered_at,
        at_risk=row.at_risk,
    )


class DispatchService:
    """All served warehouses, backed by the database."""

    def __init__(
        self,
        settings: Settings,
        sessions: sessionmaker[Session],
        publish: Publish | None = None,
        listeners: Callable[[str], int] | None = None,
        served: bool = False,
        inline: bool = False,
    ) -> None:
        self.settings = settings
        #: run the decision-pool work on the calling (event-loop) thread: a single waiting caller (embedded)
        self.inline = inline
        self.sessions = sessions
        self.publish = publish
        #: how many stream subscribers a warehouse has (None: publish every epoch); an epoch's stream
        #: message (a scan of the warehouse's orders) is only built when someone listens
        self.listeners = listeners
        self.policies = PolicyProvider(settings)
        self.engines: dict[str, WarehouseEngine] = {}
        self._versions: dict[str, repo.Version] = {}  # (created_at, last_epoch, fleet_version) of each in-memory copy
        self.epoch_hooks: list[EpochHook] = []  # metrics and the epoch log (app.observability)
        self.fleet_hooks: list[Callable[[str, dict[str, Any]], None]] = []  # metrics and the log of fleet changes
        #: catch-ups with what other replicas committed (app.engine.sync), exposed on /metrics
        self.reloads = ReloadStats()
        #: the last catch-up by delta of each warehouse, for its decision worker (process mode)
        self._deltas: dict[str, Delta] = {}
        self._locks: dict[str, asyncio.Lock] = {}
        self._registry_lock = asyncio.Lock()
        self._pool = ThreadPoolExecutor(max_workers=settings.decision_threads, thread_name_prefix="dispatch-decide")
        #: ``process`` mode: epochs are stepped in worker processes (app.engine.workers); None: in the pool's threads
        self.decision_mode = settings.resolved_decision_mode(served)
        self.workers: DecisionWorkers | None = None
        if self.decision_mode == "process":
            self.workers = DecisionWorkers(
                settings, settings.resolved_decision_processes(), settings.decision_nice, self.reloads
            )

    async def _off_loop(self, fn: Callable[..., T], *args: Any) -> T:
        """Run ``fn(*args)`` in the decision pool (never on the event loop, unless ``inline``)."""
        if self.inline:
            return fn(*args)
        return await asyncio.get_running_loop().run_in_executor(self._pool, functools.partial(fn, *args))

    def start_workers(self) -> None:
        """Start the decision worker processes in the background (process mode; no wait)."""
        if self.workers is not None:
            self._pool.submit(self.workers.warm)

    def close(self) -> None:
        """Stop the decision worker processes and the decision pool (after the last request): the workers
        first, so a start-up still waiting for one (``start_workers``) ends at once."""
        if self.workers is not None:
            self.workers.close()
        self._pool.shutdown(wait=True, cancel_futures=True)

    # ------------------------------------------------------------------ start-up
    def load_all(self) -> int:
        """Rebuild every stored warehouse (configuration, plans, orders)."""
        with self.sessions() as s:
            for row in repo.list_warehouses(s):
                self._sync(s, row)
        return len(self.engines)

    def _sync(self, s: Session, row: ServiceWarehouse | repo.WarehouseHead) -> WarehouseEngine:
        """The engine of ``row``, reloaded from the database when its in-memory copy is missing or stale
        (another replica created it anew, changed its fleet or answered an epoch since: then, the fleet
        unchanged, only the rows changed since the copy's epoch are read, app.engine.sync)."""
        version = (row.created_at, row.last_epoch, int(row.fleet_version or 0))
        eng = self.engines.get(row.id)
        known = self._versions.get(row.id)
        if eng is not None and known == version:
            return eng
        t0 = time.perf_counter()
        if eng is not None and delta_applies(known, version, eng):  # only what changed since the copy's epoch
            eng.state, delta = delta_state(s, eng, row, _record)
            if self.workers is not None:
                self._deltas[row.id] = delta
            self._versions[row.id] = version
            self.reloads.add(row.id, "delta", time.perf_counter() - t0)
            return eng
        kind = "load" if eng is None or known is None or known[0] != row.created_at else "full"
        if eng is None or known is None or known[0] != row.created_at or known[2] != version[2]:
            definition = (
                row.config if isinstance(row, ServiceWarehouse) else repo.warehouse_config(s, warehouse_id=row.id)
            )
            if definition is None:  # deleted between the two reads
                self._forget(row.id)
                raise UnknownWarehouse(row.id)
            if (
                eng is not None and known is not None and known[0] == row.created_at
            ):  # a fleet change: same floor, new fleet
                cfg = with_fleet(eng.config, list(definition.get("fleet") or []))
                eng = WarehouseEngine(cfg, eng.policy)
                if self.workers is not None:
                    self.workers.forget(row.id)
            else:
                cfg = build_config(definition)
                eng = WarehouseEngine(
                    cfg, self.policies.get(cfg.policy, self.policies.model_for(cfg), cfg.time_limit_s)
                )
        records = [_record(o) for o in repo.load_orders(s, warehouse_id=row.id)]
        eng.state = restore_state(
            eng.config.fleet, repo.load_workers(s, warehouse_id=row.id), records, row.last_epoch, row.last_time
        )
        self.engines[row.id] = eng
        self._versions[row.id] = version
        self.reloads.add(row.id, kind, time.perf_counter() - t0)
        return eng

    def _fresh_sync(self, warehouse_id: str) -> WarehouseEngine:
        with self.sessions() as s:
            row = repo.get_warehouse(s, warehouse_id=warehouse_id)
            if row is None:
                self._forget(warehouse_id)
                raise UnknownWarehouse(warehouse_id)
            return self._sync(s, row)

    def _forget(self, warehouse_id: str) -> None:
        self.engines.pop(warehouse_id, None)
        self._versions.pop(warehouse_id, None)
        self._deltas.pop(warehouse_id, None)
        self.reloads.forget(warehouse_id)

    def copy_version(self, warehouse_id: str) -> repo.Version | None:
        """The version of this process's copy of a warehouse, ``(created_at, last_epoch, fleet_version)`` (None: no
        copy)."""
        return self._versions.get(warehouse_id)

    def _version_sync(self, warehouse_id: str) -> repo.Version | None:
        with self.sessions() as s:
            return repo.warehouse_version(s, warehouse_id=warehouse_id)

    async def fresh(self, warehouse_id: str) -> WarehouseEngine:
        """The warehouse's engine as committed in the database (reloaded if another replica moved it on).

        A copy that matches the database is returned at once, without waiting for an epoch of
        this process in progress (its commit has not happened yet, so the copy is current)."""
        version = await self._off_loop(self._version_sync, warehouse_id)
        if version is None:
            self._forget(warehouse_id)
            raise UnknownWarehouse(warehouse_id)
        eng = self.engines.get(warehouse_id)
        if eng is not None and self._versions.get(warehouse_id) == version:
            return eng
        async with self._lock(warehouse_id):
            return await self._off_loop(self._fresh_sync, warehouse_id)

    def _refresh_all_sync(self) -> None:
        with self.sessions() as s:
            versions = repo.warehouse_versions(s)
            for wid in list(self.engines):
                if wid not in versions:
                    self._forget(wid)
            for wid, version in versions.items():
                if self._versions.get(wid) != version:
                    row = repo.get_warehouse(s, warehouse_id=wid)
                    if row is not None:
                        self._sync(s, row)

    async def refresh_all(self) -> dict[str, WarehouseEngine]:
        """Every warehouse in the database (those another replica created included), fresh."""
        await self._off_loop(self._refresh_all_sync)
        return self.engines

    def ensure_default(self) -> None:
        """Create the configured default warehouse if the database does not hold it yet."""
        definition = self.settings.default_warehouse_config()
        if definition is None:
            return
        wid = self.settings.default_warehouse_id
        if wid in self.engines:
            return
        definition = {**definition, "id": wid}
        cfg = build_config(definition)
        try:
            self._create_sync(cfg)
        except WarehouseExists:  # another replica created it at the same moment
            self._fresh_sync(wid)

    # ------------------------------------------------------------------ warehouses
    def get(self, warehouse_id: str) -> WarehouseEngine:
        eng = self.engines.get(warehouse_id)
        if eng is None:
            raise UnknownWarehouse(warehouse_id)
        return eng

    def _lock(self, warehouse_id: str) -> asyncio.Lock:
        lock = self._locks.get(warehouse_id)
        if lock is None:
            lock = self._locks[warehouse_id] = asyncio.Lock()
        return lock

    def _create_sync(self, cfg: WarehouseConfig) -> WarehouseEngine:
        box = self.policies.get(cfg.policy, self.policies.model_for(cfg), cfg.time_limit_s)
        try:  # a value model trained for another warehouse is refused now, not at the first epoch
            with box.lock:
                box.policy.check(cfg.warehouse)
        except ValueError as exc:
            raise InputError.at(("body", "policy", "model"), str(exc)) from None
        try:
            with self.sessions() as s, s.begin():
                if repo.get_warehouse(s, warehouse_id=cfg.id) is not None:
                    raise WarehouseExists(cfg.id)
                rows = [
                    {"position": i, "kind": w.kind.value, "capacity": w.capacity, **worker_row(w)}
                    for i, w in enumerate(cfg.fleet)
                ]
                repo.add_warehouse(
                    s, warehouse_id=cfg.id, name=cfg.name, definition=cfg.definition, policy=cfg.policy, workers=rows
                )
        except IntegrityError:  # another replica inserted the same id between our check and our insert
            raise WarehouseExists(cfg.id) from None
        with self.sessions() as s:
            row = repo.get_warehouse(s, warehouse_id=cfg.id)
            created = row.created_at if row is not None else None
        eng = WarehouseEngine(cfg, box, EngineState(cfg.fleet, {}))
        self.engines[cfg.id] = eng
        self._versions[cfg.id] = (created, None, 0)
        if self.workers is not None:  # its worker takes it now, not at its first epoch
            self.workers.adopt(eng, (created, None))
        return eng

    async def create(self, definition: Mapping[str, Any]) -> WarehouseEngine:
        if definition["id"] in self.engines:
            raise WarehouseExists(str(definition["id"]))
        cfg = await self._off_loop(build_config, definition)  # the layout's shortest paths: off the loop
        async with self._registry_lock:
            if cfg.id in self.engines:
                raise WarehouseExists(cfg.id)
            return await self._off_loop(self._create_sync, cfg)

    async def delete(self, warehouse_id: str) -> None:
        async with self._registry_lock:
            self.get(warehouse_id)
            async with self._lock(warehouse_id):

                def _delete() -> None:
                    with self.sessions() as s, s.begin():
                        repo.delete_warehouse(s, warehouse_id=warehouse_id)

                await self._off_loop(_delete)
                self._forget(warehouse_id)
                if self.workers is not None:
                    self.workers.forget(warehouse_id)
            self._locks.pop(warehouse_id, None)

    # ------------------------------------------------------------------ epochs
    async def post_epoch(
        self, warehouse_id: str, body: Mapping[str, Any], inp: EpochInput, explain: bool = False
    ) -> tuple[dict[str, Any], bool]:
        """Answer an epoch; returns (answer, replayed) where replayed marks a stored answer to a retry.

        ``explain`` adds the explanation to the answer (stored with it: a retry gets the stored answer)."""
        answer, _, replayed = await self._post_epoch(warehouse_id, body, inp, explain)
        return answer, replayed

    async def post_epoch_json(
        self, warehouse_id: str, body: Mapping[str, Any], inp: EpochInput, explain: bool = False
    ) -> tuple[bytes, bool]:
        """:meth:`post_epoch` with the answer already encoded as JSON (encoded in the decision pool, not on the
        loop)."""
        _, encoded, replayed = await self._post_epoch(warehouse_id, body, inp, explain)
        return encoded, replayed

    async def _post_epoch(
        self, warehouse_id: str, body: Mapping[str, Any], inp: EpochInput, explain: bool
    ) -> tuple[dict[str, Any], bytes, bool]:
        if warehouse_id not in self.engines:
            await self.fresh(warehouse_id)  # created by another replica, or unknown (404)
        async with self._lock(warehouse_id):
            h = request_hash(body)
            t0 = time.perf_counter()
            eng, result, answer, encoded, message = await self._off_loop(
                self._epoch_transaction, warehouse_id, body, h, inp, explain
            )
            elapsed = time.perf_counter() - t0
            if result is None:
                return answer, encoded, True
            previous = eng.state.last_epoch  # the epoch this one follows (the stream keeps their order)
            eng.state = result.state
            known = self._versions.get(warehouse_id, (None, None, 0))
            fleet_seq = known[2]  # the last fleet change before it
            self._versions[warehouse_id] = (known[0], inp.epoch, known[2])
        for hook in self.epoch_hooks:
            try:
                hook(eng, result, elapsed)
            except Exception:  # an observer must never fail an answered epoch
                log.exception("epoch hook failed")
        if self.publish is not None and message is not None:
            self.publish(warehouse_id, message, previous, fleet_seq)
        return answer, encoded, False

    def _epoch_transaction(
        self, warehouse_id: str, body: Mapping[str, Any], h: str, inp: EpochInput, explain: bool
    ) -> tuple[WarehouseEngine, EpochOutcome | None, dict[str, Any], bytes, dict[str, Any] | None]:
        """In the decision pool, one transaction: lock the warehouse row, catch up with the committed
        state, the idempotency rules, the engine's step, the writes; then the encoded answer and the
        stream message. ``result`` is None for a retry answered from the stored epoch."""
        with self.sessions() as s, s.begin():
            row = repo.lock_warehouse(s, warehouse_id=warehouse_id)
            if row is None:  # deleted (maybe by another replica)
                self._forget(warehouse_id)
                raise UnknownWarehouse(warehouse_id)
            eng = self._sync(s, row)
            last = row.last_epoch
            if last is not None:
                if inp.epoch == last:
                    ep = repo.get_epoch(s, warehouse_id=warehouse_id, epoch=last)
                    if ep is not None and ep.request_hash == h:
                        return eng, None, ep.response, encode(ep.response), None
                    raise EpochConflict(f"epoch {inp.epoch} was already answered for a different request body")
                if inp.epoch < last:
                    raise EpochConflict(f"epoch {inp.epoch} is older than the last answered epoch {last}")
            lt = row.last_time
            if lt is not None and inp.time <= lt:
                raise EpochConflict(f"epoch time {inp.time} does not come after the last answered epoch's time {lt}")
            if self.workers is not None:  # decided in the warehouse's worker process, committed here
                delta = self._deltas.pop(warehouse_id, None)
                result, encoded = self.workers.step(
                    eng,
                    (row.created_at, last),
                    inp,
                    explain,
                    delta if delta is not None and delta.epoch == last else None,
                )
            else:
                result = eng.step(inp, explain=explain)
                encoded = encode(result.response)
            before = {w.id: w for w in eng.state.workers}  # as stored (the committed state)
            stream = self.stream_summary(result)  # stored with the epoch: the stream's log on every replica
            repo.record_epoch(
                s,
                warehouse_id=warehouse_id,
                epoch=inp.epoch,
                time=inp.time,
                request_hash=h,
                request=body,
                response=result.response,
                summary=result.summary,
                new_orders=[order_row(r) for r in result.new_orders],
                changed_orders=[order_row(r) for r in result.changed_orders],
                workers=[worker_row(w) for w in result.state.workers if before.get(w.id) != w],
                stream_summary=stream,
            )
        wanted = self.publish is not None and (self.listeners is None or self.listeners(warehouse_id) > 0)
        message = {"type": "epoch", **result.response, "summary": stream} if wanted else None
        return eng, result, result.response, encoded, message

    @staticmethod
    def stream_summary(result: EpochOutcome) -> dict[str, Any]:
        """The ``summary`` of an epoch's stream message: the epoch's figures, the open orders, every worker after it."""
        delayed = {d["worker_id"] for d in result.response["decisions"] if d.get("delayed")}
        return {
            **result.summary,
            "open_orders": result.open_orders,
            "workers": [
                {
                    "id": w.id,
                    "kind": w.kind.value,
                    "node": w.node,
                    "battery": w.battery,
                    "load": w.load,
                    "charging": w.charging,
                    "status": w.status.value,
                    "delayed": w.id in delayed,
                }
                for w in result.state.workers
            ],
        }

    # ------------------------------------------------------------------ fleet changes
    async def change_fleet(self, warehouse_id: str, worker_id: str, spec: Mapping[str, Any] | None) -> dict[str, Any]:
        """``PUT`` (``spec``) or ``DELETE`` (None) a worker between epochs: one transaction (the warehouse row
        locked, as an epoch), then the engine swapped and the change published; returns the event with the worker."""
        if warehouse_id not in self.engines:
            await self.fresh(warehouse_id)
        async with self._lock(warehouse_id):
            eng, event = await self._off_loop(self._fleet_transaction, warehouse_id, worker_id, spec)
            self.engines[warehouse_id] = eng
            if self.workers is not None:
                self.workers.forget(warehouse_id)
        for hook in self.fleet_hooks:
            try:
                hook(warehouse_id, event)
            except Exception:  # an observer must never fail a committed change
                log.exception("fleet hook failed")
        if self.publish is not None:
            self.publish(
                warehouse_id, {"type": "fleet", "warehouse_id": warehouse_id, **event, "fleet": self.fleet_view(eng)}
            )
        return event

    def _fleet_transaction(
        self, warehouse_id: str, worker_id: str, spec: Mapping[str, Any] | None
    ) -> tuple[WarehouseEngine, dict[str, Any]]:
        with self.sessions() as s, s.begin():
            row = repo.lock_warehouse(s, warehouse_id=warehouse_id)
            if row is None:
                self._forget(warehouse_id)
                raise UnknownWarehouse(warehouse_id)
            eng = self._sync(s, row)
            change = eng.change_fleet(worker_id, spec)
            version = int(row.fleet_version) + 1
            w = change.worker
            event = repo.change_fleet(
                s,
                warehouse_id=warehouse_id,
                definition=change.config.definition,
                fleet_version=version,
                after_epoch=row.last_epoch,
                action=change.action,
                worker_id=worker_id,
                worker=change.entry,
                worker_row=None if w is None else {"kind": w.kind.value, "capacity": w.capacity, **worker_row(w)},
                position=None,
                released=[order_row(r) for r in change.released],
            )
        new = WarehouseEngine(change.config, eng.policy, change.state)
        self._versions[warehouse_id] = (row.created_at, row.last_epoch, version)
        if w is not None:
            event["worker"] = self.worker_view(new, w.id)
        return new, event

    @staticmethod
    def worker_view(eng: WarehouseEngine, worker_id: str) -> dict[str, Any]:
        """One worker as ``GET .../workers`` lists it."""
        return _fleet_entry(next(x for x in eng.state.workers if x.id == worker_id))

    def fleet_view(self, eng: WarehouseEngine) -> list[dict[str, Any]]:
        """The fleet now (``GET .../workers``)."""
        return [_fleet_entry(w) for w in eng.state.workers]

    # ------------------------------------------------------------------ reads
    def _read(self, fn: Callable[[Session], Any]) -> Any:
        with self.sessions() as s:
            return fn(s)

    async def read(self, fn: Callable[[Session], Any]) -> Any:
        return await asyncio.to_thread(self._read, fn)


def _fleet_entry(w: Worker) -> dict[str, Any]:
    """A worker as ``GET .../workers`` lists it: where it stands, its battery (AGVs), status and orders."""
    return {
        **worker_position(w),
        "battery": w.battery if w.kind.value == "agv" else None,
        "status": w.status.value,
        "onboard": [o.id for o in w.onboard],
        "pending": [o.id for o in w.pending],
    }
