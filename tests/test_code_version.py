"""The code version a run records: commit, and ``.dirty`` only for changes to the package."""

from __future__ import annotations

import shutil
import subprocess
from pathlib import Path

import pytest

from dmfbench import __version__
from dmfbench.experiments.provenance import source_version

pytestmark = pytest.mark.skipif(shutil.which("git") is None, reason="git is not installed")


def _git(repo: Path, *args: str) -> str:
    return subprocess.run(["git", "-c", "user.name=t", "-c", "user.email=t@t", *args], cwd=repo,
                          check=True, capture_output=True, text=True).stdout.strip()


def test_only_package_changes_mark_the_version_dirty(tmp_path: Path) -> None:
    package, docs = tmp_path / "pkg", tmp_path / "docs"
    package.mkdir()
    docs.mkdir()
    (package / "code.py").write_text("x = 1\n")
    (docs / "curve.csv").write_text("a\n")
    _git(tmp_path, "init", "-q")
    _git(tmp_path, "add", ".")
    _git(tmp_path, "commit", "-q", "-m", "first")
    commit = _git(tmp_path, "rev-parse", "--short", "HEAD")
    assert source_version(package) == f"{__version__}+g{commit}"
    (docs / "curve.csv").write_text("a\nb\n")  # what the learning harness does between runs
    assert source_version(package) == f"{__version__}+g{commit}"
    (package / "code.py").write_text("x = 2\n")
    assert source_version(package) == f"{__version__}+g{commit}.dirty"


def test_outside_git_the_version_is_the_package_version(tmp_path: Path) -> None:
    assert source_version(tmp_path) == __version__
