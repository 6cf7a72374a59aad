"""The code version stamped on runs and models: package version, plus the git commit when there is one."""

from __future__ import annotations

import functools
import subprocess
from importlib import metadata
from pathlib import Path

PACKAGE_NAME = "agv-dispatch"
REPO_ROOT = Path(__file__).resolve().parent.parent


def package_version() -> str:
    """The installed package's version, or ``0+unknown`` when it is not installed."""
    try:
        return metadata.version(PACKAGE_NAME)
    except Exception:
        return "0+unknown"


def _git(*args: str) -> str | None:
    try:
        done = subprocess.run(
            ["git", "-C", str(REPO_ROOT), *args],
            capture_output=True,
            text=True,
            timeout=5,
            check=False,
        )
    except Exception:
        return None
    return done.stdout.strip() if done.returncode == 0 else None


@functools.cache
def code_version() -> str:
    """``<version>+<short commit>`` with ``+dirty`` when the tree has changes, or ``<version>`` without git.

    Never raises: any failure of git (missing, not a repository, timeout) gives the bare version.
    """
    version = package_version()
    try:
        if not (REPO_ROOT / ".git").exists():
            return version
        commit = _git("rev-parse", "--short", "HEAD")
        if not commit:
            return version
        status = _git("status", "--porcelain")
        dirty = "+dirty" if status else ""  # unknown status (None) or a clean tree (""): not marked
        return f"{version}+{commit}{dirty}"
    except Exception:
        return version
