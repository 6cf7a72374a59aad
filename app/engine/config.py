"""A warehouse definition (layout, parameters, fleet, policy) checked and turned into domain objects.

The definition is plain JSON (what ``POST /v1/warehouses`` receives after schema
validation, and what the database stores), so a warehouse is rebuilt the same way at
start-up. Every semantic problem raises :class:`InputError` naming the field.
"""

from __future__ import annotations

import math
import re
from collections.abc import Mapping
from dataclasses import dataclass, replace
from typing import Any

from app.domain.layout import PRESET_NAMES, Layout, LayoutError, load_layout
from app.domain.model import Worker, WorkerKind, WorkerStatus
from app.domain.params import DEFAULT_BATTERY_RESERVE, PRESETS, Scenario, ScenarioError
from app.domain.semantics import Semantics, SemanticsError
from app.domain.warehouse import Warehouse
from app.engine import limits as L
from app.engine.errors import InputError
from app.policies.registry import policy_names

#: scenario fields a warehouse definition may set under ``parameters`` (besides ``semantics``:
#: a name or a table of switches, read apart since it is not a plain number or string)
PARAMETER_FIELDS = (
    "epoch_minutes",
    "horizon_minutes",
    "max_delay",
    "battery_drain",
    "charge_rate",
    "human_edge_minutes",
    "agv_edge_minutes",
    "human_capacity",
    "agv_capacity",
    "reward_beta",
    "human_only_share",
    "arrival_multiplier",
    "arrival_profile",
    "battery_reserve",
)


@dataclass(frozen=True)
class WarehouseConfig:
    """A validated warehouse: its domain objects, starting fleet and policy choice."""

    id: str
    name: str
    warehouse: Warehouse
    fleet: tuple[Worker, ...]
    policy: str
    model: str | None
    time_limit_s: float | None
    definition: dict[str, Any]


def _layout(spec: Any) -> Layout:
    if isinstance(spec, str):
        if spec not in PRESET_NAMES:
            raise InputError.at(
                ("body", "layout"),
                f"unknown layout preset {spec!r}: use one of {', '.join(PRESET_NAMES)} or an inline graph",
            )
        return load_layout(spec)
    if isinstance(spec, Mapping):
        nodes, edges = spec.get("nodes"), spec.get("edges")
        if isinstance(nodes, list) and len(nodes) > L.MAX_LAYOUT_NODES:
            raise InputError.at(
                ("body", "layout", "nodes"), f"{len(nodes)} nodes: at most {L.MAX_LAYOUT_NODES} are served"
            )
        if isinstance(edges, list) and len(edges) > L.MAX_LAYOUT_EDGES:
            raise InputError.at(
                ("body", "layout", "edges"), f"{len(edges)} edges: at most {L.MAX_LAYOUT_EDGES} are served"
            )
        try:
            return Layout.from_dict(spec)
        except LayoutError as exc:
            raise InputError.at(("body", "layout"), str(exc)) from None
    raise InputError.at(("body", "layout"), "must be a preset name or an inline graph object")


def _scenario_field(msg: str) -> str | None:
    m = re.search(r"scenario '[^']*': (\w+)", msg)
    return m.group(1) if m else None


def build_config(definition: Mapping[str, Any]) -> WarehouseConfig:
    """Check a warehouse definition and build its domain objects."""
    d = dict(definition)
    wid = str(d["id"])
    if not re.fullmatch(L.WAREHOUSE_ID_PATTERN, wid):
        raise InputError.at(
            ("body", "id"), "letters, digits, '_', '-', '.', ':' (1-64, starting with a letter or digit)"
        )
    layout = _layout(d.get("layout", "grid-10x10"))
    base, overrides = _parameters(d)
    fleet_raw = list(d.get("fleet") or [])
    overrides.update(_fleet_parameters(fleet_raw, layout, overrides))
    wh = _warehouse(d, wid, layout, base, fleet_raw, overrides)
    fleet = _fleet(fleet_raw, wh)
    pol = d.get("policy") or {}
    name = str(pol.get("name", "")).lower()
    if name not in policy_names():
        raise InputError.at(
            ("body", "policy", "name"), f"unknown policy {pol.get('name')!r}: use one of {', '.join(policy_names())}"
        )
    return WarehouseConfig(
        id=wid,
        name=str(d.get("name") or wid),
        warehouse=wh,
        fleet=fleet,
        policy=name,
        model=pol.get("model"),
        time_limit_s=pol.get("time_limit_s"),
        definition=d,
    )


