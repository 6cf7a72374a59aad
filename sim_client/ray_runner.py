"""Replay days as Ray tasks: on a local Ray runtime (``ray.init()``) or on a cluster (an address).

The driver parses the replay's inputs once (:class:`~sim_client.spec.DaySource`: the
generated or recorded orders and the starting fleets) and puts them in Ray's object store,
so the cluster's nodes need the project installed but not the input files. It starts one
actor per CPU it may use (``--jobs`` caps them); each actor is a long-lived worker process
that builds its decision makers once (the embedded service with its value models, or the
direct policies) and then simulates whatever days it is handed, exactly as a process-pool
worker does (:func:`sim_client.replay.run_one`). Every day is simulated on its own from its
inputs, so the figures are the serial replay's, in whatever order the days finish.

``ray`` is an optional dependency (``pip install -e '.[ray]'``); without it ``--ray`` is a
one-line error.
"""

from __future__ import annotations

import contextlib
import socket
from collections.abc import Callable, Iterator
from typing import Any

from sim_client.policies import PolicyContext
from sim_client.replay import day_source, run_one
from sim_client.simulator import DayResult
from sim_client.spec import DaySource, ReplaySpec


class RayUnavailable(RuntimeError):
    """Ray is not installed or the cluster cannot be reached."""


def _ray() -> Any:
    try:
        import ray
    except ImportError:
        raise RayUnavailable("--ray needs the ray package: pip install -e '.[ray]'") from None
    return ray


class DayWorker:
    """One Ray actor: a worker process that keeps its decision makers between days (in a context of its own)."""

    def __init__(self, spec: ReplaySpec, source: DaySource) -> None:
        self.spec = spec
        self.context = PolicyContext()
        self.context.use_source(spec, source)

    def run(self, policy: str, i: int) -> tuple[str, int, DayResult]:
        return policy, i, run_one(self.spec, policy, i, context=self.context)

    def close(self) -> None:
        self.context.close()


def _check_reachable(address: str, timeout_s: float = 5.0) -> None:
    """A quick TCP check of ``HOST:PORT`` / ``ray://HOST:PORT`` (``ray.init`` retries an unreachable
    cluster for many minutes before it gives up)."""
    if address == "auto":
        return
    hostport = address.split("://", 1)[1] if "://" in address else address
    host, sep, port = hostport.rpartition(":")
    if not sep or not port.isdigit() or not host:
        raise RayUnavailable(f"--ray-address {address!r}: expected HOST:PORT, ray://HOST:PORT or auto")
    try:
        socket.create_connection((host.strip("[]"), int(port)), timeout=timeout_s).close()
    except OSError as exc:
        raise RayUnavailable(f"cannot reach Ray at {address}: {exc.strerror or exc}") from None


def connect(address: str | None = None, *, num_cpus: int | None = None) -> bool:
    """Start a local Ray runtime (``address`` None) or connect to a cluster, unless this process is
    already connected; returns True when it did (the caller shuts it down with ``ray.shutdown()``)."""
    ray = _ray()
    if ray.is_initialized():
        return False
    kwargs: dict[str, Any] = {"include_dashboard": False, "logging_level": "WARNING", "log_to_driver": False}
    if address:
        _check_reachable(address)
        kwargs["address"] = address
    else:
        kwargs["address"] = "local"  # a fresh local runtime, even if RAY_ADDRESS names a cluster
        if num_cpus is not None:
            kwargs["num_cpus"] = num_cpus
    try:
        ray.init(**kwargs)
    except Exception as exc:  # an unreachable address, a refused connection
        where = address or "a local runtime"
        raise RayUnavailable(
            f"cannot start or reach Ray at {where}: {str(exc).splitlines()[0] if str(exc) else type(exc).__name__}"
        ) from None
    return True


def shutdown() -> None:
    """Stop this process's Ray connection (and the local runtime it started)."""
    ray = _ray()
    if ray.is_initialized():
        ray.shutdown()


def run_replay_ray(
    spec: ReplaySpec,
    *,
    address: str | None = None,
    jobs: int | None = None,
    skip: Callable[[str, int], bool] | None = None,
    num_cpus: int | None = None,
) -> Iterator[tuple[str, int, DayResult]]:
    """Yield ``(policy, day index, result)`` as Ray finishes the days.

    ``address``: a cluster (``ray://HEAD:10001``, ``auto`` or ``HEAD:6379``); None starts a
    local runtime (``num_cpus`` CPUs, default all of this machine's), unless this process is
    already connected to one. ``jobs`` caps the number of day workers (default: the CPUs the
    runtime has). The runtime is shut down at the end if this call started it.
    """
    ray = _ray()
    tasks = [(p, i) for p in spec.policies for i in range(spec.days) if not (skip and skip(p, i))]
    if not tasks:
        return
    source = day_source(spec)  # parsed once, here; the workers get it from the object store
    started = connect(address, num_cpus=num_cpus)
    actors: list[Any] = []
    try:
        cpus = int(ray.cluster_resources().get("CPU", 1)) or 1
        n = max(1, min(len(tasks), cpus, jobs or cpus))
        worker = ray.remote(num_cpus=1)(DayWorker)
        src_ref = ray.put(source)
        actors = [worker.remote(spec, src_ref) for _ in range(n)]
        pending: dict[Any, Any] = {}
        queue = list(tasks)
        idle = list(actors)
        while queue or pending:
            while queue and idle:
                a = idle.pop()
                pending[a.run.remote(*queue.pop(0))] = a
            done, _ = ray.wait(list(pending), num_returns=1)
            for ref in done:
                idle.append(pending.pop(ref))
                yield ray.get(ref)
    finally:
        # stop each worker's embedded service (and remove its temporary database) before the kill;
        # a worker that is gone has nothing left to close
        with contextlib.suppress(Exception):
            ray.get([a.close.remote() for a in actors], timeout=30)
        for a in actors:
            ray.kill(a)
        if started:
            ray.shutdown()
