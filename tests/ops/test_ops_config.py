"""Configuration in one place: only app/settings.py reads the environment, and docs/api.md lists every variable."""

from __future__ import annotations

import ast
import re
from pathlib import Path

from app.settings import Environment, Settings

ROOT = Path(__file__).resolve().parents[2]


def _env_reads(path: Path) -> list[str]:
    """Every ``os.environ``, ``os.getenv``, ``os.putenv`` and ``envvar=`` in a Python file, as ``file:line``."""
    tree = ast.parse(path.read_text(), filename=str(path))
    hits = []
    for node in ast.walk(tree):
        environ = (
            isinstance(node, ast.Attribute)
            and isinstance(node.value, ast.Name)
            and node.value.id == "os"
            and node.attr in ("environ", "getenv", "environb")
        )
        imported = (
            isinstance(node, ast.ImportFrom)
            and node.module == "os"
            and any(a.name in ("environ", "getenv") for a in node.names)
        )
        envvar = isinstance(node, ast.keyword) and node.arg == "envvar"
        if environ or imported or envvar:
            hits.append(f"{path.relative_to(ROOT)}:{getattr(node, 'lineno', 0)}")
    return hits


def test_only_the_settings_module_reads_the_environment() -> None:
    """No module of app/, sim_client/ or migrations/ but app/settings.py reads an environment variable."""
    files = [p for d in ("app", "sim_client", "migrations") for p in (ROOT / d).rglob("*.py")]
    assert len(files) > 20
    hits = [h for p in files if p != ROOT / "app" / "settings.py" for h in _env_reads(p)]
    assert hits == []


def test_every_variable_is_in_the_one_table_of_docs_api() -> None:
    """docs/api.md's configuration table names exactly the DISPATCH_* variables that Settings and Environment read."""
    text = (ROOT / "docs" / "api.md").read_text()
    documented = set(re.findall(r"^\| `(DISPATCH_[A-Z0-9_]+)` \|", text, flags=re.M))
    fields = set(Settings.model_fields) | set(Environment.model_fields)
    assert documented == {f"DISPATCH_{f.upper()}" for f in fields}
