"""The routers: warehouses, epochs, reads, health (the live stream: app.api.stream)."""

from __future__ import annotations

from typing import Annotated, Any

from fastapi import APIRouter, Path, Query, Request, Response, status
from sqlalchemy import text

from app.api.deps import ApiKey, ServiceDep, SettingsDep
from app.api.hub import StreamHub
from app.api.schemas import (
    EpochPage,
    EpochRecord,
    EpochRequest,
    EpochResponse,
    EpochSummary,
    FleetEventPage,
    FleetList,
    LayoutOut,
    Metrics,
    WarehouseCreate,
    WarehouseList,
    WarehouseOut,
    WorkerOut,
    WorkerPut,
)
from app.db import service_repo as repo
from app.domain.model import WorkerKind
from app.engine import limits as L
from app.engine.config import PARAMETER_FIELDS
from app.engine.core import WarehouseEngine
from app.engine.errors import NotFound

health = APIRouter(tags=["health"])
api = APIRouter(prefix="/v1", dependencies=[ApiKey])
default_epoch = APIRouter(dependencies=[ApiKey], tags=["epochs"])

Offset = Query(0, ge=0, le=L.MAX_OFFSET)
Limit = Query(50, ge=1, le=L.MAX_PAGE)
WarehouseId = Annotated[
    str, Path(min_length=1, max_length=64, pattern=L.WAREHOUSE_ID_PATTERN, description="the warehouse id")
]
EpochIndex = Annotated[int, Path(ge=0, le=L.MAX_EPOCH, description="the epoch index")]
WorkerId = Annotated[str, Path(min_length=1, max_length=64, pattern=L.ID_PATTERN, description="the worker id")]


def warehouse_out(eng: WarehouseEngine) -> WarehouseOut:
    cfg, sc, lay = eng.config, eng.wh.scenario, eng.wh.layout
    params = {k: getattr(sc, k) for k in PARAMETER_FIELDS if k != "reward_beta"}
    params["reward_beta"] = sc.beta
    params["semantics"] = sc.semantics.to_dict()
    return WarehouseOut(
        id=cfg.id,
        name=cfg.name,
        policy=cfg.policy,
        model_version=eng.policy.model_version,
        layout=sc.layout,
        nodes=lay.n,
        dropoff=lay.dropoff,
        dropoffs=list(lay.dropoffs),
        chargers=list(lay.chargers),
        parameters=params,
        fleet=[
            {"id": w.id, "kind": w.kind.value, "capacity": w.capacity, "node": w.node, "battery": w.battery}
            for w in cfg.fleet
        ],
        last_epoch=eng.state.last_epoch,
        last_time=eng.state.last_time,
    )


# ---------------------------------------------------------------------- health
@health.get("/healthz")
async def healthz() -> dict[str, str]:
    """Liveness: the process answers."""
    return {"status": "ok"}


@health.get("/readyz")
async def readyz(service: ServiceDep, response: Response) -> dict[str, Any]:
    """Readiness: the database answers, the stored warehouses are loaded and (process mode) the decision workers have
    started."""
    try:
        await service.read(lambda s: s.execute(text("SELECT 1")).scalar())
    except Exception:
        response.status_code = status.HTTP_503_SERVICE_UNAVAILABLE
        return {"status": "unavailable", "database": "unreachable"}
    workers = service.workers
    if workers is not None and not workers.ready.is_set():  # process mode: the decision workers are starting
        response.status_code = status.HTTP_503_SERVICE_UNAVAILABLE
        return {"status": "starting", "database": "ok", "decision_workers": "starting"}
    return {"status": "ready", "database": "ok", "warehouses": len(service.engines)}


# ---------------------------------------------------------------------- warehouses
@api.post("/warehouses", status_code=status.HTTP_201_CREATED, response_model=WarehouseOut, tags=["warehouses"])
async def create_warehouse(body: WarehouseCreate, service: ServiceDep) -> WarehouseOut:
    """Create a warehouse: layout, fleet, parameters and policy."""
    import uuid

    definition = body.model_dump(mode="json", exclude_none=True)
    definition["id"] = body.id or f"wh-{uuid.uuid4().hex[:12]}"
    eng = await service.create(definition)
    return warehouse_out(eng)


