"""Logging: one JSON object per line (for log shippers), or plain text on a terminal.

``configure(level, fmt)``: ``fmt`` is ``json``, ``text`` or ``auto`` (JSON unless stderr is a
terminal). A JSON line holds ``ts`` (UTC, ISO 8601), ``level``, ``logger``, ``msg`` and every field
the call passed in ``extra`` (the per-epoch line: warehouse, epoch, policy, ms, counts).
"""

from __future__ import annotations

import json
import logging
import sys
from datetime import UTC, datetime
from typing import Any

_STANDARD = set(logging.LogRecord("", 0, "", 0, "", None, None).__dict__) | {"message", "asctime", "taskName"}
TEXT_FORMAT = "%(asctime)s %(levelname)s %(name)s: %(message)s"


class JsonFormatter(logging.Formatter):
    """A log record as one line of JSON, with the fields given in ``extra``."""

    def format(self, record: logging.LogRecord) -> str:
        out: dict[str, Any] = {
            "ts": datetime.fromtimestamp(record.created, UTC).isoformat(timespec="milliseconds"),
            "level": record.levelname.lower(),
            "logger": record.name,
            "msg": record.getMessage(),
        }
        for key, value in record.__dict__.items():
            if key not in _STANDARD and not key.startswith("_"):
                out[key] = value
        if record.exc_info:
            out["exc"] = self.formatException(record.exc_info)
        return json.dumps(out, default=str, separators=(",", ":"))


def use_json(fmt: str, stream: Any = None) -> bool:
    """Whether ``fmt`` (json, text, auto) means JSON for this stream (auto: JSON unless it is a terminal)."""
    if fmt == "json":
        return True
    if fmt == "text":
        return False
    stream = stream if stream is not None else sys.stderr
    isatty = getattr(stream, "isatty", None)
    return not (callable(isatty) and isatty())


def configure(level: str, fmt: str = "auto", stream: Any = None) -> None:
    """Install one handler on the root logger (replacing earlier ones) in the chosen format."""
    stream = stream if stream is not None else sys.stderr
    handler = logging.StreamHandler(stream)
    handler.setFormatter(JsonFormatter() if use_json(fmt, stream) else logging.Formatter(TEXT_FORMAT))
    root = logging.getLogger()
    for old in list(root.handlers):
        if getattr(old, "_dispatch", False):
            root.removeHandler(old)
    handler._dispatch = True  # type: ignore[attr-defined]
    root.addHandler(handler)
    root.setLevel(level.upper())
    logging.getLogger("dispatch").setLevel(level.upper())
