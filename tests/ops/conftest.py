"""Fixtures of the operations tests: their settings on ``db_url`` (SQLite and PostgreSQL); ``app`` and
``client`` come from tests/conftest.py."""

from __future__ import annotations

import pytest
from ops_helpers import settings as ops_settings

from app.settings import Settings


@pytest.fixture
def settings(db_url: str) -> Settings:
    """The operations tests' settings (their API key) on the test's database."""
    return ops_settings(db_url)
