"""Service settings, read from ``DISPATCH_*`` environment variables (or a ``.env`` file).

| variable | default | meaning |
|---|---|---|
| ``DISPATCH_DATABASE_URL`` | ``sqlite:///./var/dispatch.db`` | any SQLAlchemy URL; migrated to head at start-up |
| ``DISPATCH_API_KEY`` | ``dev-key`` (a warning is logged) | the key every request but health/readiness must send in ``X-API-Key`` |
| ``DISPATCH_DEFAULT_WAREHOUSE`` | unset | a warehouse definition (JSON text or a path to a JSON file) created at start-up if missing, served by ``POST /epoch`` |
| ``DISPATCH_DEFAULT_WAREHOUSE_ID`` | ``default`` | the id of that warehouse |
| ``DISPATCH_MODEL_PATH`` | ``models`` | where NeurADP value models are looked up (a file, or a folder holding them) |
| ``DISPATCH_SOLVER_TIME_LIMIT_S`` | ``1.0`` | the assignment ILP's time limit per epoch; past it the policy falls back (flagged) |
| ``DISPATCH_LOG_LEVEL`` | ``info`` | logging level |
| ``DISPATCH_MAX_BODY_BYTES`` | ``2000000`` | requests with a larger body are refused with 413 |
| ``DISPATCH_STREAM_QUEUE`` | ``64`` | messages buffered per WebSocket subscriber before the oldest are dropped |
| ``DISPATCH_LOG_FORMAT`` | ``auto`` | ``json`` (one object per line), ``text``, or ``auto``: JSON unless stderr is a terminal |
| ``DISPATCH_METRICS_REQUIRE_KEY`` | ``true`` | whether ``GET /metrics`` needs the API key |
"""

from __future__ import annotations

import json
from pathlib import Path
from typing import Any, Literal

from pydantic import Field, field_validator
from pydantic_settings import BaseSettings, SettingsConfigDict

DEV_API_KEY = "dev-key"


class Settings(BaseSettings):
    """Everything the service reads from its environment."""

    model_config = SettingsConfigDict(env_prefix="DISPATCH_", env_file=".env", extra="ignore")

    database_url: str = ""
    api_key: str = DEV_API_KEY
    default_warehouse: str | None = None
    default_warehouse_id: str = "default"
    model_path: str = "models"  # a folder (its neuradp-baseline.pt is the default) or one model file
    solver_time_limit_s: float = Field(1.0, gt=0)
    log_level: str = "info"
    max_body_bytes: int = Field(2_000_000, gt=0)
    stream_queue: int = Field(64, gt=0)
    log_format: Literal["auto", "json", "text"] = "auto"
    metrics_require_key: bool = True

    @field_validator("log_level")
    @classmethod
    def _level(cls, v: str) -> str:
        v = v.lower()
        if v not in ("critical", "error", "warning", "info", "debug"):
            raise ValueError("log_level must be one of critical, error, warning, info, debug")
        return v

    def resolved_database_url(self) -> str:
        """The configured URL, or the project default (``var/dispatch.db`` under the working directory)."""
        if self.database_url.strip():
            return self.database_url.strip()
        from app.db.session import default_database_url

        return default_database_url()

    def default_warehouse_config(self) -> dict[str, Any] | None:
        """The default warehouse definition (parsed JSON), or None when none is configured."""
        raw = (self.default_warehouse or "").strip()
        if not raw:
            return None
        text = raw if raw.startswith("{") else Path(raw).read_text()
        data = json.loads(text)
        if not isinstance(data, dict):
            raise ValueError("DISPATCH_DEFAULT_WAREHOUSE must hold a JSON object")
        return data
