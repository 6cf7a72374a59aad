"""Request and response schemas of the API (pydantic), and their conversion to engine inputs.

Every number a client sends is bounded here, so the OpenAPI document states what the
service enforces (the limits live in :mod:`app.engine.limits`): epoch indices, minutes,
node ids, list lengths, layout size, batteries. What the schema cannot express (a node
that exists in *this* layout, a battery that reaches a charger) is checked by the engine
with a 422 naming the field.
"""

from __future__ import annotations

from typing import Annotated, Any, Literal

from pydantic import BaseModel, BeforeValidator, ConfigDict, Field

from app.domain.layout import PRESET_NAMES
from app.domain.model import WorkerStatus
from app.domain.params import PRESETS
from app.engine import limits as L
from app.engine.core import Delivery, EpochInput, OrderIn, Telemetry
from app.policies.registry import policy_names


def _integral(v: Any) -> Any:
    """JSON Schema counts ``3.0`` as an integer: take integral floats as ints (``3.5``, ``true``, ``"3"`` stay
    refused)."""
    return int(v) if isinstance(v, float) and v.is_integer() else v


# bounded integers: the constraints first (so the JSON schema states them as minimum/maximum), then the
# integral-float acceptance
Integral = BeforeValidator(_integral)
NodeId = Annotated[int, Field(ge=0, le=L.MAX_NODE_ID), Integral]
Capacity = Annotated[int, Field(ge=1, le=5), Integral]
EpochNumber = Annotated[int, Field(ge=0, le=L.MAX_EPOCH), Integral]
Id = Field(min_length=1, max_length=64, pattern=L.ID_PATTERN)
Minute = Annotated[float, Field(ge=0, le=L.MAX_MINUTES, allow_inf_nan=False)]

PresetName = Literal[PRESET_NAMES]  # type: ignore[valid-type]
ScenarioPreset = Literal[tuple(PRESETS)]  # type: ignore[valid-type]
PolicyName = Literal[policy_names()]  # type: ignore[valid-type]


class Strict(BaseModel):
    """Request models: unknown fields refused, no coercion (``false`` is not a number, ``"5"`` not an integer)."""

    model_config = ConfigDict(extra="forbid", strict=True)


# ---------------------------------------------------------------------- layouts
class NodeSpec(Strict):
    id: NodeId
    kind: Literal["shelf", "aisle", "dropoff", "charger"]
    row: NodeId | None = None
    col: NodeId | None = None


EdgeLength = Annotated[float, Field(gt=0, le=L.MAX_EDGE_LENGTH, allow_inf_nan=False)]
Edge = tuple[NodeId, NodeId] | tuple[NodeId, NodeId, EdgeLength]


def _edges_as_tuples(v: Any) -> Any:
    """JSON has no tuples: each ``[a, b(, length)]`` array is taken as one (strict validation then checks its items)."""
    return [tuple(e) if isinstance(e, list) else e for e in v] if isinstance(v, list) else v


class LayoutSpec(Strict):
    """An inline warehouse graph (docs/layouts.md), at most ``MAX_LAYOUT_NODES`` nodes and ``MAX_LAYOUT_EDGES``
    edges."""

    name: str | None = Field(None, max_length=128)
    description: str | None = Field(None, max_length=1000)
    nodes: list[NodeSpec] = Field(min_length=1, max_length=L.MAX_LAYOUT_NODES)
    edges: Annotated[list[Edge], BeforeValidator(_edges_as_tuples)] = Field(max_length=L.MAX_LAYOUT_EDGES)
    dropoff: NodeId | None = Field(None, description="the drop-off (default: every node of kind dropoff)")
    dropoffs: list[NodeId] | None = Field(
        None,
        min_length=1,
        max_length=L.MAX_LAYOUT_NODES,
        description="several drop-offs (the first = dropoff); a route ends at the one nearest its last pick-up",
    )
    chargers: list[NodeId] | None = Field(None, max_length=L.MAX_LAYOUT_NODES)


