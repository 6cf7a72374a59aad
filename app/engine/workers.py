"""Deciding epochs in worker processes: the service's event loop never waits for the interpreter lock.

A threaded service decides in the HTTP process: the policy's Python (enumeration, scoring,
model building) holds the GIL, and the event loop waits for it (``benchmarks/load.py
--profile`` measures how long). :class:`DecisionWorkers` runs the engine's ``step`` in
``DISPATCH_DECISION_PROCESSES`` worker processes instead; the parent keeps HTTP, the database
transaction (row lock, idempotency, writes, commit) and the order of epochs.

* **Sticky**: a warehouse is decided by one worker (the one with the fewest warehouses when it
  is first seen), so its engine (the layout's shortest paths, the feature caches) and the
  loaded policy (the NeurADP value model) stay warm in that process.
* **Small messages**: the worker keeps the warehouse's state after each step, keyed by its
  version ``(created_at, last_epoch)``; a call sends the epoch input and the version the parent
  holds, and the worker answers the step's *delta* (new and changed orders, the planned
  workers, the answer already JSON-encoded). A worker that lacks the configuration or that
  version's state says so, is sent it (``_install``) and steps (a new or restarted worker, a
  state another replica committed, a step whose commit failed). When the parent caught up with
  another replica's epochs by a delta (app.engine.sync), the delta goes with the step and a
  worker holding the epoch it starts from applies it instead. A warehouse created here is sent to
  its worker at once (``adopt``), so its first epoch needs no such exchange.
* **Nothing lost on a crash**: the worker computes, the parent commits. A worker that dies
  mid-step (killed, out of memory) loses only a computation: the step is redone in a fresh
  worker from the parent's state; should that one die too, the epoch is answered by the
  engine's greedy fallback, flagged (``fallback_reason`` names the crash) -- never a 5xx.
* **Priority**: workers run ``DISPATCH_DECISION_NICE`` steps below the HTTP process, so on a
  busy machine the process answering requests gets a core first.

Workers are started in the background when the service starts (``warm``; a worker that died
is started again by the next epoch it gets), from a ``forkserver`` that has imported the
engine once; each warms up its ILP policies and freezes what it built out of the cyclic collector
before its first call (app.engine.warmup), and they are shut down with the service
(:meth:`DecisionWorkers.close`).
"""

from __future__ import annotations

import contextlib
import gc
import logging
import multiprocessing
import os
import signal
import threading
import time
from collections.abc import Mapping
from concurrent.futures import ProcessPoolExecutor
from concurrent.futures.process import BrokenProcessPool
from dataclasses import dataclass
from typing import Any

from app.engine.config import build_config
from app.engine.core import EngineState, EpochInput, EpochOutcome, OrderRecord, PolicyBox, WarehouseEngine
from app.engine.provider import PolicyProvider
from app.engine.sync import Delta
from app.engine.warmup import warm_provider
from app.engine.wire import encode
from app.policies.base import Decision, EpochState

log = logging.getLogger("dispatch.workers")

Version = tuple[Any, int | None]  # (created_at, last_epoch) of the committed state a step starts from

# imported once by the forkserver, so a worker (forked from it) starts in milliseconds; torch for NeurADP
_PRELOAD = [
    "app.engine.core",
    "app.engine.config",
    "app.engine.workers",
    "app.policies.registry",
    "app.policies.myopic",
    "app.policies.neuradp.policy",
]


# ---------------------------------------------------------------------- messages
@dataclass(frozen=True)
class Need:
    """The worker cannot step yet: it lacks the warehouse's configuration or the state of this version."""

    config: bool
    state: bool


