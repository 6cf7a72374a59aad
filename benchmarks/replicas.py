"""Benchmark: what replicas cost. One warehouse-day on one replica, two sticky, two alternating; 20 warehouses on two.

Starts a PostgreSQL server of its own (the distribution's binaries, ``tests/pg_helpers.py``) unless
``--db`` names a database, and two ``uvicorn app.main:app`` replicas A and B on it (each with its
decision worker processes, as served). A WMS client (the simulator, closed loop: it reports what its
workers did with the answers) plays a seeded day and measures each ``POST .../epoch`` round trip on
the client side, as a load balancer in front of the replicas would route it:

* ``one``: every epoch to replica A;
* ``sticky``: every epoch to A (session affinity), a stream subscriber on each replica;
* ``alternating``: epochs to A, B, A, B ... (round robin), a stream subscriber on each replica;
* ``crowd-sticky`` / ``crowd-alternating``: ``--warehouses`` warehouses at once (one client thread
  each, warehouse i on replica i % 2, or alternating), ``--window`` of the day each.

For each setup: the round trip's median and p99, the server's mean epoch (decision to commit) and
policy times (``dispatch_epoch_seconds``, ``dispatch_solve_seconds``), and the *reload's share*: the seconds the
replicas spent catching up with state the other replica committed (``dispatch_state_reload_seconds_total``
on both replicas' ``/metrics``, by kind: ``full`` or ``delta`` database reads, ``worker`` bringing the
decision process up to date; a replica's or a worker's first copy of a warehouse, ``load`` and
``worker-load``, is listed but not counted) over the client's summed round trips. Where subscribers run: how many
epochs each received, in order, exactly once (``stream``).

    .venv/bin/python benchmarks/replicas.py                       # neuradp, the whole day, 20 x 150:48
    .venv/bin/python benchmarks/replicas.py --policy myopic-ilp --epochs 96 --warehouses 0

The clients, the replicas and PostgreSQL share the machine's cores (the figures say how many).
Before each setup every replica's decision workers have loaded the policy (a warm-up warehouse).
"""

from __future__ import annotations

import argparse
import json
import os
import statistics
import threading
import time
import uuid
from dataclasses import replace
from pathlib import Path
from typing import Any

import httpx
from _common import tests_helper
from prometheus_client.parser import text_string_to_metric_families

from app.domain.params import BASELINE
from app.domain.warehouse import Warehouse
from app.launch import ServerProcess
from app.stats import percentile
from sim_client.arrivals import OrderGenerator
from sim_client.fleet import generate_fleet
from sim_client.simulator import simulate_day
from sim_client.transports import ServiceDispatcher

ROOT = Path(__file__).resolve().parents[1]
API_KEY = "replicas-bench-key"
pg_helpers = tests_helper("pg_helpers")  # the tests' throw-away PostgreSQL server


class Routed:
    """An HTTP client for the simulator's dispatcher that routes like a load balancer: ``POST .../epoch``
    to the replicas in turn (``alternate``) or always to the first; everything else to the first."""

    def __init__(self, urls: list[str], alternate: bool) -> None:
        self.clients = [httpx.Client(base_url=u, headers={"X-API-Key": API_KEY}, timeout=120.0) for u in urls]
        self.alternate = alternate
        self.turn = 0

    def post(self, path: str, **kw: Any) -> httpx.Response:
        c = self.clients[0]
        if path.endswith("/epoch") and self.alternate:
            c = self.clients[self.turn % len(self.clients)]
            self.turn += 1
        try:
            return c.post(path, **kw)
        except httpx.TransportError:
            # a kept-alive connection the server closed as it was reused (idle past uvicorn's keep-alive on a
            # saturated machine): a WMS retries, which is safe (the same epoch and body get the stored answer)
            return c.post(path, **kw)

    def delete(self, path: str, **kw: Any) -> httpx.Response:
        return self.clients[0].delete(path, **kw)

    def close(self) -> None:
        for c in self.clients:
            c.close()


