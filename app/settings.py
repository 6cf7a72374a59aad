"""Service settings, read from ``DISPATCH_*`` environment variables (or a ``.env`` file).

| variable | default | meaning |
|---|---|---|
| ``DISPATCH_DATABASE_URL`` | ``sqlite:///./var/dispatch.db`` | any SQLAlchemy URL; migrated to head at start-up |
| ``DISPATCH_API_KEY`` | none: required | the key every request but health/readiness/docs must send (header ``X-API-Key`` or ``Authorization: Bearer``; the WebSocket also takes an ``api_key`` query); unset or blank, the service refuses to start |
| ``DISPATCH_DEFAULT_WAREHOUSE`` | unset | a warehouse definition (JSON text or a path to a JSON file) created at start-up if missing, served by ``POST /epoch`` |
| ``DISPATCH_DEFAULT_WAREHOUSE_ID`` | ``default`` | the id of that warehouse |
| ``DISPATCH_MODEL_PATH`` | ``models`` | where NeurADP value models are looked up (a file, or a folder holding them) |
| ``DISPATCH_SOLVER_TIME_LIMIT_S`` | ``1.0`` | the assignment ILP's time limit per epoch; past it the policy falls back (flagged) |
| ``DISPATCH_LOG_LEVEL`` | ``info`` | logging level |
| ``DISPATCH_MAX_BODY_BYTES`` | ``2000000`` | requests with a larger body are refused with 413 |
| ``DISPATCH_STREAM_QUEUE`` | ``64`` | messages buffered per WebSocket subscriber before the oldest are dropped |
| ``DISPATCH_DECISION_THREADS`` | ``4`` | worker threads that decide epochs and build layouts (off the event loop); one epoch per warehouse at a time |
| ``DISPATCH_SWITCH_INTERVAL_MS`` | ``1.0`` | the interpreter's thread switch interval (Python's default: 5): how long a deciding thread may keep the GIL while the event loop waits for it |
"""

from __future__ import annotations

import json
from pathlib import Path
from typing import Any

from pydantic import Field, ValidationError, field_validator
from pydantic_settings import BaseSettings, SettingsConfigDict


class SettingsError(ValueError):
    """The environment does not configure a service that may start (one line, no traceback)."""


class Settings(BaseSettings):
    """Everything the service reads from its environment."""

    model_config = SettingsConfigDict(env_prefix="DISPATCH_", env_file=".env", extra="ignore")

    database_url: str = ""
    api_key: str = Field(repr=False)  # no default: an unset or blank key refuses the start
    default_warehouse: str | None = None
    default_warehouse_id: str = "default"
    model_path: str = "models"  # a folder (its neuradp-baseline.pt is the default) or one model file
    solver_time_limit_s: float = Field(1.0, gt=0)
    log_level: str = "info"
    max_body_bytes: int = Field(2_000_000, gt=0)
    stream_queue: int = Field(64, gt=0)
    decision_threads: int = Field(4, ge=1, le=64)
    switch_interval_ms: float = Field(1.0, gt=0, le=100)

    @field_validator("api_key")
    @classmethod
    def _key(cls, v: str) -> str:
        if not v.strip():
            raise ValueError("DISPATCH_API_KEY is blank")
        if v != v.strip():
            raise ValueError("DISPATCH_API_KEY has leading or trailing whitespace")
        return v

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


def load_settings(**overrides: Any) -> Settings:
    """``Settings()`` from the environment, or :class:`SettingsError` with a one-line reason."""
    try:
        return Settings(**overrides)
    except ValidationError as exc:
        reasons = []
        for e in exc.errors():
            field = ".".join(str(p) for p in e["loc"]) or "settings"
            if field == "api_key":
                if e["type"] == "missing":
                    reasons.append("DISPATCH_API_KEY is not set: export a secret key (or run `sim_client serve --dev` for a throw-away one)")
                else:
                    reasons.append(f"DISPATCH_API_KEY is refused: {e['msg'].removeprefix('Value error, ')}")
            else:
                reasons.append(f"DISPATCH_{field.upper()}: {e['msg']}")
        raise SettingsError("; ".join(reasons)) from None
