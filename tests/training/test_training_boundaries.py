"""Where training lives: outside the service, and the service never imports the simulator client."""

from __future__ import annotations

import ast
from pathlib import Path

APP = Path(__file__).resolve().parents[2] / "app"


def _imports(path: Path) -> set[str]:
    names: set[str] = set()
    for node in ast.walk(ast.parse(path.read_text(), filename=str(path))):
        if isinstance(node, ast.Import):
            names.update(a.name for a in node.names)
        elif isinstance(node, ast.ImportFrom) and node.module and node.level == 0:
            names.add(node.module)
    return names


def test_app_never_imports_sim_client() -> None:
    """No module under app/ imports sim_client (top-level or inside a function)."""
    files = sorted(APP.rglob("*.py"))
    assert len(files) > 20
    offenders = {
        str(p.relative_to(APP.parent)): sorted(n for n in _imports(p) if n.split(".")[0] == "sim_client") for p in files
    }
    assert {k: v for k, v in offenders.items() if v} == {}


def test_trainer_is_not_in_the_service() -> None:
    """The training loop, replay buffer and targets are not modules of app/ any more."""
    assert not (APP / "policies" / "neuradp" / "training.py").exists()
    for p in APP.rglob("*.py"):
        text = p.read_text()
        assert "ReplayBuffer" not in text and "class Trainer" not in text, p
