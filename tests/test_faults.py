"""Faults: determinism, resume after SIGKILL, locks, corrupted files, divergence."""

from __future__ import annotations

import json
import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import pytest

from dmfbench.jobs import FolderLocked, Job, folder_lock
from dmfbench.primitives import needed_primitives, primitive_dir
from dmfbench.runs import execute, make_spec

from .conftest import TINY

# Longer than TINY so that a kill can land between checkpoints.
LONGER = [*TINY, "epoch_steps=4"]


def _job(library: Path, method: str, folder: Path, seed: int = 0) -> Job:
    spec = make_spec(method, "push", "env-2", seed, "smoke", LONGER)
    from dmfbench.methods import parse_method

    names = needed_primitives(parse_method(method), "push", spec.config)
    # The session library's primitives were trained with TINY's budget.
    library_config = make_spec("ddpg-her", "push", "env-2", seed, "smoke", TINY).config
    dirs = [primitive_dir(library, "push", n, "smoke", seed, library_config) for n in names]
    assert all((d / "model.safetensors").is_file() for d in dirs)
    return Job("run", spec, folder, dirs)


def _run_job(job: Job, tmp: Path, *extra: str) -> subprocess.Popen:
    path = tmp / f"job-{time.monotonic_ns()}.json"
    path.write_text(job.to_json())
    return subprocess.Popen([sys.executable, "-m", "dmfbench.jobs", str(path), *extra],
                            stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)


def test_same_seed_same_checkpoints_and_seeds_differ(library: Path, tmp_path: Path) -> None:
    spec = make_spec("ddpg-her-mgr", "push", "env-1", 0, "smoke", TINY)
    a, _ = execute(spec, tmp_path / "a", log=lambda _: None)
    b, _ = execute(spec, tmp_path / "b", log=lambda _: None)
    assert (a / "checkpoints.csv").read_text() == (b / "checkpoints.csv").read_text()
    other = make_spec("ddpg-her-mgr", "push", "env-1", 1, "smoke", TINY)
    c, _ = execute(other, tmp_path / "c", log=lambda _: None)
    assert (a / "checkpoints.csv").read_text() != (c / "checkpoints.csv").read_text()


@pytest.mark.parametrize("method", ["ddpg-her-mgr", "dmf2"])
def test_sigkill_then_resume_equals_uninterrupted(method: str, library: Path,
                                                  tmp_path: Path) -> None:
    reference = _job(library, method, tmp_path / "reference")
    proc = _run_job(reference, tmp_path)
    assert proc.wait(timeout=300) == 0, proc.stderr.read()

    victim = _job(library, method, tmp_path / "victim")
    proc = _run_job(victim, tmp_path)
    deadline = time.monotonic() + 300
    # Kill once the first snapshot exists, somewhere inside the second checkpoint's training.
    while not (victim.folder / "state.json").exists():
        assert proc.poll() is None, "the run ended before it could be killed"
        assert time.monotonic() < deadline
        time.sleep(0.05)
    time.sleep(0.3)
    os.kill(proc.pid, signal.SIGKILL)
    proc.wait()
    record = json.loads((victim.folder / "config.json").read_text())
    assert record["status"] == "running"

    resumed = _run_job(victim, tmp_path, "--resume")
    assert resumed.wait(timeout=300) == 0, resumed.stderr.read()
    assert (victim.folder / "checkpoints.csv").read_text() == \
        (reference.folder / "checkpoints.csv").read_text()
    assert json.loads((victim.folder / "config.json").read_text())["status"] == "done"
    assert not list(victim.folder.glob("state-*")), "a finished run drops its snapshot"


def test_second_process_on_a_folder_is_refused(tmp_path: Path, library: Path) -> None:
    job = _job(library, "ddpg-her", tmp_path / "run")
    with folder_lock(job.folder):
        proc = _run_job(job, tmp_path)
        assert proc.wait(timeout=120) == 75
        assert "another process" in proc.stderr.read()
        with pytest.raises(FolderLocked):
            with folder_lock(job.folder):
                pass
    assert not (job.folder / "checkpoints.csv").exists()
