"""Starting fleets: generated (seeded) or read from a JSON file."""

from __future__ import annotations

import json
import math
from pathlib import Path
from typing import Any

import numpy as np

from app.domain.model import Worker, WorkerKind
from app.domain.warehouse import Warehouse


class FleetError(ValueError):
    """A fleet file that cannot be used."""


def generate_fleet(wh: Warehouse, seed: int, day: int) -> list[Worker]:
    """Humans ``h0..``, then AGVs ``a0..``: each on a uniformly random shelf node; an AGV's
    battery is a uniform integer between the charge it needs to reach its nearest charger and 100."""
    sc = wh.scenario
    rng = np.random.default_rng([seed, day, 7])
    shelves = wh.layout.shelf_nodes
    out: list[Worker] = []
    for i in range(sc.humans):
        out.append(Worker(f"h{i}", WorkerKind.HUMAN, sc.human_capacity, int(rng.choice(shelves))))
    for i in range(sc.agvs):
        node = int(rng.choice(shelves))
        low = min(100, math.ceil(wh.battery_to_charger(node)))
        out.append(Worker(f"a{i}", WorkerKind.AGV, sc.agv_capacity, node, battery=float(rng.integers(low, 101))))
    return out


_KINDS = {"human": WorkerKind.HUMAN, "agv": WorkerKind.AGV, "robot": WorkerKind.AGV}


MAX_CAPACITY = 5


def _worker_from(raw: Any, wh: Warehouse, where: str) -> Worker:
    if not isinstance(raw, dict):
        raise FleetError(f"{where}: a worker must be an object, got {type(raw).__name__}")
    try:
        kind = _KINDS[str(raw.get("kind", raw.get("type"))).lower()]
    except KeyError:
        raise FleetError(
            f"{where}: kind must be human or agv/robot, got {raw.get('kind', raw.get('type'))!r}"
        ) from None
    try:
        node = int(raw.get("node", raw.get("start_node")))  # type: ignore[arg-type]
        cap = int(raw.get("capacity", wh.capacity(kind)))
        battery = float(raw.get("battery", 100.0))
        wid = str(raw["id"])
    except (TypeError, ValueError, KeyError) as exc:
        raise FleetError(f"{where}: malformed worker ({exc})") from None
    if not 0 <= node < wh.layout.n:
        raise FleetError(f"{where}: worker {wid} starts at unknown node {node}")
    if not 1 <= cap <= MAX_CAPACITY:
        raise FleetError(f"{where}: worker {wid} has capacity {cap}, outside 1..{MAX_CAPACITY}")
    if not 0.0 <= battery <= 100.0:
        raise FleetError(f"{where}: worker {wid} has battery {battery} outside 0..100")
    if kind is WorkerKind.HUMAN:
        battery = 100.0
    elif not wh.layout.chargers:
        raise FleetError(f"{where}: worker {wid} is an AGV but the layout has no charger")
    elif battery + 1e-9 < wh.battery_to_charger(node):
        raise FleetError(
            f"{where}: AGV {wid} at node {node} has battery {battery:g} %, below the "
            f"{wh.battery_to_charger(node):g} % it needs to reach a charger"
        )
    return Worker(wid, kind, cap, node, battery=battery)


def load_fleets(path: str | Path, wh: Warehouse) -> list[list[Worker]]:
    """Read a fleet file: ``{"days": [{"day": d, "workers": [...]}, ...]}`` or one ``{"workers": [...]}``.

    Worker fields: ``id``, ``kind`` (or ``type``: human, agv or robot), ``node`` (or
    ``start_node``), ``capacity``, ``battery``. Day ``i`` of a replay uses entry ``i mod len``.
    """
    p = Path(path)
    try:
        data = json.loads(p.read_text())
    except OSError as exc:
        raise FleetError(f"fleet file {p}: cannot be read ({exc.strerror})") from None
    except json.JSONDecodeError as exc:
        raise FleetError(f"fleet file {p}: not valid JSON ({exc.msg} at line {exc.lineno})") from None
    days = data.get("days") if isinstance(data, dict) else None
    if days is None:
        if isinstance(data, dict) and "workers" in data:
            days = [data]
        else:
            raise FleetError(f"fleet file {p}: expected an object with 'days' or 'workers'")
    if not isinstance(days, list):
        raise FleetError(f"fleet file {p}: 'days' must be a list")
    fleets: list[list[Worker]] = []
    for i, entry in enumerate(days):
        if not isinstance(entry, dict) or not isinstance(entry.get("workers", []), list):
            raise FleetError(f"fleet file {p}: day entry {i} must be an object with a 'workers' list")
        workers = [_worker_from(w, wh, f"fleet file {p}, day entry {i}") for w in entry.get("workers", [])]
        if not workers:
            raise FleetError(f"fleet file {p}: day entry {i} has no workers")
        ids = [w.id for w in workers]
        if len(set(ids)) != len(ids):
            raise FleetError(f"fleet file {p}: day entry {i} repeats a worker id")
        fleets.append(workers)
    if not fleets:
        raise FleetError(f"fleet file {p}: no days")
    return fleets
