"""Warming up a deciding process before its first epoch, so that epoch costs what any other does.

A process that decides pays once for things no later epoch pays again: loading the value model
(``torch.load``), torch's first forward pass, CP-SAT's first model and search, the first use of
the engine's code paths (numpy dispatch, lazily built tables). Measured from a WMS client
(``benchmarks/client_tail.py``), a fresh service's first NeurADP epoch took 65-101 ms where the
day's median is 15-18 ms, its first Myopic-ILP epoch 40-53 ms against 12-15 (load 0.4-3).

:func:`warm_provider` pays those costs up front: for each ILP policy it builds the policy the
way a ``grid-10x10`` warehouse that names no model gets it (``PolicyProvider.get`` with
``model_for``: the same pooled instance, so its model is loaded once) and answers one synthetic
epoch with it through a :class:`~app.engine.core.WarehouseEngine` (enumeration, the value
network, the ILP, the answer's encoding). Nothing of that epoch is kept but the policy: the
policies hold no state between decisions (each search empties its thread's CP-SAT model, writes the
epoch's model and runs with a fixed seed; the network is evaluated in eval mode), so every later
answer is the same as without the warm-up. The warm-up's warehouse stays referenced, so the object
id a policy remembers as checked (``NeurADPPolicy.check``) is never reused by another warehouse.
A policy that cannot be built here (no model file in the model folder, a model for another floor)
is skipped: its first warehouse reports the problem as before.

The decision worker processes call it for both ILP policies when they start (app.engine.workers),
before they answer their first call (``/readyz`` says ``starting`` until then; torch is already
imported by their forkserver). A served service deciding in threads warms up at start-up the ILP
policies of the warehouses it restored (a fresh one imports no torch for a warehouse it may never get).
"""

from __future__ import annotations

import logging
import time
from typing import Any

from app.engine.config import WarehouseConfig, build_config
from app.engine.core import EngineState, EpochInput, OrderIn, WarehouseEngine
from app.engine.errors import InputError
from app.engine.wire import encode

log = logging.getLogger("dispatch.warmup")

#: the policies whose first epoch pays for torch and CP-SAT
POLICIES = ("myopic-ilp", "neuradp")
#: the paper's floor and fleet (5 humans, 5 AGVs) and an epoch with a few orders, some of them batchable
FLEET = [{"id": f"h{i}", "kind": "human", "node": n} for i, n in enumerate((11, 15, 33, 57, 82))] + [
    {"id": f"a{i}", "kind": "agv", "node": n, "battery": b}
    for i, n, b in zip(range(5), (13, 37, 51, 66, 88), (90, 60, 35, 80, 50), strict=True)
]
ORDERS = (12, 14, 23, 36, 44, 47, 62, 74)

#: the warm-up warehouses, kept alive for the process's life (see the module's docstring)
_KEPT: list[WarehouseEngine] = []


def warm_config(policy: str) -> WarehouseConfig:
    """A ``grid-10x10`` warehouse with the paper's fleet, decided by ``policy``."""
    return build_config({"id": f"warmup-{policy}", "layout": "grid-10x10", "fleet": FLEET, "policy": {"name": policy}})


def warm_epoch() -> EpochInput:
    """One epoch at minute 60 with a few orders (one of them for humans only)."""
    orders = tuple(OrderIn(f"warm{i}", node, human_only=(i == 0)) for i, node in enumerate(ORDERS))
    return EpochInput(epoch=12, time=60.0, orders=orders)


def warm_provider(provider: Any, policies: tuple[str, ...] = POLICIES) -> dict[str, float]:
    """Build each ILP policy of ``policies`` in ``provider`` (an :class:`~app.engine.provider.PolicyProvider`) as a
    ``grid-10x10`` warehouse gets it and answer one synthetic epoch with it; returns the ms each took."""
    took: dict[str, float] = {}
    for name in (p for p in policies if p in POLICIES):
        t0 = time.perf_counter()
        try:
            cfg = warm_config(name)
            box = provider.get(cfg.policy, provider.model_for(cfg), cfg.time_limit_s)
            with box.lock:
                box.policy.check(cfg.warehouse)
            eng = WarehouseEngine(cfg, box, EngineState(cfg.fleet, {}))
            encode(eng.step(warm_epoch()).response)
        except (InputError, ValueError, OSError) as exc:  # no model here, or one for another floor
            log.info("warm-up of %s skipped: %s", name, exc)
            continue
        except Exception:  # a warm-up never stops a process from deciding: its first epoch just pays as before
            log.warning("warm-up of %s failed", name, exc_info=True)
            continue
        _KEPT.append(eng)
        took[name] = (time.perf_counter() - t0) * 1e3
    log.debug("warm-up done: %s", {k: round(v, 1) for k, v in took.items()})
    return took
