"""Helpers shared by the service and operations tests: a small fleet, a free port, the repository root."""

from __future__ import annotations

from pathlib import Path
from typing import Any

from app.launch import free_port

__all__ = ["ROOT", "fleet", "free_port"]

ROOT = Path(__file__).resolve().parents[1]


def fleet(humans: int = 2, agvs: int = 2) -> list[dict[str, Any]]:
    """A small fleet on the grid-10x10 preset (shelf nodes 11..88)."""
    out: list[dict[str, Any]] = [{"id": f"h{i}", "kind": "human", "node": 11 + i} for i in range(humans)]
    out += [{"id": f"a{i}", "kind": "agv", "node": 21 + i, "battery": 90.0} for i in range(agvs)]
    return out
