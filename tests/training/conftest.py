"""Fixtures for the training tests: a tiny warehouse (one hour, one human and one AGV)."""

from __future__ import annotations

import pytest

from app.domain.params import BASELINE
from app.domain.warehouse import Warehouse


@pytest.fixture(scope="session")
def tiny() -> Warehouse:
    return Warehouse.from_scenario(BASELINE.replace(name="tiny", humans=1, agvs=1, horizon_minutes=60.0))
