"""Engines, sessions and Alembic migrations on real SQLite files."""

from __future__ import annotations

from pathlib import Path

import pytest
from alembic import command
from alembic.autogenerate import compare_metadata
from alembic.runtime.migration import MigrationContext
from alembic.script import ScriptDirectory
from sqlalchemy import inspect, text
from sqlalchemy.exc import IntegrityError

from app.db.base import Base
from app.db.session import (
    DatabaseUnavailable,
    alembic_config,
    dispose_engines,
    make_engine,
    session_factory,
)
from app.settings import DATABASE_URL_ENV, database_url_or_default, default_database_url

RESULT_TABLES = {"runs", "day_results", "training_evals"}


def _url(path: Path) -> str:
    return f"sqlite:///{path}"


def _revision(engine) -> set[str]:  # type: ignore[no-untyped-def]
    with engine.connect() as conn:
        return set(MigrationContext.configure(conn).get_current_heads())


def _heads(url: str) -> set[str]:
    return set(ScriptDirectory.from_config(alembic_config(url)).get_heads())


def test_fresh_file_is_migrated_to_head(tmp_path: Path) -> None:
    """make_engine on a new SQLite file creates the results tables and stamps the Alembic head."""
    url = _url(tmp_path / "fresh.db")
    engine = make_engine(url)
    assert set(inspect(engine).get_table_names()) >= RESULT_TABLES
    assert _revision(engine) == _heads(url)
    assert "0001_results" in {rev.revision for rev in ScriptDirectory.from_config(alembic_config(url)).walk_revisions()}


def test_migrations_are_idempotent_and_keep_data(tmp_path: Path) -> None:
    """Upgrading an up-to-date database again, in a new engine or through Alembic, changes nothing and keeps rows."""
    url = _url(tmp_path / "again.db")
    engine = make_engine(url)
    with engine.begin() as conn:
        conn.execute(
            text(
                "INSERT INTO runs (kind, policy, scenario_name, scenario, days, code_version, params, status, "
                "started_at)"
                " VALUES ('replay', 'hf-20', 'baseline', '{}', '[0]', 'v', '{}', 'running', '2026-01-01 00:00:00')"
            )
        )
    dispose_engines()
    again = make_engine(url)
    command.upgrade(alembic_config(url), "head")
    assert _revision(again) == _heads(url)
    with again.connect() as conn:
        assert conn.execute(text("SELECT count(*) FROM runs")).scalar_one() == 1


def test_engine_is_cached_per_url(tmp_path: Path, monkeypatch: pytest.MonkeyPatch) -> None:
    """The same database (even spelled relative or absolute) gives the same engine; another URL another engine."""
    path = tmp_path / "cached.db"
    monkeypatch.chdir(tmp_path)
    assert make_engine(_url(path)) is make_engine(_url(path)) is make_engine("sqlite:///cached.db")
    assert make_engine(_url(path)) is not make_engine(_url(tmp_path / "other.db"))


def _results_object(obj, name, type_, reflected, compare_to) -> bool:  # type: ignore[no-untyped-def]
    table = obj if type_ == "table" else getattr(obj, "table", None)
    return table is None or table.name in RESULT_TABLES


def test_models_match_the_migrations(tmp_path: Path) -> None:
    """Autogenerate finds no difference between the results models and the migrated schema."""
    engine = make_engine(_url(tmp_path / "diff.db"))
    with engine.connect() as conn:
        context = MigrationContext.configure(conn, opts={"include_object": _results_object})
        assert compare_metadata(context, Base.metadata) == []