# ---------------------------------------------------------------------- warehouses
class WorkerSpec(Strict):
    id: str = Id
    kind: Literal["human", "agv"]
    node: NodeId
    capacity: Capacity | None = None
    battery: float = Field(100.0, ge=0, le=100, allow_inf_nan=False)
    edge_minutes: float | None = Field(
        None, gt=0, le=L.MAX_EDGE_MINUTES, allow_inf_nan=False, description="minutes per edge unit for this kind"
    )


class SemanticsSpec(Strict):
    """Switches of how the floor is played (app/domain/semantics.py); unset ones come from ``preset``."""

    preset: Literal["project", "authors"] | None = None
    name: str | None = Field(None, min_length=1, max_length=64)
    charge_at_charger: bool | None = Field(
        None, description="an idle AGV standing at a charger charges (no hold there)"
    )
    next_edge_at_boundary: bool | None = Field(
        None, description="a worker reaching a node exactly at the epoch's end is already on its next edge"
    )
    dropoff_before_day_end: bool | None = Field(
        None, description="batches must be dropped off before the horizon + 1 minute"
    )
    battery_rule: bool | None = Field(
        None, description="a batch's battery covers the wait at the drop-off until the next epoch"
    )
    doubled_delay: bool | None = Field(
        None, description="the ILP delay term counts the minutes to the next node twice (the authors' artefact)"
    )
    pick_all_at_node: bool | None = Field(
        None, description="a worker picks every order of its route waiting at a node it reaches"
    )
    node_set_route_tie: bool | None = Field(
        None, description="equal-time routes: the authors' first permutation of the set of nodes"
    )
    idle_tie: Literal["stay-first", "charge-first"] | None = Field(
        None, description="Myopic-ILP: an idle AGV's stay/charge tie"
    )


class ParametersSpec(Strict):
    preset: ScenarioPreset | None = Field(  # type: ignore[valid-type]
        None, description="a scenario preset the other parameters override (default: the paper's baseline)"
    )
    epoch_minutes: float | None = Field(None, gt=0, le=L.MAX_EPOCH_MINUTES, allow_inf_nan=False)
    horizon_minutes: float | None = Field(None, gt=0, le=L.MAX_HORIZON_MINUTES, allow_inf_nan=False)
    max_delay: float | None = Field(None, gt=0, le=L.MAX_HORIZON_MINUTES, allow_inf_nan=False)
    battery_drain: float | None = Field(
        None, ge=0, le=100, allow_inf_nan=False, description="% per minute while not charging"
    )
    charge_rate: float | None = Field(None, gt=0, le=100, allow_inf_nan=False, description="% per minute at a charger")
    human_edge_minutes: float | None = Field(None, gt=0, le=L.MAX_EDGE_MINUTES, allow_inf_nan=False)
    agv_edge_minutes: float | None = Field(None, gt=0, le=L.MAX_EDGE_MINUTES, allow_inf_nan=False)
    human_capacity: Capacity | None = None
    agv_capacity: Capacity | None = None
    reward_beta: float | None = Field(None, gt=0, le=1e6, allow_inf_nan=False)
    human_only_share: float | None = Field(
        None, ge=0, le=1, allow_inf_nan=False, description="expected share of human-only orders"
    )
    arrival_multiplier: float | None = Field(
        None,
        gt=0,
        le=1000,
        allow_inf_nan=False,
        description="expected demand scale (mean orders per epoch at density 1)",
    )
    arrival_profile: Literal["sampled", "exact"] | None = None
    battery_reserve: float | None = Field(
        None,
        ge=0,
        le=100,
        allow_inf_nan=False,
        description="AGV battery % kept on top of the battery rule (room for AGVs slower than nominal); default: the "
        "scenario's",
    )
    semantics: Literal["project", "authors"] | SemanticsSpec | None = Field(
        None,
        description="how the floor is played: 'project' (default) or 'authors' (the authors' simulator), or a table of "
        "switches with an optional 'preset' (see the README, 'How the simulation follows the paper')",
    )


