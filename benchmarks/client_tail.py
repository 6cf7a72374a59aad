"""Benchmark: the ``POST /epoch`` round trip a WMS client sees, NeurADP against Myopic-ILP on the same orders.

A separate client process that knows only docs/api.md (the test WMS ``tests/service/literal_wms.py``: its own
shortest paths, orders and books) drives uvicorn in a subprocess (``app.launch.ServerProcess``, decisions in
worker processes as served): per day a fresh ``grid-10x10`` warehouse per policy with the same 5 humans + 5
AGVs and the same orders (Poisson arrivals with a late-day peak), full telemetry, every answer followed
literally, and a WebSocket listener open on each warehouse's stream the whole day. The two warehouses are
posted epoch by epoch in turn (which one goes first alternates), so both see the same machine. Every round trip
is timed on the client (request sent to answer read).

Prints, per repeat (``--repeats 2``: a second pass over the same days on the same warm service), p50 / p99 /
max per policy and the NeurADP / Myopic-ILP ratios, and for the slowest epochs where the time went: the
service's epoch log (``ms``: decision and commit, ``solve_ms``: the policy's decision, ``open_orders``), the
rest of the round trip (HTTP, parsing, the hand-offs) and the first epoch of each warehouse; and the CPU seconds
of the server's processes (the HTTP process, its decision workers), a figure a busy machine does not blur.

    .venv/bin/python benchmarks/client_tail.py [--days 1] [--seed 0] [--repeats 2] [--json]
"""

from __future__ import annotations

import argparse
import json
import os
import statistics
import sys
import tempfile
import threading
import time
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import httpx

from app.launch import ServerProcess
from app.stats import percentile

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT / "tests" / "service"))
from literal_wms import LiteralWMS, OrderStream, create_warehouse, random_fleet  # noqa: E402

KEY = "bench-key"
EPOCHS = 288  # a day of 5-minute epochs
POLICIES = ("neuradp", "myopic-ilp")
SLOWEST = 5


class TimedWMS(LiteralWMS):
    """The literal WMS, timing each ``POST /epoch`` round trip (request sent to answer read), in ms."""

    def __init__(self, client: httpx.Client, warehouse_id: str) -> None:
        super().__init__(client, warehouse_id, telemetry=True)
        self.ms: list[float] = []

    def post(self, body: dict[str, Any]) -> httpx.Response:
        t0 = time.perf_counter()
        r = super().post(body)
        self.ms.append((time.perf_counter() - t0) * 1e3)
        return r


class Listener(threading.Thread):
    """A WebSocket subscriber of a warehouse's stream, counting the epoch messages until closed."""

    def __init__(self, url: str, warehouse_id: str) -> None:
        super().__init__(name=f"listen-{warehouse_id}", daemon=True)
        from websockets.sync.client import connect

        ws_url = url.replace("http://", "ws://") + f"/v1/warehouses/{warehouse_id}/stream"
        self.ws = connect(ws_url, additional_headers={"X-API-Key": KEY})
        self.epochs = 0

    def run(self) -> None:
        from websockets.exceptions import ConnectionClosed

        try:
            for raw in self.ws:
                if json.loads(raw).get("type") == "epoch":
                    self.epochs += 1
        except ConnectionClosed:
            pass

    def close(self) -> int:
        self.ws.close()
        self.join(timeout=10)
        return self.epochs


@dataclass
class Day:
    """One policy's day: the client's round trips and, per epoch, the service's own timing fields."""

    policy: str
    warehouse: str
    round_trip_ms: list[float]
    solve_ms: list[float]
    streamed: int
    log: dict[int, dict[str, Any]] = field(default_factory=dict)


def process_cpu(root: int) -> dict[str, float]:
    """CPU seconds (user + system) so far of the server process ``root`` and of its descendants (the forkserver
    and the decision workers), from /proc (Linux; empty elsewhere)."""
    tick = os.sysconf("SC_CLK_TCK")
    parent: dict[int, int] = {}
    cpu: dict[int, float] = {}
    for name in os.listdir("/proc") if os.path.isdir("/proc") else []:
        if not name.isdigit():
            continue
        try:
            with open(f"/proc/{name}/stat") as f:
                fields = f.read().rsplit(")", 1)[1].split()
        except OSError:
            continue
        parent[int(name)] = int(fields[1])
        cpu[int(name)] = (int(fields[11]) + int(fields[12])) / tick
    if root not in cpu:
        return {}

    def under(pid: int) -> bool:
        while pid in parent and pid != root:
            pid = parent[pid]
        return pid == root

    return {"http_s": cpu[root], "others_s": sum(c for pid, c in cpu.items() if pid != root and under(pid))}