class Subscriber(threading.Thread):
    """A stream client on one replica: records the epoch index of every message it receives."""

    def __init__(self, replica: ServerProcess, warehouse_id: str) -> None:
        super().__init__(daemon=True)
        self.uri = f"ws://127.0.0.1:{replica.port}/v1/warehouses/{warehouse_id}/stream?api_key={API_KEY}"
        self.epochs: list[int] = []
        self.ready = threading.Event()
        self.stop = threading.Event()
        self.error: str | None = None

    def run(self) -> None:
        from websockets.sync.client import connect

        try:
            with connect(self.uri, open_timeout=30) as ws:
                json.loads(ws.recv(timeout=30))  # hello
                self.ready.set()
                while not self.stop.is_set():
                    try:
                        msg = json.loads(ws.recv(timeout=0.2))
                    except TimeoutError:
                        continue
                    if msg.get("type") == "epoch":
                        self.epochs.append(int(msg["epoch"]))
        except Exception as exc:  # reported in the table
            self.error = f"{type(exc).__name__}: {exc}"
            self.ready.set()


def server_figures(replicas: list[ServerProcess], warehouse_ids: set[str]) -> tuple[dict[str, float], dict[str, float]]:
    """From every replica's /metrics, summed over ``warehouse_ids``: seconds of catch-up per kind, and the
    epochs' server-side seconds (``epoch``: decision to commit; ``solve``: the policy) with their count."""
    reload: dict[str, float] = {}
    server: dict[str, float] = {}
    for r in replicas:
        text = httpx.get(f"{r.url}/metrics", headers={"X-API-Key": API_KEY}, timeout=30).text
        for fam in text_string_to_metric_families(text):
            for s in fam.samples:
                if s.labels.get("warehouse") not in warehouse_ids:
                    continue
                if fam.name == "dispatch_state_reload_seconds":
                    reload[s.labels["kind"]] = reload.get(s.labels["kind"], 0.0) + s.value
                elif fam.name in ("dispatch_epoch_seconds", "dispatch_solve_seconds") and s.name.endswith(
                    ("_sum", "_count")
                ):
                    key = fam.name.split("_")[1] + s.name[s.name.rindex("_") :]
                    server[key] = server.get(key, 0.0) + s.value
    return reload, server


def window(day: list, start: int, count: int, dt: float) -> list:
    """Epochs ``start .. start + count - 1`` of a day, shifted to begin at minute 0."""
    shift = start * dt
    return [
        [replace(o, arrival=o.arrival - shift, deadline=o.deadline - shift) for o in epoch]
        for epoch in day[start : start + count]
    ]


def play(
    urls: list[str], alternate: bool, policy: str, epochs: list, fleet: list, day: int, wid_prefix: str
) -> tuple[ServiceDispatcher, list[float]]:
    wh = Warehouse.from_scenario(BASELINE)
    disp = ServiceDispatcher(Routed(urls, alternate), policy, warehouse_prefix=wid_prefix)  # type: ignore[arg-type]
    try:
        simulate_day(wh, disp, epochs, fleet, day=day)
    finally:
        disp.close()
    return disp, list(disp.latencies_ms)


def warm_up(replicas: list[ServerProcess], policy: str) -> None:
    """Two throw-away warehouses per replica, a few epochs each: every decision worker loads the policy."""
    wh = Warehouse.from_scenario(BASELINE)
    days = window(OrderGenerator(BASELINE, 99).day(0), 140, 3, BASELINE.epoch_minutes)
    for r in replicas:
        for k in range(2):
            disp = ServiceDispatcher(Routed([r.url], False), policy, warehouse_prefix=f"warm{k}")  # type: ignore[arg-type]
            simulate_day(wh, disp, days, generate_fleet(wh, 99, k), day=k)
            disp._delete(disp.warehouse_ids[-1])  # noqa: SLF001 (the dispatcher's own delete)
            disp.close()