class PolicySpec(Strict):
    name: PolicyName = Field("myopic-ilp", description="neuradp, myopic-ilp, hf-20/40/60, rf-20/40/60, greedy or hold")  # type: ignore[valid-type]
    model: str | None = Field(
        None,
        max_length=128,
        description="NeurADP: a model file name in the model folder (default: the configured model)",
    )
    time_limit_s: float | None = Field(None, gt=0, le=60, allow_inf_nan=False)


class WarehouseCreate(Strict):
    id: str | None = Field(
        None,
        min_length=1,
        max_length=64,
        pattern=L.WAREHOUSE_ID_PATTERN,
        description="letters, digits, '_', '-', '.', ':' (starting with a letter or digit); default: generated",
    )
    name: str | None = Field(None, max_length=128)
    layout: PresetName | LayoutSpec = Field(
        "grid-10x10", description="a preset (grid-10x10, corridors-9x20, grid-20x20, grid-30x30) or an inline graph"
    )
    parameters: ParametersSpec = Field(default_factory=ParametersSpec)
    fleet: list[WorkerSpec] = Field(min_length=1, max_length=L.MAX_FLEET)
    policy: PolicySpec = Field(default_factory=PolicySpec)


class WarehouseOut(BaseModel):
    id: str
    name: str
    policy: str
    model_version: str | None
    layout: str
    nodes: int
    dropoff: int
    dropoffs: list[int] = Field(description="every drop-off (the first = dropoff)")
    chargers: list[int]
    parameters: dict[str, Any]
    fleet: list[dict[str, Any]]
    last_epoch: int | None
    last_time: float | None


class LayoutOut(BaseModel):
    warehouse_id: str
    nodes: list[dict[str, Any]] = Field(description="id, kind (shelf, aisle, dropoff, charger), row/col when known")
    edges: list[list[float]] = Field(description="[a, b, length]: undirected, length in edge units")
    dropoff: int
    dropoffs: list[int] = Field(
        description="every drop-off (the first = dropoff); a route ends at the one nearest its last pick-up"
    )
    chargers: list[int]
    edge_minutes: dict[str, float] = Field(description="minutes per edge unit, per worker kind")
    battery_drain: float = Field(description="AGV battery % per minute while not charging")
    charge_rate: float = Field(description="AGV battery % per minute while charging at a charger")
    epoch_minutes: float


class WarehouseList(BaseModel):
    items: list[WarehouseOut]
    total: int
    offset: int
    limit: int


# ---------------------------------------------------------------------- epochs
class OrderSpec(Strict):
    id: str = Id
    node: NodeId = Field(description="pick-up node")
    human_only: bool = False
    deadline: Minute | None = Field(None, description="drop-off deadline (minutes); default arrival + max delay")
    arrival: Minute | None = Field(None, description="arrival time (minutes); default the epoch time")


class DeliverySpec(Strict):
    id: str = Id
    at: Minute | None = Field(None, description="minute of the drop-off, if known")


class TelemetrySpec(Strict):
    id: str = Id
    node: NodeId = Field(description="the node the worker stands on, or the node it left")
    next_node: NodeId | None = Field(None, description="the node it is heading to, when between nodes")
    to_next: float = Field(
        0.0,
        ge=0,
        le=L.MAX_EDGE_MINUTES * L.MAX_EDGE_LENGTH,
        allow_inf_nan=False,
        description="minutes until it reaches next_node (any value: a slow worker may need longer than the nominal "
        "edge)",
    )
    battery: float | None = Field(None, ge=0, le=100, allow_inf_nan=False, description="AGVs: battery %")
    charging: bool | None = Field(None, description="AGVs: on a charge mission (heading to or at a charger)")
    picked: list[str] = Field(
        default_factory=list,
        max_length=5,
        description="orders picked since the last epoch, in pick order (its own, or one given to another worker: it "
        "moves to this one)",
    )
    delivered: list[str | DeliverySpec] = Field(
        default_factory=list,
        max_length=10,
        description="orders dropped since the last epoch (a delivery implies its pick)",
    )
    status: Literal["available", "break", "offline"] = Field(
        "available",
        description="available (default), on a break, or offline (down): only an available worker moves or gets orders",
    )


