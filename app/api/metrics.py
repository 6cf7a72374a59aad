"""``GET /metrics``: the Prometheus text exposition of the app's registry (``app.observability``).

The API key is required unless ``DISPATCH_METRICS_REQUIRE_KEY=false`` (a scraper inside the
cluster's network without a secret). Sent in the ``X-API-Key`` header.
"""

from __future__ import annotations

from fastapi import APIRouter, HTTPException, Request, Response, status
from prometheus_client import CONTENT_TYPE_LATEST, generate_latest

from app.api.deps import _bearer_token, key_ok

metrics = APIRouter(tags=["metrics"])


@metrics.get("/metrics", include_in_schema=True, response_class=Response)
async def prometheus_metrics(request: Request) -> Response:
    """Epoch latency and solver time per policy, decisions by action, orders by outcome, fallbacks, model version."""
    state = request.app.state
    if state.settings.metrics_require_key:
        supplied = request.headers.get("x-api-key")
        if supplied is None:  # like every REST route: X-API-Key, else Authorization: Bearer
            supplied = _bearer_token(request.headers.get("authorization"))
        if supplied is None:
            raise HTTPException(
                status.HTTP_401_UNAUTHORIZED, "missing API key", headers={"WWW-Authenticate": "X-API-Key"}
            )
        if not key_ok(state.settings, supplied):
            raise HTTPException(status.HTTP_403_FORBIDDEN, "invalid API key")
    for eng in list(state.service.engines.values()):
        state.observer.warehouse(eng.config.id, eng.config.policy, eng.policy.model_version)
    return Response(generate_latest(state.observer.registry), media_type=CONTENT_TYPE_LATEST)