@dataclass(frozen=True)
class StepDelta:
    """A step's result without the unchanged orders: the parent rebuilds the state from its own."""

    workers: tuple[Any, ...]
    response: dict[str, Any]
    encoded: bytes
    new_orders: list[OrderRecord]
    changed_orders: list[OrderRecord]
    summary: dict[str, Any]
    #: seconds the worker spent applying a :class:`~app.engine.sync.Delta` before the step (None: none was applied)
    caught_up_s: float | None = None

    def result(self, before: EngineState, inp: EpochInput) -> EpochOutcome:
        """The full :class:`EpochOutcome`: ``before``'s orders updated with the new and changed ones."""
        orders = dict(before.orders)
        for r in self.new_orders:
            orders[r.order.id] = r
        for r in self.changed_orders:
            orders[r.order.id] = r
        state = EngineState(self.workers, orders, int(inp.epoch), float(inp.time))
        return EpochOutcome(state, self.response, self.new_orders, self.changed_orders, self.summary)


# ---------------------------------------------------------------------- the worker process
class _Held:
    """One warehouse in a worker: its engine and the states it may step from (by last epoch)."""

    def __init__(self, created_at: Any, engine: WarehouseEngine) -> None:
        self.created_at = created_at
        self.engine = engine
        self.states: dict[int | None, EngineState] = {}


_HELD: dict[str, _Held] = {}
_PROVIDER: PolicyProvider | None = None


def _started(pid: int) -> str | None:
    """The start time of process ``pid`` (None when it is gone or a zombie): a pid and its start time name one
    process."""
    try:
        with open(f"/proc/{pid}/stat") as f:
            fields = f.read().rsplit(")", 1)[1].split()
    except OSError:
        return None
    return None if fields[0] == "Z" else fields[19]


def _orphan_watch(service: int, started: str | None) -> None:
    """Exit when the service process is gone (SIGKILLed: no shutdown ran), so no orphan keeps a model in memory.

    The forkserver cannot tell: every worker holds its liveness pipe, so it outlives a killed service
    as long as the workers do; once they exit, it exits too."""
    while _started(service) == started:
        time.sleep(0.5)
    os._exit(0)


def _init(settings: Any, nice: int, service: int) -> None:
    """The worker's start: its priority, its own policy provider (one instance per policy, warmed up and then
    frozen out of the cyclic collector), and its exit with the service (Ctrl-C is the service's to handle; a
    dead service ends the worker)."""
    global _PROVIDER
    signal.signal(signal.SIGINT, signal.SIG_IGN)
    started = _started(service)
    if started is None and os.path.exists(f"/proc/{os.getpid()}/stat"):
        os._exit(0)  # the service died while this worker was starting (before it could be watched): nobody to serve
    if (
        started is not None
    ):  # Linux (/proc): watched; elsewhere the pool's own pipes end the worker with a clean shutdown
        threading.Thread(target=_orphan_watch, args=(service, started), name="orphan-watch", daemon=True).start()
    if nice:
        with contextlib.suppress(OSError):  # lowering one's own priority is always allowed on Linux
            os.nice(nice)
    _PROVIDER = PolicyProvider(settings)
    warm_provider(_PROVIDER)  # its first epoch costs what any other does (app.engine.warmup)
    gc.collect()
    gc.freeze()  # what it built (model, engines, imports) lives as long as it: out of the collector's scans


def _provider() -> PolicyProvider:
    if _PROVIDER is None:  # pragma: no cover - _init runs first in every worker
        raise RuntimeError("decision worker: not initialised")
    return _PROVIDER


def _install(warehouse_id: str, version: Version, definition: Mapping[str, Any] | None, state: EngineState) -> None:
    """In the worker: take the warehouse's configuration (when sent) and the committed state of ``version``."""
    created_at, last_epoch = version
    held = _HELD.get(warehouse_id)
    if held is None or held.created_at != created_at:
        if definition is None:  # pragma: no cover - the parent sends it whenever the worker said it lacks it
            raise RuntimeError(f"decision worker: no configuration for warehouse {warehouse_id}")
        cfg = build_config(definition)
        provider = _provider()
        box = provider.get(cfg.policy, provider.model_for(cfg), cfg.time_limit_s)  # the model the service picks
        held = _HELD[warehouse_id] = _Held(created_at, WarehouseEngine(cfg, box))
    held.states = {last_epoch: state}


