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
import os
import socket
import subprocess
import sys
import tempfile
import threading
import time
from dataclasses import replace
from pathlib import Path

import httpx

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

from app.domain.params import scenario  # noqa: E402
from app.domain.warehouse import Warehouse  # noqa: E402
from sim_client.arrivals import OrderGenerator  # noqa: E402
from sim_client.fleet import generate_fleet  # noqa: E402
from sim_client.simulator import simulate_day  # noqa: E402
from sim_client.transports import make_dispatcher  # noqa: E402

KEY = "load-bench-key"


def pct(xs: list[float], q: float) -> float:
    s = sorted(xs)
    return s[min(len(s) - 1, int(round(q * (len(s) - 1))))] if s else float("nan")


def free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return int(s.getsockname()[1])


def start_server(db: Path, threads: int) -> tuple[subprocess.Popen[bytes], str]:
    port = free_port()
    env = {
        **os.environ,
        "DISPATCH_API_KEY": KEY,
        "DISPATCH_DATABASE_URL": f"sqlite:///{db}",
        "DISPATCH_LOG_LEVEL": "warning",
        "DISPATCH_DECISION_THREADS": str(threads),
    }
    proc = subprocess.Popen(
        [sys.executable, "-m", "uvicorn", "app.main:app", "--host", "127.0.0.1", "--port", str(port), "--log-level", "warning"],
        cwd=ROOT,
        env=env,
        stdout=subprocess.DEVNULL,
        stderr=subprocess.DEVNULL,
    )
    url = f"http://127.0.0.1:{port}"
    for _ in range(600):
        try:
            if httpx.get(f"{url}/readyz", timeout=1).status_code == 200:
                return proc, url
        except httpx.HTTPError:
            pass
        time.sleep(0.1)
    proc.kill()
    raise SystemExit("error: uvicorn did not become ready")


class Prober(threading.Thread):
    """Asks /healthz every ``every_s`` seconds and records each answer's latency."""

    def __init__(self, url: str, every_s: float) -> None:
        super().__init__(daemon=True)
        self.url, self.every_s = url, every_s
        self.latencies_ms: list[float] = []
        self.failures = 0
        self.stop = threading.Event()

    def run(self) -> None:
        with httpx.Client(base_url=self.url, timeout=10) as c:
            while not self.stop.is_set():
                t = time.perf_counter()
                try:
                    ok = c.get("/healthz").status_code == 200
                except httpx.HTTPError:
                    ok = False
                self.latencies_ms.append((time.perf_counter() - t) * 1000.0)
                self.failures += not ok
                self.stop.wait(self.every_s)


def window(day: list, start: int, count: int, dt: float) -> list:
    """Epochs ``start .. start + count - 1`` of a day, shifted to begin at minute 0."""
    shift = start * dt
    return [[replace(o, arrival=o.arrival - shift, deadline=o.deadline - shift) for o in epoch] for epoch in day[start : start + count]]


def run_wave(url: str, policy: str, sc, n: int, seed: int, probe_s: float, start: int, count: int) -> dict:
    """``n`` warehouses each run the seeded day's window (day ``i`` for warehouse ``i``) at once."""
    wh = Warehouse.from_scenario(sc)
    gen = OrderGenerator(sc, seed)
    days = [(window(gen.day(i), start, count, sc.epoch_minutes), generate_fleet(wh, seed, i)) for i in range(n)]
    latencies: list[list[float]] = [[] for _ in range(n)]
    errors: list[str] = []
    start = threading.Barrier(n + 1)

    def one(i: int) -> None:
        try:
            with make_dispatcher(policy, "http", url, api_key=KEY, timeout_s=120.0) as disp:
                start.wait()
                simulate_day(wh, disp, days[i][0], days[i][1], day=i)
                latencies[i] = list(disp.latencies_ms)
        except Exception as exc:  # reported, not hidden
            errors.append(f"warehouse {i}: {type(exc).__name__}: {exc}")
            start.abort()

    threads = [threading.Thread(target=one, args=(i,)) for i in range(n)]
    for t in threads:
        t.start()
    prober = Prober(url, probe_s)
    start.wait()
    t0 = time.perf_counter()
    prober.start()
    for t in threads:
        t.join()
    wall = time.perf_counter() - t0
    prober.stop.set()
    prober.join()
    if errors:
        raise SystemExit("error: " + "; ".join(errors[:3]))
    flat = [x for lat in latencies for x in lat]
    return {
        "warehouses": n,
        "epochs": len(flat),
        "wall_s": wall,
        "epochs_per_s": len(flat) / wall,
        "epoch_p50": pct(flat, 0.5),
        "epoch_p99": pct(flat, 0.99),
        "health_n": len(prober.latencies_ms),
        "health_p50": pct(prober.latencies_ms, 0.5),
        "health_p99": pct(prober.latencies_ms, 0.99),
        "health_failures": prober.failures,
    }


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--warehouses", type=int, default=20)
    ap.add_argument("--policy", default="myopic-ilp")
    ap.add_argument("--scenario", default="baseline")
    ap.add_argument("--window", default="150:48", help="START:N: the day's epochs played (default 150:48, the busy part)")
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--threads", type=int, default=4, help="DISPATCH_DECISION_THREADS of the service")
    ap.add_argument("--probe-ms", type=float, default=20.0)
    args = ap.parse_args()
    sc = scenario(args.scenario)
    start, count = (int(x) for x in args.window.split(":"))

    with tempfile.TemporaryDirectory(prefix="load-bench-") as tmp:
        proc, url = start_server(Path(tmp) / "load.db", args.threads)
        try:
            alone = run_wave(url, args.policy, sc, 1, args.seed, args.probe_ms / 1000.0, start, count)
            crowd = run_wave(url, args.policy, sc, args.warehouses, args.seed, args.probe_ms / 1000.0, start, count)
        finally:
            proc.terminate()
            proc.wait(20)

    print(
        f"policy {args.policy}, scenario {sc.name}, epochs {start}-{start + count - 1} of each day, seed {args.seed}, "
        f"{os.cpu_count()} cores shared by the service and the client threads, DISPATCH_DECISION_THREADS={args.threads}"
    )
    head = f"{'warehouses':>10} {'epochs':>7} {'wall s':>8} {'epochs/s':>9} {'epoch p50 ms':>13} {'epoch p99 ms':>13} {'healthz p50 ms':>15} {'healthz p99 ms':>15} {'probes':>7}"
    print(head)
    for r in (alone, crowd):
        print(
            f"{r['warehouses']:>10} {r['epochs']:>7} {r['wall_s']:>8.1f} {r['epochs_per_s']:>9.1f} {r['epoch_p50']:>13.1f} {r['epoch_p99']:>13.1f}"
            f" {r['health_p50']:>15.1f} {r['health_p99']:>15.1f} {r['health_n']:>7}"
        )
    print(
        f"throughput ratio {crowd['epochs_per_s'] / alone['epochs_per_s']:.2f}x, epoch p99 ratio {crowd['epoch_p99'] / alone['epoch_p99']:.2f}x; "
        f"/healthz p99 under load {crowd['health_p99']:.1f} ms (target <= 50 ms: {'met' if crowd['health_p99'] <= 50 else 'NOT met'}); "
        f"failed probes {crowd['health_failures'] + alone['health_failures']}"
    )


if __name__ == "__main__":
    main()