def _parameters(d: Mapping[str, Any]) -> tuple[Scenario, dict[str, Any]]:
    """The scenario a definition starts from (its ``parameters.preset``, else the default) and the fields it sets."""
    params = dict(d.get("parameters") or {})
    preset = params.pop("preset", None)
    if preset is not None and preset not in PRESETS:
        raise InputError.at(("body", "parameters", "preset"), f"unknown scenario preset {preset!r}")
    base = PRESETS[preset] if preset else Scenario()
    semantics = params.pop("semantics", None)  # a name or a table of switches (app/domain/semantics.py)
    unknown = sorted(set(params) - set(PARAMETER_FIELDS))
    if unknown:
        raise InputError.at(("body", "parameters", unknown[0]), "unknown parameter")
    overrides = {k: v for k, v in params.items() if v is not None}
    overrides.setdefault("battery_reserve", DEFAULT_BATTERY_RESERVE)  # a served floor is a real one
    if isinstance(semantics, Mapping):
        semantics = {k: v for k, v in semantics.items() if v is not None}
    if semantics is not None:
        try:
            overrides["semantics"] = Semantics.of(semantics)
        except SemanticsError as exc:
            raise InputError.at(("body", "parameters", "semantics"), str(exc)) from None
    return base, overrides


def _fleet_parameters(
    fleet_raw: list[Mapping[str, Any]], layout: Layout, overrides: Mapping[str, Any]
) -> dict[str, Any]:
    """The fleet entries checked against each other and the layout; the scenario fields they set (each kind's
    shared edge time, and its largest capacity unless ``parameters`` names one)."""
    if not fleet_raw:
        raise InputError.at(("body", "fleet"), "the fleet needs at least one worker")
    errors: list[tuple[tuple[str | int, ...], str]] = []
    seen: set[str] = set()
    edge: dict[WorkerKind, float] = {}
    caps: dict[WorkerKind, list[int]] = {WorkerKind.HUMAN: [], WorkerKind.AGV: []}
    for i, w in enumerate(fleet_raw):
        if w["id"] in seen:
            errors.append((("body", "fleet", i, "id"), f"duplicate worker id {w['id']!r}"))
        seen.add(w["id"])
        kind = WorkerKind(w["kind"])
        if not 0 <= int(w["node"]) < layout.n:
            errors.append(
                (("body", "fleet", i, "node"), f"unknown node {w['node']} (the layout has nodes 0..{layout.n - 1})")
            )
        em = w.get("edge_minutes")
        if em is not None:
            if kind in edge and not math.isclose(edge[kind], float(em)):
                errors.append(
                    (
                        ("body", "fleet", i, "edge_minutes"),
                        f"every {kind.value} must share one edge time ({edge[kind]} vs {em})",
                    )
                )
            edge[kind] = float(em)
        if w.get("capacity") is not None:
            caps[kind].append(int(w["capacity"]))
    if errors:
        raise InputError(errors)
    out: dict[str, Any] = {}
    for kind, key in ((WorkerKind.HUMAN, "human_edge_minutes"), (WorkerKind.AGV, "agv_edge_minutes")):
        if kind in edge:
            out[key] = edge[kind]
    for kind, key in ((WorkerKind.HUMAN, "human_capacity"), (WorkerKind.AGV, "agv_capacity")):
        if caps[kind] and key not in overrides:
            out[key] = max(caps[kind])
    return out


def _warehouse(
    d: Mapping[str, Any],
    wid: str,
    layout: Layout,
    base: Scenario,
    fleet_raw: list[Mapping[str, Any]],
    overrides: Mapping[str, Any],
) -> Warehouse:
    """The warehouse of the definition: its scenario (``base`` with the overrides and the fleet's size) on
    ``layout``."""
    humans = sum(1 for w in fleet_raw if w["kind"] == "human")
    agvs = len(fleet_raw) - humans
    layout_name = layout.name if isinstance(d.get("layout"), str) else f"inline:{layout.name}"
    try:
        sc = base.replace(name=d.get("name") or wid, layout=layout_name, humans=humans, agvs=agvs, **overrides)
    except ScenarioError as exc:
        field = _scenario_field(str(exc))
        loc: tuple[str | int, ...] = (
            ("body", "parameters", field) if field in PARAMETER_FIELDS else ("body", "parameters")
        )
        if field in ("humans/agvs", "capacity"):
            loc = ("body", "fleet")
        raise InputError.at(loc, str(exc)) from None
    try:
        return Warehouse(layout, sc)
    except LayoutError as exc:
        raise InputError.at(("body", "fleet"), str(exc)) from None