def _step(
    warehouse_id: str, version: Version, inp: EpochInput, explain: bool, delta: Delta | None = None
) -> Need | StepDelta:
    """In the worker: step the warehouse from the state of ``version`` (the parent's committed state); ``delta``
    brings the state the worker holds from its last step to that version (another replica answered since)."""
    created_at, last_epoch = version
    held = _HELD.get(warehouse_id)
    if held is None or held.created_at != created_at:
        return Need(config=True, state=True)
    base = held.states.get(last_epoch)
    caught_up_s = None
    if base is None and delta is not None and delta.epoch == last_epoch and delta.since in held.states:
        t0 = time.perf_counter()
        base = delta.apply(held.states[delta.since])
        caught_up_s = time.perf_counter() - t0
    if base is None:
        return Need(config=False, state=True)
    eng = held.engine
    eng.state = base
    result = eng.step(inp, explain=explain)
    # keep the base (the parent's commit may fail) and the result (the next epoch's base once committed)
    held.states = {last_epoch: base, int(inp.epoch): result.state}
    return StepDelta(
        result.state.workers,
        result.response,
        encode(result.response),
        result.new_orders,
        result.changed_orders,
        result.summary,
        caught_up_s,
    )


def _forget(warehouse_id: str) -> None:
    _HELD.pop(warehouse_id, None)


def _ping() -> int:
    return os.getpid()


# ---------------------------------------------------------------------- the parent's side
class WorkerCrashed(RuntimeError):
    """A decision worker process died while it stepped an epoch."""


class _Crashed(PolicyBox):
    """The policy of an epoch whose worker died twice: deciding raises, so the engine answers greedily, flagged."""

    def __init__(self, box: PolicyBox, reason: str) -> None:
        super().__init__(box.policy, box.model_version)
        self.reason = reason

    def decide(self, state: EpochState) -> Decision:
        raise WorkerCrashed(self.reason)