def epoch_log(text: str) -> dict[tuple[str, int], dict[str, Any]]:
    """The service's epoch log lines (JSON), by (warehouse, epoch)."""
    out: dict[tuple[str, int], dict[str, Any]] = {}
    for line in text.splitlines():
        if not line.startswith("{") or '"event":"epoch"' not in line:
            continue
        rec = json.loads(line)
        out[(rec["warehouse"], int(rec["epoch"]))] = rec
    return out


def grid_shelves(client: httpx.Client) -> list[int]:
    """grid-10x10's shelf nodes as ``GET .../layout`` gives them (read from a one-worker warehouse)."""
    wid = "tail-floor"
    if client.get(f"/v1/warehouses/{wid}").status_code != 200:
        create_warehouse(client, wid, [{"id": "h0", "kind": "human", "node": 11}], "greedy")
    layout = client.get(f"/v1/warehouses/{wid}/layout").json()
    return sorted(int(n["id"]) for n in layout["nodes"] if n["kind"] == "shelf")


def run_day(
    client: httpx.Client, url: str, tag: str, day: int, seed: int, policies: list[str], listen: bool = True
) -> list[Day]:
    """One day of every policy in turn, epoch by epoch, on fresh warehouses with the same fleet and orders (and a
    stream listener on each when ``listen``)."""
    fleet = random_fleet(seed + day, grid_shelves(client))
    wmss: list[TimedWMS] = []
    streams: list[OrderStream] = []
    listeners: list[Listener | None] = []
    for policy in policies:
        wid = f"tail-{tag}-d{day}-{policy}"
        create_warehouse(client, wid, fleet, policy)
        wmss.append(TimedWMS(client, wid))
        streams.append(OrderStream(wmss[-1].floor, seed + day, EPOCHS))
        listeners.append(Listener(url, wid) if listen else None)
        if listen:
            listeners[-1].start()  # type: ignore[union-attr]
    solves: list[list[float]] = [[] for _ in policies]
    for e in range(EPOCHS):
        now = e * wmss[0].floor.epoch_minutes
        turn = list(range(len(policies)))
        if e % 2:
            turn.reverse()
        for i in turn:
            answer = wmss[i].step(e, now, streams[i].epoch(e, now, wmss[i].max_delay))
            solves[i].append(float(answer["solve"]["solve_ms"]) if answer else float("nan"))
    time.sleep(0.2)  # the last stream messages
    days = [
        Day(p, w.wid, w.ms, s, lst.close() if lst is not None else 0)
        for p, w, s, lst in zip(policies, wmss, solves, listeners, strict=True)
    ]
    for d in days:
        client.delete(f"/v1/warehouses/{d.warehouse}")
    return days


def stats(xs: list[float]) -> dict[str, float]:
    return {
        "n": len(xs),
        "p50_ms": percentile(xs, 0.5),
        "p99_ms": percentile(xs, 0.99),
        "max_ms": max(xs),
        "mean_ms": statistics.fmean(xs),
    }


def slowest(day: Day, n: int = SLOWEST) -> list[dict[str, Any]]:
    """The ``n`` slowest round trips of a day and where their time went."""
    out = []
    for e in sorted(range(len(day.round_trip_ms)), key=lambda i: -day.round_trip_ms[i])[:n]:
        rec = day.log.get(e, {})
        server = rec.get("ms")
        solve = day.solve_ms[e]
        out.append(
            {
                "epoch": e,
                "round_trip_ms": round(day.round_trip_ms[e], 2),
                "solve_ms": round(solve, 2),
                "epoch_ms": None if server is None else round(float(server), 2),
                "outside_solve_ms": None if server is None else round(float(server) - solve, 2),
                "http_ms": None if server is None else round(day.round_trip_ms[e] - float(server), 2),
                "open_orders": rec.get("open_orders"),
            }
        )
    return out


def summarise(days: list[Day], policies: list[str]) -> dict[str, Any]:
    """One repeat's figures: per policy over all its days, the ratios, the slowest epochs, the first epochs."""
    res: dict[str, Any] = {"policies": {}}
    for p in policies:
        mine = [d for d in days if d.policy == p]
        rt = [x for d in mine for x in d.round_trip_ms]
        solve = [x for d in mine for x in d.solve_ms]
        outside = [float(d.log[e]["ms"]) - d.solve_ms[e] for d in mine for e in range(len(d.solve_ms)) if e in d.log]
        res["policies"][p] = {
            "round_trip": stats(rt),
            "solve": stats(solve),
            "outside_solve": stats(outside) if outside else None,
            "first_epoch_ms": [round(d.round_trip_ms[0], 2) for d in mine],
            "streamed": [d.streamed for d in mine],
            "slowest": [s for d in mine for s in slowest(d)],
        }
    if len(policies) == 2:
        a, b = (res["policies"][p]["round_trip"] for p in policies)
        res["ratio"] = {k: a[f"{k}_ms"] / b[f"{k}_ms"] for k in ("p50", "p99", "max")}
    return res


