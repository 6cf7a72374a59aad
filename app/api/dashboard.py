"""The live map: ``GET /dashboard`` (static page, no build step).

The page and its two assets need no key (they hold no data); everything they show comes from
the keyed API: ``GET /v1/warehouses/{id}/layout`` (nodes with grid coordinates, edges, drop-off,
chargers), ``/state``, ``/metrics`` and the last ``/epochs/{n}`` with the ``X-API-Key`` header, and the WebSocket stream
(key in its ``api_key`` query: a browser WebSocket cannot send headers).
"""

from __future__ import annotations

from pathlib import Path

from fastapi import APIRouter
from fastapi.responses import FileResponse

from app.engine.errors import NotFound

STATIC = Path(__file__).resolve().parent.parent / "dashboard"
ASSETS = {"dashboard.js": "text/javascript", "dashboard.css": "text/css"}

dashboard = APIRouter(tags=["dashboard"])

_NO_CACHE = {"Cache-Control": "no-cache"}


@dashboard.get("/dashboard", include_in_schema=False)
async def dashboard_page() -> FileResponse:
    """The live map's page."""
    return FileResponse(STATIC / "index.html", media_type="text/html", headers=_NO_CACHE)


@dashboard.get("/dashboard/{asset}", include_in_schema=False)
async def dashboard_asset(asset: str) -> FileResponse:
    """The page's script and style sheet (only those two names; its icon is inline, so a browser asks for no
    ``/favicon.ico``)."""
    if asset not in ASSETS:
        raise NotFound(f"no dashboard asset {asset!r}")
    return FileResponse(STATIC / asset, media_type=ASSETS[asset], headers=_NO_CACHE)
