"""Benchmark: many warehouses posting epochs at once against one uvicorn process.

Starts ``uvicorn app.main:app`` in a subprocess (fresh SQLite file), then runs the same
seeded simulated day on ``--warehouses`` warehouses at once (one simulator thread and one
HTTP client per warehouse, each posting its next epoch as soon as the last was answered,
with full telemetry), while a prober asks ``/healthz`` every ``--probe-ms``. The same day on
one warehouse alone is the reference. Prints one table: throughput (epochs/s), per-epoch
latency (request to answer) median and p99, and ``/healthz`` median and p99 (target: p99
<= 50 ms under load).

    .venv/bin/python benchmarks/load.py                         # 20 warehouses, myopic-ilp, epochs 150-197
    .venv/bin/python benchmarks/load.py --policy neuradp --warehouses 20 --window 150:48

The client threads run on the same machine as the service (they share its cores); the
figures say so. ``--window START:N`` plays N epochs of the day from epoch START (the busy
part by default), shifted to start at minute 0, so a run takes a minute or two.
"""

from __future__ import annotations

import argparse
import multiprocessing
import os
import signal
import sys
import tempfile
import threading
import time
from dataclasses import replace
from pathlib import Path
from typing import Any

import httpx

from app.domain.params import scenario
from app.domain.warehouse import Warehouse
from app.launch import LaunchError, ServerProcess, free_port
from app.stats import percentile
from sim_client.arrivals import OrderGenerator
from sim_client.fleet import generate_fleet
from sim_client.simulator import simulate_day
from sim_client.transports import make_dispatcher

ROOT = Path(__file__).resolve().parents[1]

KEY = "load-bench-key"


def start_server(db: Path, threads: int, mode: str | None, profile: bool) -> ServerProcess:
    """The service on a fresh SQLite file (``profile``: with the event-loop lag probe), ready to answer."""
    env = {
        **os.environ,
        "DISPATCH_API_KEY": KEY,
        "DISPATCH_DATABASE_URL": f"sqlite:///{db}",
        "DISPATCH_LOG_LEVEL": "warning",
        "DISPATCH_DECISION_THREADS": str(threads),
    }
    if mode is not None:
        env["DISPATCH_DECISION_MODE"] = mode
    port = free_port()
    argv = None
    if profile:  # the same app, with the event-loop lag probe (benchmarks/_profiled_server.py)
        argv = [sys.executable, str(ROOT / "benchmarks" / "_profiled_server.py"), "--port", str(port)]
    try:
        return ServerProcess(env, port=port, cwd=ROOT, argv=argv).start()
    except LaunchError as exc:
        raise SystemExit(f"error: {exc}") from None


def _probe(url: str, every_s: float, go: Any, stop: Any, out: Any) -> None:
    """The prober's process: wait for ``go``, then ask /healthz every ``every_s`` until ``stop``."""
    latencies: list[float] = []
    failures = 0
    go.wait()
    with httpx.Client(base_url=url, timeout=10) as c:
        while not stop.is_set():
            t = time.perf_counter()
            try:
                ok = c.get("/healthz").status_code == 200
            except httpx.HTTPError:
                ok = False
            latencies.append((time.perf_counter() - t) * 1000.0)
            failures += not ok
            stop.wait(every_s)
    out.put((latencies, failures))


class Prober:
    """Asks /healthz every ``every_s`` seconds from a process of its own and records each answer's latency.

    A process, not a thread: a thread would share the load generator's interpreter lock with
    the 20 client threads, and its latencies would measure the client's contention, not the
    service's. Started (forked) before the client threads exist; ``begin()`` starts probing.
    """

    def __init__(self, url: str, every_s: float) -> None:
        ctx = multiprocessing.get_context("fork")
        self._go, self._stop, self._out = ctx.Event(), ctx.Event(), ctx.Queue()
        self._proc = ctx.Process(target=_probe, args=(url, every_s, self._go, self._stop, self._out), daemon=True)
        self._proc.start()
        self.latencies_ms: list[float] = []
        self.failures = 0

    def begin(self) -> None:
        self._go.set()

    def finish(self) -> None:
        self._go.set()
        self._stop.set()
        self.latencies_ms, self.failures = self._out.get(timeout=60)
        self._proc.join(timeout=10)


def _hog(stop: Any) -> None:
    """A CPU-bound process (another job saturating the machine's cores) until ``stop`` is set."""
    x = 0
    while not stop.is_set():
        for _ in range(100_000):
            x += 1


class Hogs:
    """``n`` CPU-bound processes at normal priority, running while the waves run: a saturated machine
    that the benchmark sets up itself, so the figures do not depend on whatever else happens to run."""

    def __init__(self, n: int) -> None:
        ctx = multiprocessing.get_context("fork")
        self._stop = ctx.Event()
        self._procs = [ctx.Process(target=_hog, args=(self._stop,), daemon=True) for _ in range(n)]
        for p in self._procs:
            p.start()

    def close(self) -> None:
        self._stop.set()
        for p in self._procs:
            p.join(10)