@api.get("/warehouses/{warehouse_id}/layout", response_model=LayoutOut, tags=["warehouses"])
async def get_layout(warehouse_id: WarehouseId, service: ServiceDep) -> LayoutOut:
    """The warehouse's graph (nodes with kinds, edges with lengths) and the travel parameters a WMS needs
    to follow the answers: minutes per edge unit per worker kind, battery drain and charge rates."""
    eng = await service.fresh(warehouse_id)
    lay, sc = eng.wh.layout, eng.wh.scenario
    return LayoutOut(
        warehouse_id=warehouse_id,
        nodes=[
            {
                k: v
                for k, v in (("id", nd.id), ("kind", nd.kind.value), ("row", nd.row), ("col", nd.col))
                if v is not None
            }
            for nd in lay.nodes
        ],
        edges=[[a, b, length] for a, b, length in lay.edges],
        dropoff=lay.dropoff,
        dropoffs=list(lay.dropoffs),
        chargers=list(lay.chargers),
        edge_minutes={"human": sc.human_edge_minutes, "agv": sc.agv_edge_minutes},
        battery_drain=sc.battery_drain,
        charge_rate=sc.charge_rate,
        epoch_minutes=sc.epoch_minutes,
    )


@api.get("/warehouses", response_model=WarehouseList, tags=["warehouses"])
async def list_warehouses(service: ServiceDep, offset: int = Offset, limit: int = Limit) -> WarehouseList:
    """Every served warehouse (paged)."""
    engines = list((await service.refresh_all()).values())
    return WarehouseList(
        items=[warehouse_out(e) for e in engines[offset : offset + limit]],
        total=len(engines),
        offset=offset,
        limit=limit,
    )


@api.get("/warehouses/{warehouse_id}", response_model=WarehouseOut, tags=["warehouses"])
async def get_warehouse(warehouse_id: WarehouseId, service: ServiceDep) -> WarehouseOut:
    """One warehouse's configuration and progress."""
    return warehouse_out(await service.fresh(warehouse_id))


@api.delete("/warehouses/{warehouse_id}", status_code=status.HTTP_204_NO_CONTENT, tags=["warehouses"])
async def delete_warehouse(warehouse_id: WarehouseId, service: ServiceDep, request: Request) -> Response:
    """Delete a warehouse with its epochs, orders and worker states; its stream subscribers are disconnected."""
    await service.delete(warehouse_id)
    hub: StreamHub = request.app.state.hub
    hub.close(warehouse_id)
    observer = getattr(request.app.state, "observer", None)
    if observer is not None:
        observer.forget(warehouse_id)
    return Response(status_code=status.HTTP_204_NO_CONTENT)


# ---------------------------------------------------------------------- fleet
@api.get("/warehouses/{warehouse_id}/workers", response_model=FleetList, tags=["fleet"])
async def list_workers(warehouse_id: WarehouseId, service: ServiceDep) -> FleetList:
    """The fleet now: every worker with its position, battery, status and orders."""
    eng = await service.fresh(warehouse_id)
    return FleetList(warehouse_id=warehouse_id, workers=[WorkerOut(**w) for w in service.fleet_view(eng)])


@api.put(
    "/warehouses/{warehouse_id}/workers/{worker_id}",
    response_model=WorkerOut,
    tags=["fleet"],
    responses={
        201: {"description": "added", "model": WorkerOut},
        409: {"description": "a kind change while it carries orders"},
    },
)
async def put_worker(
    warehouse_id: WarehouseId, worker_id: WorkerId, body: WorkerPut, service: ServiceDep, response: Response
) -> WorkerOut:
    """Add a worker (201) or replace one (200): it keeps what it carries; its unpicked orders are offered again at the
    next epoch."""
    event = await service.change_fleet(warehouse_id, worker_id, body.model_dump(mode="json", exclude_none=True))
    if event["action"] == "added":
        response.status_code = status.HTTP_201_CREATED
    return WorkerOut(**event["worker"])


@api.delete(
    "/warehouses/{warehouse_id}/workers/{worker_id}",
    status_code=status.HTTP_204_NO_CONTENT,
    tags=["fleet"],
    responses={409: {"description": "the worker carries orders, or is the last one"}},
)
async def delete_worker(warehouse_id: WarehouseId, worker_id: WorkerId, service: ServiceDep) -> Response:
    """The worker leaves the fleet; its unpicked orders are offered again at the next epoch."""
    await service.change_fleet(warehouse_id, worker_id, None)
    return Response(status_code=status.HTTP_204_NO_CONTENT)


