"""Every environment variable of the project is read here, and only here: ``Settings`` (the service)
and ``Environment`` (the simulator, ``sim_client watch``/``serve``, ``alembic``, the results
database), both from ``DISPATCH_*`` variables or a ``.env`` file. The one table of them, with
defaults and meanings, is in docs/api.md ("Start it")."""

from __future__ import annotations

import json
import os
from pathlib import Path
from typing import Any, Literal

from pydantic import Field, ValidationError, field_validator
from pydantic_settings import BaseSettings, SettingsConfigDict

import app

DATABASE_URL_ENV = "DISPATCH_DATABASE_URL"
#: the default database file, under the working directory the program starts in
DEFAULT_DB_RELATIVE_PATH = Path("var") / "dispatch.db"


def shipped_models_dir() -> Path:
    """The project's ``models/`` folder, found from the installed package (wherever the program starts)."""
    return Path(app.__file__).resolve().parent.parent / "models"


class SettingsError(ValueError):
    """The environment does not configure a service that may start (one line, no traceback)."""


class Settings(BaseSettings):
    """Everything the service reads from its environment."""

    model_config = SettingsConfigDict(env_prefix="DISPATCH_", env_file=".env", extra="ignore")

    database_url: str = ""
    api_key: str = Field(repr=False)  # no default: an unset or blank key refuses the start
    default_warehouse: str | None = None
    default_warehouse_id: str = "default"
    #: NeurADP's models: a folder (its neuradp-baseline.pt is the default) or one model file
    model_path: str = Field(default_factory=lambda: str(shipped_models_dir()))
    solver_time_limit_s: float = Field(1.0, gt=0)
    reproducible: bool = True  # the ILP's search bounded by work (same request, same answer), else by the clock
    log_level: str = "info"
    max_body_bytes: int = Field(2_000_000, gt=0)
    stream_queue: int = Field(64, gt=0)
    log_format: Literal["auto", "json", "text"] = "auto"
    metrics_require_key: bool = True
    decision_threads: int = Field(4, ge=1, le=64)
    decision_mode: Literal["auto", "process", "thread"] = "auto"
    decision_processes: int = Field(0, ge=0, le=64)  # 0: one per CPU core, at most decision_threads
    decision_nice: int = Field(5, ge=0, le=19)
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

    def resolved_decision_mode(self, served: bool) -> Literal["process", "thread"]:
        """``process`` or ``thread``: ``auto`` is ``process`` for a service served over HTTP (``uvicorn
        app.main:app``, ``sim_client serve``), ``thread`` for an app embedded in another program's process."""
        if self.decision_mode == "auto":
            return "process" if served else "thread"
        return self.decision_mode

    def resolved_decision_processes(self) -> int:
        """How many decision worker processes: ``decision_processes``, or when 0 one per CPU core, at most
        ``decision_threads`` (each epoch in a worker holds one of those threads: more workers would idle)."""
        return self.decision_processes or max(1, min(os.cpu_count() or 1, self.decision_threads))

    def resolved_database_url(self) -> str:
        """The configured URL, or the project default (``var/dispatch.db`` under the working directory, its
        folder created)."""
        return database_url_or_default(self.database_url)

    def resolved_model_path(self) -> Path:
        """``DISPATCH_MODEL_PATH`` (a folder or one model file), or the shipped models when it is blank."""
        return Path(self.model_path) if self.model_path.strip() else shipped_models_dir()

    def default_warehouse_config(self) -> dict[str, Any] | None:
        """The default warehouse definition (parsed JSON), or None when none is configured.

        An unreadable file, bad JSON or anything but an object is a :class:`SettingsError`."""
        raw = (self.default_warehouse or "").strip()
        if not raw:
            return None
        try:
            text = raw if raw.startswith("{") else Path(raw).read_text()
        except OSError as exc:
            raise SettingsError(f"DISPATCH_DEFAULT_WAREHOUSE: {raw} cannot be read ({exc.strerror or exc})") from None
        try:
            data = json.loads(text)
        except ValueError as exc:
            raise SettingsError(f"DISPATCH_DEFAULT_WAREHOUSE: not valid JSON ({exc})") from None
        if not isinstance(data, dict):
            raise SettingsError(
                "DISPATCH_DEFAULT_WAREHOUSE must hold a JSON object (inline, or the path of a file holding one)"
            )
        return data


class Environment(BaseSettings):
    """The ``DISPATCH_*`` variables the other programs read (the simulator, ``sim_client watch``/``serve``,
    ``alembic``, the results database): the same names and ``.env`` file as ``Settings``, every field
    optional, so a client never fails on a service-only setting. The only other place that reads them
    is ``Settings`` itself."""

    model_config = SettingsConfigDict(env_prefix="DISPATCH_", env_file=".env", extra="ignore")

    database_url: str = ""
    api_key: str | None = None
    log_level: str = "info"


def environment() -> Environment:
    """The ``DISPATCH_*`` environment as it is now (read on each call, never cached)."""
    return Environment()


def default_database_url() -> str:
    """``$DISPATCH_DATABASE_URL`` if set, else the SQLite file ``var/dispatch.db`` under the working directory
    (the folder is not created here: :func:`database_url_or_default` does, when it uses this file)."""
    env = environment().database_url.strip()
    if env:
        return env
    return f"sqlite:///{Path.cwd() / DEFAULT_DB_RELATIVE_PATH}"


def database_url_or_default(url: str | None) -> str:
    """``url`` when given (not blank), else :func:`default_database_url`; the folder of the default
    ``var/dispatch.db`` is created when that file is the one used."""
    if url and url.strip():
        return url.strip()
    if not environment().database_url.strip():
        (Path.cwd() / DEFAULT_DB_RELATIVE_PATH).parent.mkdir(parents=True, exist_ok=True)
    return default_database_url()


def export_api_key(key: str) -> None:
    """Put ``DISPATCH_API_KEY`` into this process's environment, for the service ``sim_client serve --dev``
    starts (uvicorn builds the app from the environment)."""
    os.environ["DISPATCH_API_KEY"] = key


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
                    reasons.append(
                        "DISPATCH_API_KEY is not set: export a secret key (or run `sim_client serve --dev` for a "
                        "throw-away one)"
                    )
                else:
                    reasons.append(f"DISPATCH_API_KEY is refused: {e['msg'].removeprefix('Value error, ')}")
            else:
                reasons.append(f"DISPATCH_{field.upper()}: {e['msg']}")
        raise SettingsError("; ".join(reasons)) from None
