"""FastAPI dependencies: the service, the settings, the API key check."""

from __future__ import annotations

import secrets
from typing import Annotated

from fastapi import Depends, HTTPException, Request, WebSocket, status

from app.api.hub import StreamHub
from app.engine.service import DispatchService
from app.settings import Settings


# The dependencies are ``async def``: they only read the request, and a plain ``def`` would
# make FastAPI run each of them in a worker thread (two thread hand-offs per request).
async def get_service(request: Request) -> DispatchService:
    return request.app.state.service


async def get_settings(request: Request) -> Settings:
    return request.app.state.settings


def key_ok(settings: Settings, supplied: str | None) -> bool:
    return supplied is not None and secrets.compare_digest(supplied.encode(), settings.api_key.encode())


async def require_api_key(request: Request) -> None:
    """401 without a key, 403 with a wrong one (header ``X-API-Key``; ``api_key`` query accepted for the docs page)."""
    supplied = request.headers.get("x-api-key") or request.query_params.get("api_key")
    if supplied is None:
        raise HTTPException(status.HTTP_401_UNAUTHORIZED, "missing API key", headers={"WWW-Authenticate": "X-API-Key"})
    if not key_ok(request.app.state.settings, supplied):
        raise HTTPException(status.HTTP_403_FORBIDDEN, "invalid API key")


def websocket_key(websocket: WebSocket) -> str | None:
    return websocket.headers.get("x-api-key") or websocket.query_params.get("api_key")


async def get_hub(request: Request) -> StreamHub:
    return request.app.state.hub


ServiceDep = Annotated[DispatchService, Depends(get_service)]
SettingsDep = Annotated[Settings, Depends(get_settings)]
ApiKey = Depends(require_api_key)
