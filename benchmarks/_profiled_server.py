"""``uvicorn app.main:app`` with an event-loop lag probe, for ``benchmarks/load.py --profile``.

Serves the same application as ``uvicorn app.main:app`` (settings from the ``DISPATCH_*``
environment) and runs one extra task on its event loop: every ``PERIOD_S`` it sleeps and
measures how late it wakes up (the *lag*: what any request, ``/healthz`` included, waits
before the loop runs it). Each interval's lag is split with the kernel's per-thread
counters of the loop's thread (``/proc/self/task/TID/schedstat``):

* ``loop_cpu``: the loop thread ran on a CPU (its own callbacks: parsing, routing, answering);
* ``runqueue``: the loop thread was runnable but the OS gave its core to another thread or
  process (OS scheduling: other processes, the load generator, the deciding threads);
* ``blocked``: the rest: the loop thread was neither running nor runnable, i.e. it waited on
  a lock -- in a threaded Python service, the interpreter lock (GIL) held by a deciding thread.

At exit it writes a JSON summary to the file named by ``--out``: lag percentiles, the split
for all intervals and for the slow ones (lag > ``--slow-ms``), and the CPU seconds of every
thread of the process (the loop, the deciding threads) and of its child processes.

    python benchmarks/_profiled_server.py --port 8123 --out /tmp/lag.json
"""

from __future__ import annotations

import argparse
import asyncio
import json
import os
import threading
import time
from pathlib import Path
from typing import Any

from app.stats import percentile

ROOT = Path(__file__).resolve().parents[1]

PERIOD_S = 0.005
TICK = os.sysconf("SC_CLK_TCK")


def schedstat(tid: int) -> tuple[float, float]:
    """(seconds on a CPU, seconds runnable waiting for a CPU) of thread ``tid`` of this process."""
    with open(f"/proc/self/task/{tid}/schedstat") as f:
        on, wait, _ = f.read().split()
    return int(on) / 1e9, int(wait) / 1e9


def thread_cpu() -> dict[str, float]:
    """CPU seconds of each live thread of this process, by Python thread name (or the kernel's)."""
    names = {t.native_id: t.name for t in threading.enumerate() if t.native_id is not None}
    out: dict[str, float] = {}
    for tid in os.listdir("/proc/self/task"):
        try:
            with open(f"/proc/self/task/{tid}/stat") as f:
                fields = f.read().rsplit(")", 1)[1].split()
        except OSError:
            continue
        name = names.get(int(tid), f"native-{tid}")
        name = name.rstrip("_0123456789") if name.startswith("dispatch-decide") else name
        out[name] = out.get(name, 0.0) + (int(fields[11]) + int(fields[12])) / TICK
    return out


def children_cpu() -> float:
    """CPU seconds of every descendant process still alive (decision worker processes)."""
    me = os.getpid()
    parents: dict[int, int] = {}
    cpu: dict[int, float] = {}
    for d in os.listdir("/proc"):
        if not d.isdigit():
            continue
        try:
            with open(f"/proc/{d}/stat") as f:
                fields = f.read().rsplit(")", 1)[1].split()
        except OSError:
            continue
        parents[int(d)] = int(fields[1])
        cpu[int(d)] = (int(fields[11]) + int(fields[12])) / TICK
    total = 0.0
    for pid in cpu:
        p = parents.get(pid)
        while p is not None and p not in (0, 1):
            if p == me:
                total += cpu[pid]
                break
            p = parents.get(p)
    return total


class LagProbe:
    def __init__(self, slow_ms: float) -> None:
        self.slow_s = slow_ms / 1000.0
        self.rows: list[tuple[float, float, float]] = []  # (lag, loop cpu, runqueue wait) per interval
        self.tid = threading.get_native_id()
        self.reset()

    def reset(self) -> None:
        self.rows.clear()
        self.started = time.perf_counter()
        self.base_threads, self.base_children = thread_cpu(), children_cpu()

    async def run(self) -> None:
        self.tid = threading.get_native_id()
        while True:
            t0 = time.perf_counter()
            c0, r0 = schedstat(self.tid)
            await asyncio.sleep(PERIOD_S)
            lag = max(0.0, time.perf_counter() - t0 - PERIOD_S)
            c1, r1 = schedstat(self.tid)
            self.rows.append((lag, c1 - c0, r1 - r0))

    def summary(self) -> dict[str, Any]:
        def split(rows: list[tuple[float, float, float]]) -> dict[str, float]:
            lag = sum(r[0] for r in rows)
            cpu = sum(min(r[1], r[0]) for r in rows)
            runq = sum(min(r[2], max(0.0, r[0] - min(r[1], r[0]))) for r in rows)
            return {
                "intervals": len(rows),
                "lag_s": lag,
                "loop_cpu_s": cpu,
                "runqueue_s": runq,
                "blocked_s": max(0.0, lag - cpu - runq),
            }

        lags = sorted(r[0] * 1000.0 for r in self.rows)

        return {
            "period_ms": PERIOD_S * 1000.0,
            "lag_p50_ms": percentile(lags, 0.5),
            "lag_p99_ms": percentile(lags, 0.99),
            "lag_max_ms": lags[-1] if lags else float("nan"),
            "all": split(self.rows),
            "slow": split([r for r in self.rows if r[0] > self.slow_s]),
            "slow_ms": self.slow_s * 1000.0,
            "threads_cpu_s": {k: v - self.base_threads.get(k, 0.0) for k, v in thread_cpu().items()},
            "children_cpu_s": children_cpu() - self.base_children,
            "wall_s": time.perf_counter() - self.started,
        }


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--host", default="127.0.0.1")
    ap.add_argument("--port", type=int, required=True)
    ap.add_argument("--out", help="also write the last measurement here at exit")
    ap.add_argument("--slow-ms", type=float, default=20.0)
    args = ap.parse_args()

    import uvicorn

    from app.main import app as served  # built from the DISPATCH_* environment, as uvicorn app.main:app does

    probe = LagProbe(args.slow_ms)
    task: list[asyncio.Task[None]] = []

    async def wrapped(scope: dict[str, Any], receive: Any, send: Any) -> None:
        if scope["type"] == "lifespan" and not task:
            task.append(asyncio.get_running_loop().create_task(probe.run()))
        await served(scope, receive, send)

    async def control(scope: dict[str, Any], receive: Any, send: Any) -> None:
        # POST /_probe/reset starts a new measurement (the benchmark's waves), GET /_probe returns it
        if scope["type"] == "http" and scope["path"].startswith("/_probe"):
            if scope["path"] == "/_probe/reset":
                probe.reset()
                body = b"{}"
            else:
                body = json.dumps(probe.summary()).encode()
            await send(
                {"type": "http.response.start", "status": 200, "headers": [(b"content-type", b"application/json")]}
            )
            await send({"type": "http.response.body", "body": body})
            return
        await wrapped(scope, receive, send)

    uvicorn.Server(uvicorn.Config(control, host=args.host, port=args.port, log_level="warning", lifespan="on")).run()
    if args.out:
        Path(args.out).write_text(json.dumps(probe.summary(), indent=1))


if __name__ == "__main__":
    main()
