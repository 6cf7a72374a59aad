"""What goes on the wire: the JSON an answer is sent as, and the hash that identifies a request body."""

from __future__ import annotations

import hashlib
import json
from collections.abc import Mapping
from typing import Any


def request_hash(body: Mapping[str, Any]) -> str:
    """A stable hash of a request body (canonical JSON)."""
    return hashlib.sha256(json.dumps(body, sort_keys=True, separators=(",", ":")).encode()).hexdigest()


def encode(answer: Mapping[str, Any]) -> bytes:
    """The answer as the JSON the API sends."""
    return json.dumps(answer, separators=(",", ":"), allow_nan=False).encode()