class EpochRequest(Strict):
    epoch: EpochNumber = Field(description="the epoch index (increasing)")
    time: float = Field(ge=0, le=L.MAX_MINUTES, allow_inf_nan=False, description="minutes since the start of the day")
    orders: list[OrderSpec] = Field(default_factory=list, max_length=L.MAX_ORDERS_PER_EPOCH)
    workers: list[TelemetrySpec] = Field(default_factory=list, max_length=L.MAX_FLEET)
    cancelled: list[Annotated[str, Id]] = Field(
        default_factory=list, max_length=L.MAX_ORDERS_PER_EPOCH, description="orders cancelled since the last epoch"
    )

    def to_input(self) -> EpochInput:
        workers = []
        for t in self.workers:  # a plain loop: this runs on every epoch, for every worker
            delivered = (
                tuple(Delivery(d) if isinstance(d, str) else Delivery(d.id, d.at) for d in t.delivered)
                if t.delivered
                else ()
            )
            workers.append(
                Telemetry(
                    t.id,
                    t.node,
                    t.next_node,
                    t.to_next,
                    t.battery,
                    t.charging,
                    tuple(t.picked),
                    delivered,
                    _STATUS[t.status],
                )
            )
        return EpochInput(
            epoch=self.epoch,
            time=self.time,
            orders=tuple([OrderIn(o.id, o.node, o.human_only, o.deadline, o.arrival) for o in self.orders]),
            workers=tuple(workers),
            cancelled=tuple(self.cancelled),
        )


#: a telemetry status (as validated) -> the domain's status
_STATUS = {s.value: s for s in WorkerStatus}


class Stop(BaseModel):
    order_id: str
    node: int
    eta: float


class WorkerDecision(BaseModel):
    worker_id: str
    action: Literal["assign", "charge", "hold"]
    new_order_ids: list[str]
    route: list[Stop] = Field(description="every pending pick-up (old and new) in visiting order, with ETAs")
    dropoff_eta: float | None
    charger: int | None = Field(None, description="charge: the charger the AGV heads to")
    status: Literal["available", "break", "offline"] = Field(
        "available", description="the worker's status (as last reported)"
    )
    rerouted: bool = Field(
        False,
        description="the worker's route was re-planned: reported off its plan, an order taken by another worker or "
        "cancelled",
    )
    delayed: bool = Field(
        False, description="the worker is behind its plan: its drop-off is later than the last answer planned"
    )
    battery_short: bool = Field(
        False,
        description="an AGV reported with less battery than the battery rule guarantees (idle: sent to charge; "
        "busy: keeps its route, takes no new order)",
    )


class SolveInfo(BaseModel):
    policy: str
    model_version: str | None
    model_fleet: dict[str, Any] | None = Field(
        None,
        description="learned policies: the fleet the model was trained on, the warehouse's now, the range it serves, "
        "within_range",
    )
    objective: float | None
    solve_ms: float
    fallback: bool
    optimal: bool
    fallback_reason: str | None = None


class ScoredAction(BaseModel):
    action: Literal["assign", "charge", "hold"]
    order_ids: list[str]
    immediate: float | None = Field(description="the immediate reward term (beta * new orders - minutes to drop-off)")
    value: float | None = Field(
        description="the value term (NeurADP: gamma * V(post-decision state); 0 for myopic policies)"
    )
    score: float | None = Field(description="immediate + value: the assignment ILP's coefficient")
    taken_by: dict[str, str] = Field(
        default_factory=dict, description="orders of this alternative that another worker got, and who"
    )