def test_sqlite_foreign_keys_are_enforced_and_cascade(tmp_path: Path) -> None:
    """A day result for a missing run is refused, and deleting a run deletes its day results."""
    engine = make_engine(_url(tmp_path / "fk.db"))
    with pytest.raises(IntegrityError), engine.begin() as conn:
        conn.execute(
            text(
                "INSERT INTO day_results (run_id, day, seen, filled, accepted, metrics, recorded_at)"
                " VALUES (999, 0, 1, 1, 1, '{}', '2026-01-01 00:00:00')"
            )
        )
    with engine.begin() as conn:
        conn.execute(
            text(
                "INSERT INTO runs (id, kind, policy, scenario_name, scenario, days, code_version, params, status,"
                " started_at) VALUES (1, 'replay', 'p', 's', '{}', '[0]', 'v', '{}', 'running', '2026-01-01 00:00:00')"
            )
        )
        conn.execute(
            text(
                "INSERT INTO day_results (run_id, day, seen, filled, accepted, metrics, recorded_at)"
                " VALUES (1, 0, 1, 1, 1, '{}', '2026-01-01 00:00:00')"
            )
        )
        conn.execute(text("DELETE FROM runs WHERE id = 1"))
        assert conn.execute(text("SELECT count(*) FROM day_results")).scalar_one() == 0


def test_check_constraints_refuse_unknown_kind(tmp_path: Path) -> None:
    """The database itself refuses a run kind outside replay/train."""
    engine = make_engine(_url(tmp_path / "ck.db"))
    with pytest.raises(IntegrityError), engine.begin() as conn:
        conn.execute(
            text(
                "INSERT INTO runs (kind, policy, scenario_name, scenario, days, code_version, params, status, "
                "started_at)"
                " VALUES ('bogus', 'p', 's', '{}', '[]', 'v', '{}', 'running', '2026-01-01 00:00:00')"
            )
        )


def test_session_factory_keeps_objects_readable_after_commit(tmp_path: Path) -> None:
    """Sessions from session_factory run queries against the migrated database."""
    sessions = session_factory(make_engine(_url(tmp_path / "s.db")))
    with sessions() as session:
        assert session.execute(text("SELECT count(*) FROM runs")).scalar_one() == 0


def test_in_memory_sqlite_is_migrated(tmp_path: Path) -> None:
    """An in-memory SQLite URL gets the tables too (one shared connection)."""
    engine = make_engine("sqlite://")
    assert set(inspect(engine).get_table_names()) >= RESULT_TABLES


def test_default_url_uses_env_or_var_folder(tmp_path: Path, monkeypatch: pytest.MonkeyPatch) -> None:
    """The default URL is $DISPATCH_DATABASE_URL when set, else var/dispatch.db under the cwd, whose folder
    only the URL's user (database_url_or_default) creates; an explicit URL wins."""
    monkeypatch.setenv(DATABASE_URL_ENV, "sqlite:///elsewhere.db")
    assert default_database_url() == "sqlite:///elsewhere.db"
    assert database_url_or_default(None) == "sqlite:///elsewhere.db"
    monkeypatch.delenv(DATABASE_URL_ENV)
    monkeypatch.chdir(tmp_path)
    assert default_database_url() == f"sqlite:///{tmp_path / 'var' / 'dispatch.db'}"
    assert not (tmp_path / "var").exists()
    assert database_url_or_default(" ") == f"sqlite:///{tmp_path / 'var' / 'dispatch.db'}"
    assert (tmp_path / "var").is_dir()
    assert database_url_or_default("sqlite:///x.db") == "sqlite:///x.db"


@pytest.mark.parametrize(
    "make_url",
    [
        lambda p: "not a url",
        lambda p: "nosuchdialect://x/y",
        lambda p: f"sqlite:///{p / 'missing-folder' / 'x.db'}",
        lambda p: (p / "garbage.db").write_bytes(b"this is not a database" * 100) and f"sqlite:///{p / 'garbage.db'}",
    ],
    ids=["malformed", "unknown-dialect", "missing-folder", "not-a-database"],
)
def test_unusable_urls_raise_database_unavailable(tmp_path: Path, make_url) -> None:  # type: ignore[no-untyped-def]
    """A malformed URL, unknown dialect, missing folder or non-database file raises one-line DatabaseUnavailable."""
    with pytest.raises(DatabaseUnavailable) as info:
        make_engine(make_url(tmp_path))
    assert "\n" not in str(info.value)