def window(day: list, start: int, count: int, dt: float) -> list:
    """Epochs ``start .. start + count - 1`` of a day, shifted to begin at minute 0."""
    shift = start * dt
    return [
        [replace(o, arrival=o.arrival - shift, deadline=o.deadline - shift) for o in epoch]
        for epoch in day[start : start + count]
    ]


def tree_cpu(pid: int) -> float:
    """CPU seconds (user + system) used so far by process ``pid`` and its live descendants."""
    tick = os.sysconf("SC_CLK_TCK")
    parent: dict[int, int] = {}
    cpu: dict[int, float] = {}
    for d in os.listdir("/proc"):
        if d.isdigit():
            try:
                with open(f"/proc/{d}/stat") as f:
                    fields = f.read().rsplit(")", 1)[1].split()
            except OSError:
                continue
            parent[int(d)], cpu[int(d)] = int(fields[1]), (int(fields[11]) + int(fields[12])) / tick
    total = 0.0
    for p in cpu:
        q: int | None = p
        while q is not None and q > 1:
            if q == pid:
                total += cpu[p]
                break
            q = parent.get(q)
    return total


def run_wave(
    url: str,
    policy: str,
    sc,
    n: int,
    seed: int,
    probe_s: float,
    start: int,
    count: int,
    server_pid: int,
    client_nice: int,
    profile: bool,
) -> dict:
    """``n`` warehouses each run the seeded day's window (day ``i`` for warehouse ``i``) at once.

    ``client_nice``: each client thread lowers its own priority by that much (Linux nice is per
    thread), so the service and the prober (forked before) keep theirs."""
    wh = Warehouse.from_scenario(sc)
    gen = OrderGenerator(sc, seed)
    days = [(window(gen.day(i), start, count, sc.epoch_minutes), generate_fleet(wh, seed, i)) for i in range(n)]
    latencies: list[list[float]] = [[] for _ in range(n)]
    errors: list[str] = []
    start = threading.Barrier(n + 1)

    def one(i: int) -> None:
        if client_nice:
            os.nice(client_nice)
        try:
            with make_dispatcher(policy, "http", url, api_key=KEY, timeout_s=120.0) as disp:
                start.wait()
                simulate_day(wh, disp, days[i][0], days[i][1], day=i)
                latencies[i] = list(disp.latencies_ms)
        except Exception as exc:  # reported, not hidden
            errors.append(f"warehouse {i}: {type(exc).__name__}: {exc}")
            start.abort()

    prober = Prober(url, probe_s)  # forked before any client thread exists
    threads = [threading.Thread(target=one, args=(i,)) for i in range(n)]
    for t in threads:
        t.start()
    if profile:
        httpx.post(f"{url}/_probe/reset", timeout=10)
    start.wait()
    load0 = os.getloadavg()[0]
    t0 = time.perf_counter()
    c0, s0 = time.process_time(), tree_cpu(server_pid)
    prober.begin()
    for t in threads:
        t.join()
    wall = time.perf_counter() - t0
    client_cpu, server_cpu = time.process_time() - c0, tree_cpu(server_pid) - s0
    load1 = os.getloadavg()[0]
    prober.finish()
    lag = httpx.get(f"{url}/_probe", timeout=10).json() if profile else None
    if errors:
        raise SystemExit("error: " + "; ".join(errors[:3]))
    flat = [x for lat in latencies for x in lat]
    return {
        "warehouses": n,
        "epochs": len(flat),
        "wall_s": wall,
        "epochs_per_s": len(flat) / wall,
        "epoch_p50": percentile(flat, 0.5),
        "epoch_p99": percentile(flat, 0.99),
        "health_n": len(prober.latencies_ms),
        "health_p50": percentile(prober.latencies_ms, 0.5),
        "health_p99": percentile(prober.latencies_ms, 0.99),
        "health_failures": prober.failures,
        "client_cores": client_cpu / wall,
        "server_cores": server_cpu / wall,
        "load": (load0, load1),
        "lag": lag,
    }


def parse_args() -> argparse.Namespace:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--warehouses", type=int, default=20)
    ap.add_argument("--policy", default="myopic-ilp")
    ap.add_argument("--scenario", default="baseline")
    ap.add_argument(
        "--window", default="150:48", help="START:N: the day's epochs played (default 150:48, the busy part)"
    )
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--threads", type=int, default=4, help="DISPATCH_DECISION_THREADS of the service")
    ap.add_argument(
        "--mode",
        choices=("process", "thread"),
        help="DISPATCH_DECISION_MODE of the service (default: the service's default)",
    )
    ap.add_argument("--probe-ms", type=float, default=20.0)
    ap.add_argument(
        "--client-nice",
        type=int,
        default=0,
        metavar="N",
        help="the client threads run at nice +N (the service and the prober do not)",
    )
    ap.add_argument(
        "--profile",
        action="store_true",
        help="serve through benchmarks/_profiled_server.py and print where the event loop waited",
    )
    ap.add_argument("--only-crowd", action="store_true", help="skip the one-warehouse reference wave")
    ap.add_argument(
        "--hogs",
        type=int,
        default=0,
        metavar="N",
        help="run N CPU-bound processes (nice 0) alongside: a saturated machine",
    )
    return ap.parse_args()