def show(r: int, res: dict[str, Any], policies: list[str]) -> None:
    print(f"repeat {r}:")
    print(f"  {'policy':<11} {'epochs':>6} {'p50 ms':>8} {'p99 ms':>8} {'max ms':>8}   solve p50/p99   outside p50/p99")
    for p in policies:
        x = res["policies"][p]
        rt, sv, out = (
            x["round_trip"],
            x["solve"],
            x["outside_solve"] or {"p50_ms": float("nan"), "p99_ms": float("nan")},
        )
        print(
            f"  {p:<11} {rt['n']:6d} {rt['p50_ms']:8.2f} {rt['p99_ms']:8.2f} {rt['max_ms']:8.2f}"
            f"   {sv['p50_ms']:5.1f}/{sv['p99_ms']:5.1f}     {out['p50_ms']:5.1f}/{out['p99_ms']:5.1f}"
            f"   first epoch {x['first_epoch_ms']} ms, streamed {x['streamed']}"
        )
    if "ratio" in res:
        q = res["ratio"]
        print(f"  ratio {policies[0]}/{policies[1]}: p50 {q['p50']:.2f}, p99 {q['p99']:.2f}, max {q['max']:.2f}")
    for p in policies:
        print(f"  slowest {p} epochs (round trip = epoch log ms [solve + outside] + http; open orders):")
        for s in sorted(res["policies"][p]["slowest"], key=lambda s: -s["round_trip_ms"])[:SLOWEST]:
            print(
                f"    epoch {s['epoch']:3d}: {s['round_trip_ms']:7.2f} = {s['epoch_ms']} [{s['solve_ms']} + "
                f"{s['outside_solve_ms']}] + {s['http_ms']}; open {s['open_orders']}"
            )


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--days", type=int, default=1, help="days per repeat (fresh warehouses each day)")
    ap.add_argument("--seed", type=int, default=0, help="the fleet's and the orders' seed (day d: seed + d)")
    ap.add_argument("--policies", default=",".join(POLICIES), help="comma-separated (default: neuradp,myopic-ilp)")
    ap.add_argument("--repeats", type=int, default=1, help="passes over the same days on the same warm service")
    ap.add_argument("--no-stream", action="store_true", help="no WebSocket listener (what the stream costs)")
    ap.add_argument("--json", action="store_true", help="print the figures as JSON")
    a = ap.parse_args()
    policies = [p.strip() for p in a.policies.split(",") if p.strip()]
    tmp = tempfile.mkdtemp(prefix="bench-tail-")
    env = {
        **os.environ,
        "DISPATCH_DATABASE_URL": f"sqlite:///{tmp}/served.db",
        "DISPATCH_API_KEY": KEY,
        "DISPATCH_LOG_LEVEL": "info",
        "DISPATCH_LOG_FORMAT": "json",
    }
    out: dict[str, Any] = {"days": a.days, "seed": a.seed, "epochs_per_day": EPOCHS, "repeats": []}
    t0 = time.perf_counter()
    with (
        ServerProcess(env, cwd=ROOT) as server,
        httpx.Client(base_url=server.url, headers={"X-API-Key": KEY}, timeout=120) as client,
    ):
        for r in range(a.repeats):
            days = [
                d
                for day in range(a.days)
                for d in run_day(client, server.url, f"r{r}", day, a.seed, policies, not a.no_stream)
            ]
            log = epoch_log(server.log_text())
            for d in days:
                d.log = {e: rec for (w, e), rec in log.items() if w == d.warehouse}
            out["repeats"].append(summarise(days, policies))
        assert server.proc is not None
        out["server_cpu_s"] = process_cpu(server.proc.pid)
    out["wall_s"] = time.perf_counter() - t0
    if a.json:
        print(json.dumps(out, indent=2))
        return
    print(
        f"{a.days} day(s) x {EPOCHS} epochs per policy and repeat, seed {a.seed}, grid-10x10, 5 humans + 5 AGVs, "
        f"telemetry, {'no stream listener' if a.no_stream else 'a stream listener per warehouse'}; "
        f"{out['wall_s']:.0f} s"
    )
    for r, res in enumerate(out["repeats"]):
        show(r, res, policies)
    cpu, epochs = out["server_cpu_s"], a.repeats * a.days * EPOCHS * len(policies)
    if cpu:
        print(
            f"server CPU: HTTP process {cpu['http_s']:.2f} s ({cpu['http_s'] / epochs * 1e3:.2f} ms per epoch), "
            f"decision workers {cpu['others_s']:.2f} s ({cpu['others_s'] / epochs * 1e3:.2f} ms per epoch), "
            "start-up included"
        )


if __name__ == "__main__":
    main()
