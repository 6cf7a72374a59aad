"""The round-trip tail's fixes keep the answers: the warm-up (app.engine.warmup) and the WAL checkpointer
(app.wal_checkpoint)."""

from __future__ import annotations

import gc
import time
from pathlib import Path
from typing import Any

import pytest
from sqlalchemy import text

from app.db.session import make_engine
from app.engine.config import build_config
from app.engine.core import EngineState, EpochInput, OrderIn, WarehouseEngine
from app.engine.provider import PolicyProvider
from app.engine.warmup import FLEET, warm_config, warm_provider
from app.main import tune_sqlite
from app.settings import Settings
from app.wal_checkpoint import start_checkpointer

#: three epochs of a warehouse other than the warm-up's (its own orders and times)
EPOCHS = [
    EpochInput(0, 0.0, (OrderIn("a", 33), OrderIn("b", 47, human_only=True))),
    EpochInput(1, 5.0, (OrderIn("c", 18), OrderIn("d", 25), OrderIn("e", 66))),
    EpochInput(2, 10.0, (OrderIn("f", 72, deadline=22.0), OrderIn("g", 84))),
]


def _provider(tmp_path: Path) -> PolicyProvider:
    return PolicyProvider(Settings(database_url=f"sqlite:///{tmp_path / 'unused.db'}", api_key="k"))


def _day(provider: PolicyProvider, policy: str) -> list[dict[str, Any]]:
    cfg = build_config({"id": "dc-1", "layout": "grid-10x10", "fleet": FLEET, "policy": {"name": policy}})
    box = provider.get(cfg.policy, provider.model_for(cfg), cfg.time_limit_s)
    eng = WarehouseEngine(cfg, box, EngineState(cfg.fleet, {}))
    out = []
    for inp in EPOCHS:
        result = eng.step(inp)
        eng.state = result.state
        answer = dict(result.response)
        answer["solve"] = {k: v for k, v in answer["solve"].items() if k != "solve_ms"}
        out.append(answer)
    return out


@pytest.mark.parametrize("policy", ["myopic-ilp", "neuradp"])
def test_a_warmed_up_provider_answers_as_a_cold_one(tmp_path: Path, policy: str) -> None:
    """After the warm-up the provider holds the policy a grid-10x10 warehouse gets (built once), and that
    policy answers the same epochs exactly as one that never decided before."""
    warm = _provider(tmp_path)
    took = warm_provider(warm, (policy,))
    assert set(took) == {policy}, took
    cfg = warm_config(policy)
    before = warm.get(cfg.policy, warm.model_for(cfg), cfg.time_limit_s)
    assert _day(warm, policy) == _day(_provider(tmp_path), policy)
    assert warm.get(cfg.policy, warm.model_for(cfg), cfg.time_limit_s) is before


def test_the_warm_up_skips_a_policy_it_cannot_build(tmp_path: Path) -> None:
    """A NeurADP model folder without the model is skipped by the warm-up (the warehouse that needs it reports it)."""
    empty = tmp_path / "models"
    empty.mkdir()
    provider = PolicyProvider(Settings(database_url="sqlite://", api_key="k", model_path=str(empty)))
    assert set(warm_provider(provider)) == {"myopic-ilp"}


def test_the_checkpointer_empties_the_wal_in_the_background(tmp_path: Path) -> None:
    """Commits on a SQLite file leave their pages in the WAL; the checkpointer's thread copies them into the
    database file without anyone asking, and stops when told."""
    engine = make_engine(f"sqlite:///{tmp_path / 'wal.db'}")
    tune_sqlite(engine)
    with engine.begin() as conn:
        conn.execute(text("CREATE TABLE blob (id INTEGER PRIMARY KEY, data BLOB)"))
    wal = start_checkpointer(engine, interval_s=0.05)
    assert wal is not None
    try:
        for i in range(50):
            with engine.begin() as conn:
                conn.execute(text("INSERT INTO blob (id, data) VALUES (:i, :d)"), {"i": i, "d": b"x" * 8000})
        deadline = time.monotonic() + 10
        while time.monotonic() < deadline and not (wal.last is not None and wal.last[1] == wal.last[2] > 0):
            time.sleep(0.05)
        assert wal.last is not None and wal.last[1] == wal.last[2] > 0, wal.last
    finally:
        wal.stop()
    assert not wal.alive


def test_no_checkpointer_for_an_in_memory_database() -> None:
    """Only a SQLite file has a WAL to checkpoint: an in-memory database gets no thread."""
    assert start_checkpointer(make_engine("sqlite://")) is None


def test_what_a_policy_box_builds_is_frozen_out_of_the_collector(tmp_path: Path) -> None:
    """Building a policy (its model, torch's modules) moves what is alive into the collector's permanent
    generation, so a later full collection does not scan it."""
    provider = _provider(tmp_path)
    cfg = warm_config("neuradp")
    gc.collect()
    before = gc.get_freeze_count()
    provider.get(cfg.policy, provider.model_for(cfg), 0.75)  # a time limit no other test's box has
    assert gc.get_freeze_count() > before
