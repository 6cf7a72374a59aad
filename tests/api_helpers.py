"""Helpers shared by the service and operations tests: a small fleet, a free port, the repository root."""

from __future__ import annotations

import socket
from pathlib import Path
from typing import Any

ROOT = Path(__file__).resolve().parents[1]


def fleet(humans: int = 2, agvs: int = 2) -> list[dict[str, Any]]:
    """A small fleet on the grid-10x10 preset (shelf nodes 11..88)."""
    out: list[dict[str, Any]] = [{"id": f"h{i}", "kind": "human", "node": 11 + i} for i in range(humans)]
    out += [{"id": f"a{i}", "kind": "agv", "node": 21 + i, "battery": 90.0} for i in range(agvs)]
    return out


def free_port() -> int:
    """A TCP port on 127.0.0.1 that was free a moment ago."""
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return int(s.getsockname()[1])