class WorkerExplanation(BaseModel):
    worker_id: str
    chosen: ScoredAction
    alternatives: list[ScoredAction] = Field(description="the best other actions it was weighed against, best first")
    candidates: int = Field(description="how many actions this worker had")


class UnassignedReason(BaseModel):
    order_id: str
    reason: Literal["no_feasible_worker", "lost_to_better_assignment", "pruned", "worker_unavailable"]
    detail: str
    best_worker: str | None = None
    best_score: float | None = None
    worker_chosen_score: float | None = None


class Explanation(BaseModel):
    basis: str = Field(description="what the scores are: the policy's own terms, or immediate rewards only")
    workers: list[WorkerExplanation]
    unassigned: list[UnassignedReason]


class EpochResponse(BaseModel):
    warehouse_id: str
    epoch: int
    time: float
    decisions: list[WorkerDecision]
    unassigned_order_ids: list[str]
    at_risk_order_ids: list[str]
    cancelled_on_board: list[str] = Field(
        default_factory=list, description="cancelled orders already picked: the WMS takes them back"
    )
    solve: SolveInfo
    explanation: Explanation | None = Field(None, description="only with ?explain=true")


class EpochSummary(BaseModel):
    epoch: int
    time: float
    new_orders: int
    assigned_orders: int
    agvs_charging: int
    agv_battery_mean: float | None
    solve_ms: float
    fallback: bool


class EpochPage(BaseModel):
    items: list[EpochSummary]
    total: int
    offset: int
    limit: int


class EpochRecord(EpochSummary):
    request: dict[str, Any]
    response: EpochResponse


class Metrics(BaseModel):
    warehouse_id: str
    epochs: int
    orders_seen: int
    orders_assigned: int
    orders_rejected: int
    orders_open: int
    orders_cancelled: int = 0
    orders_delivered: int
    orders_on_time: int
    orders_late: int
    orders_at_risk: int
    delivery_minutes_mean: float | None
    delivery_minutes_median: float | None
    delivery_minutes_max: float | None
    agv_battery_mean: float | None
    agv_battery_now: list[float]
    agvs_charging_mean: float | None
    agvs_charging_now: int
    solve_ms_median: float | None
    solve_ms_p99: float | None
    fallbacks: int


class WorkerPut(Strict):
    """``PUT .../workers/{worker_id}``: a fleet entry without its id."""

    kind: Literal["human", "agv"]
    node: NodeId
    capacity: Capacity | None = None
    battery: float = Field(100.0, ge=0, le=100, allow_inf_nan=False)
    edge_minutes: float | None = Field(
        None, gt=0, le=L.MAX_EDGE_MINUTES, allow_inf_nan=False, description="must match the warehouse's for this kind"
    )
    status: Literal["available", "break", "offline"] = "available"


class WorkerOut(BaseModel):
    id: str
    kind: Literal["human", "agv"]
    capacity: int
    node: int
    next_node: int | None
    to_next: float
    battery: float | None
    status: Literal["available", "break", "offline"]
    onboard: list[str]
    pending: list[str]


class FleetList(BaseModel):
    warehouse_id: str
    workers: list[WorkerOut]


class FleetEvent(BaseModel):
    seq: int = Field(description="1, 2, ... per warehouse")
    after_epoch: int | None = Field(description="the last epoch answered before the change")
    action: Literal["added", "replaced", "removed"]
    worker_id: str
    worker: dict[str, Any] | None = Field(description="the worker after the change (None when removed)")
    released_order_ids: list[str] = Field(description="its unpicked orders, offered again at the next epoch")
    at: str | None


class FleetEventPage(BaseModel):
    items: list[FleetEvent]
    total: int
    offset: int
    limit: int