def one_day(
    name: str,
    replicas: list[ServerProcess],
    urls: list[str],
    alternate: bool,
    subscribe: bool,
    policy: str,
    epochs: int,
    seed: int,
) -> dict[str, Any]:
    wh = Warehouse.from_scenario(BASELINE)
    day = OrderGenerator(BASELINE, seed).day(0)[:epochs]
    fleet = generate_fleet(wh, seed, 0)
    prefix = f"{name}-{uuid.uuid4().hex[:6]}"
    # the dispatcher creates its warehouse on its first epoch: create it ahead, under the id it will use,
    # so the subscribers are connected before epoch 0
    subs: list[Subscriber] = []
    disp = ServiceDispatcher(Routed(urls, alternate), policy, warehouse_prefix=prefix)  # type: ignore[arg-type]
    if subscribe:
        real_start = disp._start_day  # noqa: SLF001

        def start_then_subscribe(state: Any) -> None:
            real_start(state)
            for r in replicas:
                s = Subscriber(r, disp.warehouse_id or "")
                s.start()
                s.ready.wait(30)
                subs.append(s)

        disp._start_day = start_then_subscribe  # type: ignore[method-assign]  # noqa: SLF001
    t0 = time.perf_counter()
    try:
        res = simulate_day(wh, disp, day, fleet, day=0)
    finally:
        disp.close()
    wall = time.perf_counter() - t0
    lat = list(disp.latencies_ms)
    wids = set(disp.warehouse_ids)
    reload, server = server_figures(replicas, wids)
    time.sleep(1.0)
    for s in subs:
        s.stop.set()
        s.join(10)
    want = list(range(len(day)))
    stream = [
        ("ok" if s.epochs == want else f"{len(set(s.epochs))}/{len(want)}" + (f" {s.error}" if s.error else ""))
        for s in subs
    ]
    return {
        "setup": name,
        "epochs": len(lat),
        "accepted": res.accepted,
        "lat": lat,
        "wall_s": wall,
        "reload": reload,
        "server": server,
        "stream": stream,
    }


def crowd(
    name: str, replicas: list[ServerProcess], alternate: bool, policy: str, n: int, start: int, count: int, seed: int
) -> dict[str, Any]:
    wh = Warehouse.from_scenario(BASELINE)
    gen = OrderGenerator(BASELINE, seed)
    days = [(window(gen.day(i), start, count, BASELINE.epoch_minutes), generate_fleet(wh, seed, i)) for i in range(n)]
    urls = [r.url for r in replicas]
    results: list[tuple[ServiceDispatcher, list[float]] | None] = [None] * n
    errors: list[str] = []
    barrier = threading.Barrier(n + 1)

    def one(i: int) -> None:
        order = urls if alternate else [urls[i % 2]]
        if alternate and i % 2:  # half the warehouses start on B
            order = [urls[1], urls[0]]
        barrier.wait()
        try:
            results[i] = play(order, alternate, policy, days[i][0], days[i][1], i, f"{name}{i}")
        except Exception as exc:
            errors.append(f"warehouse {i}: {type(exc).__name__}: {exc}")

    threads = [threading.Thread(target=one, args=(i,)) for i in range(n)]
    for t in threads:
        t.start()
    barrier.wait()
    t0 = time.perf_counter()
    for t in threads:
        t.join()
    wall = time.perf_counter() - t0
    if errors:
        raise SystemExit("error: " + "; ".join(errors[:3]))
    lat = [x for r in results if r for x in r[1]]
    wids = {w for r in results if r for w in r[0].warehouse_ids}
    reload, server = server_figures(replicas, wids)
    return {
        "setup": name,
        "epochs": len(lat),
        "accepted": None,
        "lat": lat,
        "wall_s": wall,
        "reload": reload,
        "server": server,
        "stream": [],
    }


