"""Every command that trains works from a relative results folder, as the defaults (``results``,
``results/demo``) are: workers start in their run folder (MuJoCo writes its log into the working
folder) or wherever Ray puts them, so a path relative to the user's folder must not reach them
as it is. And a worker that says it finished without leaving a record where the job belongs is
a failed job, never a skipped one."""

from __future__ import annotations

import json
import subprocess
import sys
from pathlib import Path

import pytest

from dmfbench.experiments.exits import ExitCode
from dmfbench.experiments.grid import GridSpec, plan, run_grid
from dmfbench.experiments.jobs import Job

from .conftest import TINY

SETS = [x for item in TINY for x in ("--set", item)]


def _dmfbench(cwd: Path, *args: str) -> subprocess.CompletedProcess[str]:
    return subprocess.run([sys.executable, "-m", "dmfbench.cli", *args], cwd=cwd,
                          capture_output=True, text=True, timeout=600)


def _no_nesting(results: Path) -> None:
    """No run wrote its records under its own folder (``results/<run>/results/<run>/``)."""
    assert not [p for p in results.rglob("results") if p.is_dir()]


@pytest.mark.slow
def test_grid_run_status_and_report_from_a_relative_folder(tmp_path: Path) -> None:
    """The defaults as a newcomer types them: a grid with TL (a primitive first) into
    ``results``, its status, one run into the same folder, and the report."""
    grid = _dmfbench(tmp_path, "grid", "--methods", "ddpg-her,tl", "--tasks", "push",
                     "--envs", "env-1", "--profile", "smoke", "-o", "results", *SETS)
    assert grid.returncode == 0, grid.stderr[-3000:]
    assert "3 done, 0 skipped, 0 failed" in grid.stderr
    status = _dmfbench(tmp_path, "status", "-r", "results")
    assert status.returncode == 0 and "3 done" in status.stdout, status.stdout
    run = _dmfbench(tmp_path, "run", "--method", "ddpg-her-mgr", "--env", "env-1", "-o",
                    "results", *SETS)
    assert run.returncode == 0, run.stderr[-3000:]
    report = _dmfbench(tmp_path, "report", "-r", "results")
    assert report.returncode == 0, report.stderr[-3000:]
    assert (tmp_path / "results" / "report" / "smoke" / "table.md").is_file()
    _no_nesting(tmp_path / "results")
    # The plan names folders relative to the results folder: status reads it from anywhere.
    plan_entries = json.loads((tmp_path / "results" / "grid.json").read_text())["jobs"]
    assert all(not Path(e["folder"]).is_absolute() for e in plan_entries)
    elsewhere = _dmfbench(tmp_path.parent, "status", "-r", str(tmp_path / "results"))
    assert "3 done" in elsewhere.stdout, elsewhere.stdout
    # Without a plan (runs made by `run`, or shipped records), each folder's own record.
    (tmp_path / "results" / "grid.json").unlink()
    unplanned = _dmfbench(tmp_path, "status", "-r", "results")
    assert "3 done" in unplanned.stdout and "missing" not in unplanned.stdout, unplanned.stdout


@pytest.mark.slow
def test_primitives_train_and_reproduce_from_a_relative_folder(tmp_path: Path) -> None:
    prims = _dmfbench(tmp_path, "primitives", "train", "--task", "push", "--profile", "smoke",
                      "-o", "lib", *SETS)
    assert prims.returncode == 0, prims.stderr[-3000:]
    assert prims.stdout.count("done") == 3, prims.stdout
    listed = _dmfbench(tmp_path, "primitives", "list", "-r", "lib")
    assert listed.stdout.count("push/p") == 3, listed.stdout
    again = _dmfbench(tmp_path, "reproduce", "--tasks", "push", "--envs", "env-1", "--methods",
                      "ddpg-her,dmf2", "-o", "lib", *SETS)
    assert again.returncode == 0, again.stderr[-3000:]
    assert "report in lib" in again.stdout
    _no_nesting(tmp_path / "lib")


@pytest.mark.slow
def test_ray_backend_from_a_relative_folder(tmp_path: Path) -> None:
    pytest.importorskip("ray", reason="the ray extra is not installed")
    grid = _dmfbench(tmp_path, "grid", "--methods", "tl", "--tasks", "push", "--envs", "env-1",
                     "--backend", "ray", "--ray-storage", "shared", "-o", "results", *SETS)
    assert grid.returncode == 0, grid.stderr[-3000:]
    assert "2 done, 0 skipped, 0 failed" in grid.stderr
    _no_nesting(tmp_path / "results")


class _LeavesNothing:
    """A worker that ends well (exit 0, or 'already complete') without writing its folder: what
    a worker that wrote somewhere else looks like to the grid."""

    workers = 1

    def __init__(self, code: int) -> None:
        self.code = code

    def start(self, job: Job, resume: bool) -> tuple[int, str]:
        return self.code, ""

    def poll(self, handle: tuple[int, str]) -> tuple[int, str]:
        return handle

    def close(self) -> None:
        pass


@pytest.mark.parametrize("code", [int(ExitCode.OK), int(ExitCode.COMPLETE)])
def test_a_job_that_left_no_record_is_failed_not_skipped(tmp_path: Path, code: int) -> None:
    jobs = plan(GridSpec(methods=["ddpg-her"], tasks=["push"], envs=["env-1"], seeds=[0],
                         profile="smoke", overrides=TINY), tmp_path)
    [outcome] = run_grid(jobs, _LeavesNothing(code), retries=1)
    assert outcome.state == "failed"
    assert "left no complete record in" in outcome.reason