def main() -> None:
    args = parse_args()
    signal.signal(signal.SIGTERM, lambda *_: sys.exit(1))  # a terminated run still stops its server and hogs
    sc = scenario(args.scenario)
    start, count = (int(x) for x in args.window.split(":"))

    with tempfile.TemporaryDirectory(prefix="load-bench-") as tmp:
        server = start_server(Path(tmp) / "load.db", args.threads, args.mode, args.profile)
        url = server.url
        assert server.proc is not None
        hogs = Hogs(args.hogs)
        try:
            common = (args.seed, args.probe_ms / 1000.0, start, count, server.proc.pid, args.client_nice, args.profile)
            waves = [] if args.only_crowd else [run_wave(url, args.policy, sc, 1, *common)]
            waves.append(run_wave(url, args.policy, sc, args.warehouses, *common))
        finally:
            hogs.close()
            server.stop()

    print(
        f"policy {args.policy}, scenario {sc.name}, epochs {start}-{start + count - 1} of each day, seed {args.seed}, "
        f"{os.cpu_count()} cores shared by the service and the client threads, "
        f"DISPATCH_DECISION_THREADS={args.threads}, "
        f"DISPATCH_DECISION_MODE={args.mode or '(default)'}, client threads at nice +{args.client_nice}, {args.hogs} "
        "CPU-bound processes alongside"
    )
    head = (
        f"{'warehouses':>10} {'epochs':>7} {'wall s':>8} {'epochs/s':>9} {'epoch p50 ms':>13} {'epoch p99 ms':>13} "
        f"{'healthz p50 ms':>15}"
        f" {'healthz p99 ms':>15} {'probes':>7} {'server cores':>13} {'client cores':>13} {'load avg':>11}"
    )
    print(head)
    for r in waves:
        print(
            f"{r['warehouses']:>10} {r['epochs']:>7} {r['wall_s']:>8.1f} {r['epochs_per_s']:>9.1f} "
            f"{r['epoch_p50']:>13.1f} {r['epoch_p99']:>13.1f}"
            f" {r['health_p50']:>15.1f} {r['health_p99']:>15.1f} {r['health_n']:>7} {r['server_cores']:>13.2f} "
            f"{r['client_cores']:>13.2f}"
            f" {r['load'][0]:>5.1f}-{r['load'][1]:<5.1f}"
        )
    crowd = waves[-1]
    ratios = ""
    if len(waves) == 2:
        alone = waves[0]
        ratios = (
            f"throughput ratio {crowd['epochs_per_s'] / alone['epochs_per_s']:.2f}x, "
            f"epoch p99 ratio {crowd['epoch_p99'] / alone['epoch_p99']:.2f}x; "
        )
    print(
        f"{ratios}/healthz p99 under load {crowd['health_p99']:.1f} ms (target <= 50 ms: "
        f"{'met' if crowd['health_p99'] <= 50 else 'NOT met'}); "
        f"failed probes {sum(r['health_failures'] for r in waves)}"
    )
    for r in waves:
        lag = r["lag"]
        if lag is None:
            continue
        print(
            f"event loop, {r['warehouses']} warehouse(s): lag p50 {lag['lag_p50_ms']:.1f} ms, p99 "
            f"{lag['lag_p99_ms']:.1f} ms, max {lag['lag_max_ms']:.1f} ms; "
            "threads' CPU s "
            f"{', '.join(f'{k} {v:.1f}' for k, v in sorted(lag['threads_cpu_s'].items()) if v >= 0.05)}; child "
            f"processes {lag['children_cpu_s']:.1f} s"
        )
        for part in ("all", "slow"):
            d = lag[part]
            if d["lag_s"] > 0:
                label = (
                    "every interval"
                    if part == "all"
                    else f"intervals late by > {lag['slow_ms']:.0f} ms ({d['intervals']})"
                )
                print(
                    f"  {label}: lag {d['lag_s']:.2f} s = loop's own CPU {100 * d['loop_cpu_s'] / d['lag_s']:.0f}%"
                    f" + waiting for a core (OS run queue) {100 * d['runqueue_s'] / d['lag_s']:.0f}%"
                    f" + blocked, not runnable (the GIL) {100 * d['blocked_s'] / d['lag_s']:.0f}%"
                )


if __name__ == "__main__":
    main()