class DecisionWorkers:
    """``size`` sticky decision processes (one epoch at a time each), started on first use."""

    def __init__(self, settings: Any, size: int, nice: int = 0, reloads: Any = None) -> None:
        self.settings = settings.model_copy(update={"decision_threads": 1})
        #: where the seconds spent bringing a worker up to date are counted (app.engine.sync.ReloadStats)
        self.reloads = reloads
        self.size = max(1, size)
        self.nice = max(0, nice)
        ctx = multiprocessing.get_context("forkserver")
        ctx.set_forkserver_preload(_PRELOAD)
        self._ctx = ctx
        self._pools: list[ProcessPoolExecutor | None] = [None] * self.size
        self._home: dict[str, int] = {}
        self._lock = threading.Lock()
        self._closed = False
        self.restarts = 0
        #: set once :meth:`warm` has started every worker (or given up)
        self.ready = threading.Event()

    def _pool(self, i: int) -> ProcessPoolExecutor:
        with self._lock:
            if self._closed:
                raise RuntimeError("the decision workers are shut down")
            pool = self._pools[i]
            if pool is None:
                pool = self._pools[i] = ProcessPoolExecutor(
                    1, mp_context=self._ctx, initializer=_init, initargs=(self.settings, self.nice, os.getpid())
                )
            return pool

    def _replace(self, i: int, broken: ProcessPoolExecutor) -> None:
        with self._lock:
            if self._pools[i] is broken:
                self._pools[i] = None
                self.restarts += 1
        broken.shutdown(wait=False, cancel_futures=True)

    def home(self, warehouse_id: str) -> int:
        """The worker deciding ``warehouse_id`` (assigned to the least busy one when first seen)."""
        with self._lock:
            i = self._home.get(warehouse_id)
            if i is None:
                counts = [0] * self.size
                for j in self._home.values():
                    counts[j] += 1
                i = self._home[warehouse_id] = min(range(self.size), key=lambda j: (counts[j], j))
            return i

    def warm(self) -> None:
        """Start every worker and wait until each answers (the service's start-up, in a thread; ``/readyz``
        says ``starting`` until then), so the first epochs do not wait for a worker to start. A worker that
        cannot start is logged; its first epoch tries again."""
        try:
            futures = [self._pool(i).submit(_ping) for i in range(self.size)]
            for f in futures:
                f.result()
        except (BrokenProcessPool, RuntimeError, OSError) as exc:  # shut down meanwhile, or a worker that cannot start
            if not self._closed:
                log.error("decision workers did not start: %s", exc)
        finally:
            self.ready.set()

    def pids(self) -> list[int]:
        """Process ids of the workers running now (started ones only)."""
        out: list[int] = []
        for pool in list(self._pools):
            procs = getattr(pool, "_processes", None) or {}
            out.extend(int(p) for p in procs)
        return out

    def _call(self, i: int, fn: Any, *args: Any) -> Any:
        pool = self._pool(i)
        try:
            return pool.submit(fn, *args).result()
        except BrokenProcessPool:
            self._replace(i, pool)
            raise

    def step(
        self, eng: WarehouseEngine, version: Version, inp: EpochInput, explain: bool, delta: Delta | None = None
    ) -> tuple[EpochOutcome, bytes]:
        """``eng.step(inp)`` decided in the warehouse's worker; returns the result and the encoded answer.

        ``delta``: how the parent's copy caught up to ``version`` since its last epoch (sent along, so a
        worker holding that epoch catches up without the whole state). Blocks the calling thread (a
        thread of the service's pool), not the event loop. A bad input raises the engine's
        ``InputError`` as a threaded step would."""
        wid = eng.config.id
        i = self.home(wid)
        definition = eng.config.definition
        crashes: list[str] = []
        for _attempt in range(2):
            try:
                out = self._call(i, _step, wid, version, inp, explain, delta)
                if isinstance(out, StepDelta) and out.caught_up_s is not None and self.reloads is not None:
                    self.reloads.add(wid, "worker-delta", out.caught_up_s)
                if isinstance(out, Need):  # a new or restarted worker, or a state another replica committed
                    t0 = time.perf_counter()
                    self._call(i, _install, wid, version, definition if out.config else None, eng.state)
                    if self.reloads is not None:
                        self.reloads.add(wid, "worker-load" if out.config else "worker", time.perf_counter() - t0)
                    out = self._call(i, _step, wid, version, inp, explain)
                if isinstance(out, Need):  # pragma: no cover - the worker was just given what it lacked
                    raise RuntimeError(f"decision worker still lacks {out}")
                return out.result(eng.state, inp), out.encoded
            except BrokenProcessPool as exc:
                crashes.append(str(exc) or type(exc).__name__)
                log.error(
                    "decision worker %d died while stepping warehouse %s epoch %d; %s",
                    i,
                    wid,
                    inp.epoch,
                    "redoing it" if len(crashes) == 1 else "answering greedily",
                )
            reason = f"the decision worker process died twice while deciding this epoch ({crashes[-1]})"
        result = WarehouseEngine(eng.config, _Crashed(eng.policy, reason), eng.state).step(inp, explain=explain)
        return result, encode(result.response)

    def adopt(self, eng: WarehouseEngine, version: Version) -> None:
        """Send a new warehouse (its configuration and committed state of ``version``) to its worker now, without
        waiting, so its first epoch is stepped at once instead of after a round trip asking for it (best effort:
        a worker that did not take it asks at that epoch, as always)."""
        wid = eng.config.id
        i = self.home(wid)
        with contextlib.suppress(BrokenProcessPool, RuntimeError, OSError):
            self._pool(i).submit(_install, wid, version, eng.config.definition, eng.state)

    def forget(self, warehouse_id: str) -> None:
        """Drop a deleted warehouse from its worker (best effort)."""
        with self._lock:
            i = self._home.pop(warehouse_id, None)
            pool = None if i is None or self._closed else self._pools[i]
        if pool is not None:
            with contextlib.suppress(BrokenProcessPool, RuntimeError):
                pool.submit(_forget, warehouse_id)

    def close(self) -> None:
        """Stop every worker (waits for the step in progress, cancels queued ones)."""
        with self._lock:
            self._closed = True
            pools, self._pools = self._pools, [None] * self.size
        for pool in pools:
            if pool is not None:
                pool.shutdown(wait=True, cancel_futures=True)
