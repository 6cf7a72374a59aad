"""FastAPI dependencies: the service, the settings, the API key check.

REST routes take the key in a header only (``X-API-Key: KEY`` or ``Authorization: Bearer
KEY``): a key in a URL ends up in access logs, proxies and browser history. The WebSocket
stream also takes an ``api_key`` query parameter, since a browser cannot set headers on a
WebSocket (the service's log filter masks it). Keys are compared in constant time.
"""

from __future__ import annotations

import hmac
from typing import Annotated

from fastapi import Depends, HTTPException, Request, WebSocket, status
from fastapi.security import APIKeyHeader, HTTPAuthorizationCredentials, HTTPBearer

from app.api.hub import StreamHub
from app.engine.service import DispatchService
from app.settings import Settings

#: the two ways a REST client may send the key; both appear in the OpenAPI document (Swagger's Authorize)
api_key_header = APIKeyHeader(
    name="X-API-Key", auto_error=False, description="the service's API key (DISPATCH_API_KEY)"
)
bearer = HTTPBearer(auto_error=False, description="the service's API key as a bearer token")


# The dependencies are ``async def``: they only read the request, and a plain ``def`` would
# make FastAPI run each of them in a worker thread (a thread hand-off per dependency per request).
async def get_service(request: Request) -> DispatchService:
    return request.app.state.service


async def get_settings(request: Request) -> Settings:
    return request.app.state.settings


def key_ok(settings: Settings, supplied: str | None) -> bool:
    """Constant-time comparison of a supplied key with the configured one."""
    return supplied is not None and hmac.compare_digest(supplied.encode(), settings.api_key.encode())


def _bearer_token(value: str | None) -> str | None:
    if value is None:
        return None
    scheme, _, token = value.partition(" ")
    return token.strip() if scheme.lower() == "bearer" and token.strip() else None


async def require_api_key(
    request: Request,
    x_api_key: Annotated[str | None, Depends(api_key_header)],
    authorization: Annotated[HTTPAuthorizationCredentials | None, Depends(bearer)],
) -> None:
    """401 without a key (a key in the query string does not count), 403 with a wrong one."""
    supplied = (
        x_api_key if x_api_key is not None else (authorization.credentials if authorization is not None else None)
    )
    if supplied is None:
        detail = "missing API key"
        if "api_key" in request.query_params:
            detail = (
                "missing API key (send it in the X-API-Key header or as Authorization: Bearer; a key in the URL "
                "is not accepted)"
            )
        raise HTTPException(
            status.HTTP_401_UNAUTHORIZED, detail, headers={"WWW-Authenticate": 'Bearer, ApiKey header="X-API-Key"'}
        )
    if not key_ok(request.app.state.settings, supplied):
        raise HTTPException(status.HTTP_403_FORBIDDEN, "invalid API key")


def websocket_key(websocket: WebSocket) -> str | None:
    """The stream's key: the ``X-API-Key`` or bearer header, else the ``api_key`` query parameter."""
    return (
        websocket.headers.get("x-api-key")
        or _bearer_token(websocket.headers.get("authorization"))
        or websocket.query_params.get("api_key")
    )


async def get_hub(request: Request) -> StreamHub:
    return request.app.state.hub


ServiceDep = Annotated[DispatchService, Depends(get_service)]
SettingsDep = Annotated[Settings, Depends(get_settings)]
ApiKey = Depends(require_api_key)
