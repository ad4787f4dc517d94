"""``scripts/grids/ship_runs.sh`` ships what a grid has finished: its records exported, their
report regenerated, the README's quoted blocks synced, and one commit of exactly those paths.

It runs here in a repository of its own (a copy of the script and of ``scripts/sync_readme.py``
beside a README that quotes the report), on a results folder holding one real smoke run."""

from __future__ import annotations

import os
import shutil
import subprocess
import sys
from pathlib import Path

import pytest

from .conftest import TINY

ROOT = Path(__file__).resolve().parent.parent
QUOTED = "results/report/demo/table_first_last.md"
IGNORED = """results/*
!results/demo/
!results/report/
results/report/*
!results/report/demo/
results/**/state-*
results/**/tb/
results/**/progress.json
results/**/.lock
"""


def _git(repo: Path, *args: str) -> str:
    return subprocess.run(["git", "-C", str(repo), *args], check=True, capture_output=True,
                          text=True).stdout


@pytest.mark.slow
def test_ship_runs_commits_the_finished_run_its_report_and_quotes_and_nothing_else(
        tmp_path: Path) -> None:
    from dmfbench.experiments.runs import execute
    from dmfbench.experiments.spec import make_spec

    repo = tmp_path / "repo"
    (repo / "scripts" / "grids").mkdir(parents=True)
    (repo / "docs").mkdir()
    shutil.copy(ROOT / "scripts" / "grids" / "ship_runs.sh", repo / "scripts" / "grids")
    shutil.copy(ROOT / "scripts" / "sync_readme.py", repo / "scripts")
    (repo / ".gitignore").write_text(IGNORED)
    (repo / "README.md").write_text(f"# a project\n\n<!-- begin: {QUOTED} -->\n"
                                    f"<!-- end: {QUOTED} -->\n")
    (repo / "docs" / "NOTES.md").write_text("notes\n")
    env = {**os.environ, "GIT_AUTHOR_NAME": "t", "GIT_AUTHOR_EMAIL": "t@example.org",
           "GIT_COMMITTER_NAME": "t", "GIT_COMMITTER_EMAIL": "t@example.org",
           "PATH": f"{Path(sys.executable).parent}{os.pathsep}{os.environ.get('PATH', '')}",
           "PYTHONPATH": str(ROOT)}
    subprocess.run(["git", "init", "-q", str(repo)], check=True, env=env)
    _git(repo, "add", ".")
    subprocess.run(["git", "-C", str(repo), "commit", "-q", "-m", "start"], check=True, env=env)
    start = _git(repo, "rev-parse", "HEAD").strip()
    (repo / "docs" / "NOTES.md").write_text("notes, an edit of the user's own\n")

    grid = tmp_path / "grid"  # what a grid trained: one finished run (with its weights, logs)
    folder, _ = execute(make_spec("ddpg-her", "push", "env-1", 0, "smoke", TINY), grid,
                        log=lambda _: None)

    def ship() -> subprocess.CompletedProcess[str]:
        return subprocess.run(["bash", str(repo / "scripts" / "grids" / "ship_runs.sh"),
                               str(grid), "demo", "smoke"], cwd=repo, env=env,
                              capture_output=True, text=True, timeout=600)

    done = ship()
    assert done.returncode == 0, done.stderr[-2000:]
    assert _git(repo, "rev-list", "--count", f"{start}..HEAD").strip() == "1"
    subject = _git(repo, "log", "-1", "--format=%s")
    assert subject.startswith("results/demo: 1 more finished (smoke profile")
    assert folder.name in subject
    committed = set(_git(repo, "show", "--name-only", "--format=", "HEAD").split())
    assert f"results/demo/{folder.name}/manifest.json" in committed
    assert f"results/demo/{folder.name}/checkpoints.csv" in committed
    assert QUOTED in committed and "README.md" in committed
    # Records only: no weights, snapshots, logs or progress; and no edit of the user's own.
    assert not any(name.endswith((".safetensors", "progress.json")) or "/tb/" in name
                   or "/state-" in name for name in committed)
    assert "docs/NOTES.md" not in committed
    assert _git(repo, "status", "--porcelain", "docs/NOTES.md").startswith(" M")
    readme = (repo / "README.md").read_text()
    table = (repo / QUOTED).read_text()
    assert "| Push | env-1" in table and f"-->\n{table}<!-- end" in readme  # filled in
    assert readme == _git(repo, "show", "HEAD:README.md")

    # A report written into the shipped folder by hand is no record: named, never committed.
    (repo / "results" / "demo" / "x").mkdir()
    (repo / "results" / "demo" / "x" / "report.md").write_text("by hand\n")
    again = ship()  # nothing new finished: nothing to commit
    assert again.returncode == 0, again.stderr[-2000:]
    assert _git(repo, "rev-list", "--count", f"{start}..HEAD").strip() == "1"
    assert "results/demo/x is no record (no manifest.json): left out" in again.stderr

    # A transfer matrix measured in the grid's folder, no new run: the commit says what changed.
    shutil.copytree(ROOT / "results" / "quick" / "transfer", grid / "transfer")
    matrix = ship()
    assert matrix.returncode == 0, matrix.stderr[-2000:]
    assert _git(repo, "rev-list", "--count", f"{start}..HEAD").strip() == "2"
    assert _git(repo, "log", "-1", "--format=%s").startswith(
        "results/demo: transfer updated (smoke profile")
    matrix_commit = _git(repo, "show", "--name-only", "--format=", "HEAD").split()
    assert "results/demo/transfer/zero_shot.csv" in matrix_commit
    assert not any(name.startswith("results/demo/x/") for name in matrix_commit)
    assert _git(repo, "status", "--porcelain", "results/demo/x").startswith("??")


def test_ship_runs_refuses_a_name_outside_results_in_one_line(tmp_path: Path) -> None:
    done = subprocess.run(["bash", str(ROOT / "scripts" / "grids" / "ship_runs.sh"),
                           str(tmp_path), "../elsewhere", "smoke"], capture_output=True,
                          text=True, timeout=60)
    assert done.returncode == 2
    assert "NAME must be one folder name under results/" in done.stderr.strip().splitlines()[-1]