def _fleet(fleet_raw: list[Mapping[str, Any]], wh: Warehouse) -> tuple[Worker, ...]:
    """The starting fleet: each entry's capacity (1..5) and battery (enough to reach a charger) checked."""
    errors: list[tuple[tuple[str | int, ...], str]] = []
    fleet: list[Worker] = []
    for i, w in enumerate(fleet_raw):
        kind = WorkerKind(w["kind"])
        cap = int(w["capacity"]) if w.get("capacity") is not None else wh.capacity(kind)
        if not 1 <= cap <= 5:
            errors.append((("body", "fleet", i, "capacity"), f"must lie in 1..5, got {cap}"))
        node = int(w["node"])
        battery = float(w.get("battery", 100.0)) if kind is WorkerKind.AGV else 100.0
        if kind is WorkerKind.AGV and battery + 1e-9 < wh.battery_to_charger(node):
            errors.append(
                (
                    ("body", "fleet", i, "battery"),
                    f"{battery}% cannot reach a charger from node {node} (needs {wh.battery_to_charger(node):.3g}%)",
                )
            )
        fleet.append(Worker(str(w["id"]), kind, cap, node, battery=battery))
    if errors:
        raise InputError(errors)
    return tuple(fleet)


def fleet_worker(cfg: WarehouseConfig, worker_id: str, spec: Mapping[str, Any]) -> tuple[dict[str, Any], Worker]:
    """A fleet entry for ``PUT .../workers/{worker_id}`` checked against the warehouse: (its definition, the worker).

    The body is a fleet entry without ``id`` (kind, node, capacity, battery, edge_minutes) plus an
    optional ``status``; every problem raises :class:`InputError` naming the field."""
    wh = cfg.warehouse
    if not re.fullmatch(L.ID_PATTERN, worker_id):
        raise InputError.at(("path", "worker_id"), "1-64 letters, digits, '_', '-', '.', ':'")
    kind = WorkerKind(spec["kind"])
    node = int(spec["node"])
    errors: list[tuple[tuple[str | int, ...], str]] = []
    if not 0 <= node < wh.layout.n:
        errors.append((("body", "node"), f"unknown node {node} (the layout has nodes 0..{wh.layout.n - 1})"))
    em = spec.get("edge_minutes")
    if em is not None and not math.isclose(float(em), float(wh.edge_minutes[kind])):
        errors.append(
            (
                ("body", "edge_minutes"),
                f"every {kind.value} of this warehouse takes {wh.edge_minutes[kind]} minutes per edge unit, got {em}",
            )
        )
    cap = int(spec["capacity"]) if spec.get("capacity") is not None else wh.capacity(kind)
    if not 1 <= cap <= 5:
        errors.append((("body", "capacity"), f"must lie in 1..5, got {cap}"))
    battery = float(spec.get("battery", 100.0)) if kind is WorkerKind.AGV else 100.0
    if not errors and kind is WorkerKind.AGV and battery + 1e-9 < wh.battery_to_charger(node):
        errors.append(
            (
                ("body", "battery"),
                f"{battery}% cannot reach a charger from node {node} (needs {wh.battery_to_charger(node):.3g}%)",
            )
        )
    if errors:
        raise InputError(errors)
    status = WorkerStatus(spec.get("status") or WorkerStatus.AVAILABLE.value)
    entry: dict[str, Any] = {"id": worker_id, "kind": kind.value, "node": node, "capacity": cap}
    if kind is WorkerKind.AGV:
        entry["battery"] = battery
    return entry, Worker(worker_id, kind, cap, node, battery=battery, status=status)


def with_fleet(cfg: WarehouseConfig, fleet_defs: list[dict[str, Any]]) -> WarehouseConfig:
    """The configuration with another fleet (same layout and parameters: the warehouse object is shared).

    ``fleet_defs`` are stored fleet entries (already checked when they were put)."""
    fleet = []
    for w in fleet_defs:
        kind = WorkerKind(w["kind"])
        cap = int(w["capacity"]) if w.get("capacity") is not None else cfg.warehouse.capacity(kind)
        battery = float(w.get("battery", 100.0)) if kind is WorkerKind.AGV else 100.0
        fleet.append(Worker(str(w["id"]), kind, cap, int(w["node"]), battery=battery))
    return replace(cfg, fleet=tuple(fleet), definition={**cfg.definition, "fleet": list(fleet_defs)})