@api.get("/warehouses/{warehouse_id}/fleet-events", response_model=FleetEventPage, tags=["fleet"])
async def list_fleet_events(
    warehouse_id: WarehouseId, service: ServiceDep, offset: int = Offset, limit: int = Limit
) -> FleetEventPage:
    """Every fleet change of the warehouse, oldest first (paged)."""
    await service.fresh(warehouse_id)
    items, total = await service.read(
        lambda s: repo.list_fleet_events(s, warehouse_id=warehouse_id, offset=offset, limit=limit)
    )
    return FleetEventPage(items=items, total=total, offset=offset, limit=limit)


# ---------------------------------------------------------------------- epochs
Explain = Query(
    False,
    description="add `explanation`: per worker the chosen action's immediate and value terms and its best "
    "alternatives; why each unassigned order was left",
)


async def _epoch(warehouse_id: str, body: EpochRequest, service: ServiceDep, explain: bool = False) -> Response:
    # the answer is encoded in the decision pool (the engine's dict, checked by the engine and by the
    # schema tests), so the event loop does no per-epoch validation or encoding work
    encoded, replayed = await service.post_epoch_json(
        warehouse_id, body.model_dump(mode="json"), body.to_input(), explain=explain
    )
    return Response(
        encoded, media_type="application/json", headers={"Idempotent-Replayed": "true" if replayed else "false"}
    )


@api.post("/warehouses/{warehouse_id}/epoch", response_model=EpochResponse, tags=["epochs"])
async def post_epoch(
    warehouse_id: WarehouseId, body: EpochRequest, request: Request, explain: bool = Explain
) -> Response:
    """Answer one decision epoch: new orders + worker telemetry in, one decision per worker out."""
    # the service read from the app's state (what ServiceDep gives) without a dependency to solve per epoch
    return await _epoch(warehouse_id, body, request.app.state.service, explain)


@default_epoch.post("/epoch", response_model=EpochResponse)
async def post_default_epoch(
    body: EpochRequest, service: ServiceDep, settings: SettingsDep, explain: bool = Explain
) -> Response:
    """``POST /v1/warehouses/{DISPATCH_DEFAULT_WAREHOUSE_ID}/epoch``."""
    return await _epoch(settings.default_warehouse_id, body, service, explain)


@api.get("/warehouses/{warehouse_id}/state", tags=["reads"])
async def get_state(warehouse_id: WarehouseId, service: ServiceDep) -> dict[str, Any]:
    """Workers (position, battery, route with ETAs) and open orders after the last epoch."""
    return (await service.fresh(warehouse_id)).snapshot()


@api.get("/warehouses/{warehouse_id}/epochs", response_model=EpochPage, tags=["reads"])
async def list_epochs(
    warehouse_id: WarehouseId, service: ServiceDep, offset: int = Offset, limit: int = Limit
) -> EpochPage:
    """The warehouse's answered epochs, oldest first (paged)."""
    service.get(warehouse_id)
    rows, total = await service.read(
        lambda s: repo.list_epochs(s, warehouse_id=warehouse_id, offset=offset, limit=limit)
    )
    items = [EpochSummary.model_validate(r, from_attributes=True) for r in rows]
    return EpochPage(items=items, total=total, offset=offset, limit=limit)


@api.get("/warehouses/{warehouse_id}/epochs/{epoch}", response_model=EpochRecord, tags=["reads"])
async def get_epoch(warehouse_id: WarehouseId, epoch: EpochIndex, service: ServiceDep) -> EpochRecord:
    """One answered epoch: the request as received and the stored answer."""
    service.get(warehouse_id)
    row = await service.read(lambda s: repo.get_epoch(s, warehouse_id=warehouse_id, epoch=epoch))
    if row is None:
        raise NotFound(f"warehouse {warehouse_id!r} has no epoch {epoch}")
    return EpochRecord.model_validate(row, from_attributes=True)


@api.get("/warehouses/{warehouse_id}/metrics", response_model=Metrics, tags=["reads"])
async def get_metrics(warehouse_id: WarehouseId, service: ServiceDep) -> Metrics:
    """Orders seen, assigned, delivered, on time; delivery times; AGV battery and charging; solve times."""
    eng = await service.fresh(warehouse_id)
    figures = await service.read(lambda s: repo.metrics(s, warehouse_id=warehouse_id))
    agvs = [w for w in eng.state.workers if w.kind is WorkerKind.AGV]
    return Metrics(
        warehouse_id=warehouse_id,
        agv_battery_now=[w.battery for w in agvs],
        agvs_charging_now=sum(1 for w in agvs if w.charging),
        **figures,
    )