def row(r: dict[str, Any]) -> str:
    lat = r["lat"]
    total_s = sum(lat) / 1000.0
    rel = r["reload"]
    kinds = ", ".join(f"{k} {100 * v / total_s:.1f}%" for k, v in sorted(rel.items()) if v > 0) or "-"
    # first loads (a replica's or a worker's first copy of a warehouse) happen once per process: listed, not counted
    share = 100 * sum(v for k, v in rel.items() if not k.endswith("load")) / total_s if total_s else 0.0
    stream = " / ".join(r["stream"]) if r["stream"] else "-"
    sv = r["server"]
    server = " / ".join(
        f"{1000 * sv[f'{k}_sum'] / sv[f'{k}_count']:.1f}" if sv.get(f"{k}_count") else "-" for k in ("epoch", "solve")
    )
    return (
        f"| {r['setup']} | {r['epochs']} | {statistics.median(lat):.1f} | {percentile(lat, 0.99):.1f} | "
        f"{statistics.fmean(lat):.1f} "
        f"| {server} | {share:.1f}% ({kinds}) | {r['wall_s']:.1f} | {stream} |"
    )


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--policy", default="neuradp")
    ap.add_argument("--epochs", type=int, default=288, help="epochs of the one-warehouse day (default: the whole day)")
    ap.add_argument("--warehouses", type=int, default=20, help="warehouses of the crowd setups (0: skip them)")
    ap.add_argument(
        "--window",
        default="150:48",
        help="START:N: the epochs each crowd warehouse plays (default 150:48, the busy part)",
    )
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--db", help="a PostgreSQL SQLAlchemy URL to use (default: a server of this benchmark's own)")
    ap.add_argument("--setups", default="one,sticky,alternating", help="one-warehouse setups to run (comma-separated)")
    args = ap.parse_args()
    server = None
    url = args.db
    if url is None:
        bindir, reason = pg_helpers.find_bindir()
        if bindir is None:
            raise SystemExit(f"error: {reason} (or pass --db)")
        server = pg_helpers.PgServer(bindir).start()
        url = server.url("replicas_bench")
    tmp = Path(os.environ.get("TMPDIR", "/tmp"))
    env = {**os.environ, "DISPATCH_DATABASE_URL": url, "DISPATCH_API_KEY": API_KEY, "DISPATCH_LOG_LEVEL": "warning"}
    replicas = [ServerProcess(env, cwd=ROOT, log=tmp / f"replicas-bench-{n}.log") for n in ("a", "b")]
    out: list[dict[str, Any]] = []
    try:
        for r in replicas:
            r.launch()
        for r in replicas:
            r.wait_ready(120)
        warm_up(replicas, args.policy)
        a, b = replicas
        for name in args.setups.split(","):
            if name == "one":
                out.append(one_day("one", replicas, [a.url], False, False, args.policy, args.epochs, args.seed))
            elif name == "sticky":
                out.append(
                    one_day("sticky", replicas, [a.url, b.url], False, True, args.policy, args.epochs, args.seed)
                )
            elif name == "alternating":
                out.append(
                    one_day("alternating", replicas, [a.url, b.url], True, True, args.policy, args.epochs, args.seed)
                )
            else:
                raise SystemExit(f"error: unknown setup {name!r} (one, sticky, alternating)")
            print(row(out[-1]), flush=True)
        if args.warehouses:
            start, count = (int(x) for x in args.window.split(":"))
            for alternate in (False, True):
                name = "crowd-alternating" if alternate else "crowd-sticky"
                out.append(crowd(name, replicas, alternate, args.policy, args.warehouses, start, count, args.seed))
                print(row(out[-1]), flush=True)
    finally:
        for r in replicas:
            r.terminate()
        for r in replicas:
            r.stop()
        if server is not None:
            server.stop()
    print()
    print(
        f"{args.policy}, seed {args.seed}, {os.cpu_count()} cores shared by the client, both replicas and PostgreSQL; "
        f"load average {os.getloadavg()[0]:.1f}"
    )
    print(
        "| setup | epochs | p50 ms | p99 ms | mean ms | server mean ms (epoch / solve) | reload share (by kind) | "
        "wall s | stream (subscriber on A / on B) |"
    )
    print("|---|---|---|---|---|---|---|---|---|")
    for r in out:
        print(row(r))


if __name__ == "__main__":
    main()
