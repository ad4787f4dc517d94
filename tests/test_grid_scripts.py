"""The grid scripts in ``scripts/grids/`` (the long studies docs/ describe) start from any working
folder: each trains with its own checkout's code (``use_code.sh``), makes its results folders
and names them absolutely before it goes there, and its grid command is one the CLI accepts."""

from __future__ import annotations

import os
import subprocess
import sys
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parent.parent
SCRIPTS = ROOT / "scripts" / "grids"


def _script(name: str, *args: str, cwd: Path, **env: str) -> subprocess.CompletedProcess[str]:
    # The test's interpreter first on PATH, as an activated venv puts it; no VENV given.
    path = f"{Path(sys.executable).parent}{os.pathsep}{os.environ.get('PATH', '')}"
    return subprocess.run(["bash", str(SCRIPTS / name), *args], cwd=cwd, capture_output=True,
                          text=True, timeout=300,
                          env={**os.environ, "PATH": path, "PYTHONPATH": "/nonexistent", **env})


@pytest.mark.slow
def test_the_slide_table_plans_its_63_jobs_in_a_folder_named_from_the_callers_folder(
        tmp_path: Path) -> None:
    """``OUT=table`` from another folder: the grid plans there (not under the checkout it runs
    from), with this checkout's code, every arm at three seeds and nine primitives."""
    done = _script("slide_table.sh", "--dry-run", cwd=tmp_path, OUT="table")
    assert done.returncode == 0, done.stderr[-2000:]
    out = done.stdout + done.stderr
    assert "63 jobs (9 primitives)" in out, out[-2000:]
    assert f"{tmp_path}/table/slide_env-3_dmf3-mgr_s2_slide_" in out
    assert f"{tmp_path}/table/primitives/slide/p1/" in out
    assert not (ROOT / "table").exists()


@pytest.mark.slow
@pytest.mark.parametrize("name, folders", [
    ("fair_chance.sh", ["OUT"]), ("cross_machine.sh", ["OUT"]),
    ("slide_pilot.sh", ["OUT", "SCREEN_OUT"]),
])
def test_a_grid_script_makes_its_folders_then_names_its_parts(name: str, folders: list[str],
                                                              tmp_path: Path) -> None:
    """An unknown part is exit 2 and the usage line, after the folders (relative to the caller's
    folder) are made; nothing trains."""
    done = _script(name, "no-such-part", cwd=tmp_path, **{v: f"rel-{v}" for v in folders})
    assert done.returncode == 2 and done.stderr.startswith("usage: "), done.stderr
    assert sorted(p.name for p in tmp_path.iterdir()) == sorted(f"rel-{v}" for v in folders)
    assert not list(tmp_path.glob("rel-*/*_s[0-9]_*"))  # no run folder
