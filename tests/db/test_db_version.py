"""The code version stamp recorded on every run."""

from __future__ import annotations

import pytest

from app import version


def test_code_version_starts_with_the_package_version() -> None:
    """code_version is the package version, followed by the git commit when the repository has one."""
    version.code_version.cache_clear()
    stamp = version.code_version()
    assert stamp.startswith(version.package_version())
    if (version.REPO_ROOT / ".git").exists():
        commit = stamp.split("+")[1]
        assert len(commit) >= 4 and all(c in "0123456789abcdef" for c in commit)


def test_code_version_without_git_is_the_bare_version(monkeypatch: pytest.MonkeyPatch) -> None:
    """Without a git executable code_version returns the package version and does not raise."""
    monkeypatch.setenv("PATH", "")
    version.code_version.cache_clear()
    try:
        assert version.code_version() == version.package_version()
    finally:
        version.code_version.cache_clear()
