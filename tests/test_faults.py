"""Faults: determinism, resume after SIGKILL, locks, corrupted files, divergence."""

from __future__ import annotations

import csv
import importlib.util
import json
import os
import random
import signal
import subprocess
import sys
import time
from pathlib import Path

import pytest

from dmfbench.experiments.exits import FolderLocked
from dmfbench.experiments.jobs import Job
from dmfbench.experiments.locks import folder_lock
from dmfbench.experiments.primitives import primitive_dir
from dmfbench.experiments.runs import execute
from dmfbench.experiments.spec import make_spec, needed_primitives

from .conftest import TINY

# Longer than TINY so that a kill can land between checkpoints.
LONGER = [*TINY, "epoch_steps=4"]


def _job(library: Path, method: str, folder: Path, seed: int = 0,
         options: tuple[str, ...] = ()) -> Job:
    spec = make_spec(method, "push", "env-2", seed, "smoke", [*LONGER, *options])
    from dmfbench.rl.methods import parse_method

    names = needed_primitives(parse_method(method), "push", spec.config)
    # The session library's primitives were trained with TINY's budget.
    library_config = make_spec("ddpg-her", "push", "env-2", seed, "smoke", TINY).config
    dirs = [primitive_dir(library, "push", n, "smoke", seed, library_config) for n in names]
    assert all((d / "model.safetensors").is_file() for d in dirs)
    return Job("run", spec, folder, dirs)


def _stderr(proc: subprocess.Popen[str]) -> str:
    assert proc.stderr is not None
    return proc.stderr.read()


def _run_job(job: Job, tmp: Path, *extra: str) -> subprocess.Popen[str]:
    path = tmp / f"job-{time.monotonic_ns()}.json"
    path.write_text(job.to_json())
    return subprocess.Popen([sys.executable, "-m", "dmfbench.experiments.worker", str(path), *extra],
                            stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)


@pytest.mark.slow
def test_same_seed_same_checkpoints_and_seeds_differ(library: Path, tmp_path: Path) -> None:
    spec = make_spec("ddpg-her-mgr", "push", "env-1", 0, "smoke", TINY)
    a, _ = execute(spec, tmp_path / "a", log=lambda _: None)
    b, _ = execute(spec, tmp_path / "b", log=lambda _: None)
    assert (a / "checkpoints.csv").read_text() == (b / "checkpoints.csv").read_text()
    other = make_spec("ddpg-her-mgr", "push", "env-1", 1, "smoke", TINY)
    c, _ = execute(other, tmp_path / "c", log=lambda _: None)
    assert (a / "checkpoints.csv").read_text() != (c / "checkpoints.csv").read_text()


@pytest.mark.slow
@pytest.mark.parametrize(("method", "options"), [
    ("ddpg-her-mgr", ()), ("dmf2", ()),
    # The other algorithms' own state (TD3's delayed updates, SAC's entropy coefficient and its
    # optimiser) must survive a kill too.
    ("ddpg-her-mgr", ("algo=td3",)), ("ddpg-her", ("algo=sac",)),
    # The compiled learner updates the optimisers' own state in place: a resume continues it.
    ("ddpg-her-mgr", ("learner=compiled",)),
    # So does the JAX learner, which writes each cycle's weights and Adam state back.
    # (Its DMF translation adds no state of its own: tests/test_jax_update.py covers it.)
    pytest.param("ddpg-her-mgr", ("learner=jax",), marks=pytest.mark.skipif(
        importlib.util.find_spec("jax") is None, reason="learner=jax needs the jax extra"))],
    ids=["ddpg-her-mgr", "dmf2", "td3", "sac", "compiled", "jax"])
def test_sigkill_then_resume_equals_uninterrupted(method: str, options: tuple[str, ...],
                                                  library: Path, tmp_path: Path) -> None:
    reference = _job(library, method, tmp_path / "reference", options=options)
    proc = _run_job(reference, tmp_path)
    assert proc.wait(timeout=300) == 0, _stderr(proc)

    victim = _job(library, method, tmp_path / "victim", options=options)
    proc = _run_job(victim, tmp_path)
    deadline = time.monotonic() + 300
    # Kill once the first snapshot exists, somewhere inside the second checkpoint's training.
    while not (victim.folder / "state.json").exists():
        assert proc.poll() is None, "the run ended before it could be killed"
        assert time.monotonic() < deadline
        time.sleep(0.05)
    time.sleep(random.Random(f"{method}{options}").uniform(0.0, 1.0))  # after the snapshot
    os.kill(proc.pid, signal.SIGKILL)
    proc.wait()
    record = json.loads((victim.folder / "config.json").read_text())
    assert record["status"] == "running"

    resumed = _run_job(victim, tmp_path, "--resume")
    assert resumed.wait(timeout=300) == 0, _stderr(resumed)
    assert (victim.folder / "checkpoints.csv").read_text() == \
        (reference.folder / "checkpoints.csv").read_text()
    assert json.loads((victim.folder / "config.json").read_text())["status"] == "done"
    assert not list(victim.folder.glob("state-*")), "a finished run drops its snapshot"
    # TensorBoard: one event file per process, and one stream in which every checkpoint's
    # evaluation appears once, at its env step (the killed process's later events purged).
    steps = [int(r["env_steps"]) for r in csv.DictReader(
        (reference.folder / "checkpoints.csv").open())]
    assert len(list((reference.folder / "tb").glob("events.*"))) == 1
    assert len(list((victim.folder / "tb").glob("events.*"))) == 2
    for folder in (reference.folder, victim.folder):
        stream = _tensorboard(folder / "tb")
        assert [e.step for e in stream.Scalars("eval/success_rate")] == steps
        assert stream.PluginTagToContent("hparams"), "the run's hyperparameters (HPARAMS tab)"


def _tensorboard(folder: Path):
    from tensorboard.backend.event_processing.event_accumulator import EventAccumulator

    accumulator = EventAccumulator(str(folder))
    accumulator.Reload()
    return accumulator


@pytest.mark.slow
def test_second_process_on_a_folder_is_refused(tmp_path: Path, library: Path) -> None:
    job = _job(library, "ddpg-her", tmp_path / "run")
    with folder_lock(job.folder):
        proc = _run_job(job, tmp_path)
        assert proc.wait(timeout=120) == 75
        assert "another process" in _stderr(proc)
        with pytest.raises(FolderLocked), folder_lock(job.folder):
            pass
    assert not (job.folder / "checkpoints.csv").exists()


@pytest.mark.slow
def test_nan_in_training_marks_the_run_failed(tmp_path: Path, library: Path) -> None:
    from dmfbench.rl.errors import TrainingDiverged

    spec = make_spec("ddpg-her", "push", "env-1", 0, "smoke",
                     [*TINY, "learning_rate=1e30", "obs_norm=false"])
    with pytest.raises(TrainingDiverged, match="env step"):
        execute(spec, tmp_path, log=lambda _: None)
    record = json.loads((tmp_path / spec.run_id / "config.json").read_text())
    assert record["status"] == "failed" and record["failed_at_env_step"] > 0
    assert "TrainingDiverged" in record["error"]


def test_unwritable_results_folder(tmp_path: Path) -> None:
    from typer.testing import CliRunner

    from dmfbench.cli import app

    blocker = tmp_path / "a-file"
    blocker.write_text("not a folder")
    result = CliRunner().invoke(app, ["run", "--method", "ddpg-her", "--out",
                                      str(blocker / "results")])
    assert result.exit_code == 2
    assert "not writable" in result.output and str(blocker) in result.output.replace("\n", "")


@pytest.mark.slow
def test_full_disk_fails_cleanly_and_spares_existing_results(tmp_path: Path, library: Path,
                                                             monkeypatch) -> None:
    import errno
    import tempfile  # the module the model files are written through

    done = make_spec("ddpg-her", "push", "env-1", 0, "smoke", TINY)
    folder, _ = execute(done, tmp_path, log=lambda _: None)
    before = {p.name: p.read_bytes() for p in folder.iterdir() if p.is_file()}
    original = tempfile.mkstemp
    calls = {"n": 0}

    def full_disk(*args, **kwargs):
        calls["n"] += 1
        if calls["n"] > 3:  # a few writes succeed, then the disk is full
            raise OSError(errno.ENOSPC, "No space left on device")
        return original(*args, **kwargs)

    monkeypatch.setattr(tempfile, "mkstemp", full_disk)
    other = make_spec("ddpg-her-mgr", "push", "env-1", 0, "smoke", TINY)
    with pytest.raises(OSError, match="No space left") as error:
        execute(other, tmp_path, log=lambda _: None)
    assert "cannot write " + str(tmp_path) in str(error.value)
    monkeypatch.undo()
    after = {p.name: p.read_bytes() for p in folder.iterdir() if p.is_file()}
    assert after == before
    from dmfbench.experiments.status import folder_state

    assert folder_state(tmp_path / other.run_id) == "failed"


def test_a_full_disk_while_snapshotting_names_the_folder(tmp_path: Path, monkeypatch) -> None:
    """numpy and safetensors report a full disk without a path: the error names the run."""
    import errno

    import numpy as np  # what the snapshot writes its replay buffer with

    def full_disk(*args, **kwargs):
        raise OSError(errno.ENOSPC, "No space left on device")

    monkeypatch.setattr(np, "savez", full_disk)
    spec = make_spec("ddpg-her", "push", "env-1", 0, "smoke", LONGER)
    with pytest.raises(OSError, match="No space left") as error:
        execute(spec, tmp_path, log=lambda _: None)
    assert f"cannot write a snapshot into {tmp_path / spec.run_id}" in str(error.value)


@pytest.mark.slow
def test_corrupted_files_are_detected(tmp_path: Path, library: Path) -> None:
    from dmfbench.experiments.backends import LocalBackend
    from dmfbench.experiments.grid import GridSpec, plan, run_grid
    from dmfbench.experiments.primitives import is_complete
    from dmfbench.rl.models import ModelFileError, load_state

    grid = GridSpec(["ddpg-her"], ["push"], ["env-1"], [0], "smoke", TINY)
    run_grid(plan(grid, tmp_path), LocalBackend(1))
    folder = next(p for p in tmp_path.iterdir() if p.name.startswith("push_env-1"))
    weights = folder / "model.safetensors"
    weights.write_bytes(weights.read_bytes()[:100])  # truncated
    assert not is_complete(folder)
    with pytest.raises(ModelFileError, match=str(weights)):
        load_state(folder)
    (folder / "model.json").write_text("{truncated")
    # The grid trains the damaged run again instead of reporting it.
    outcomes = run_grid(plan(grid, tmp_path), LocalBackend(1))
    assert [o.state for o in outcomes] == ["done"]
    assert is_complete(folder)
    load_state(folder)
    csv_path = folder / "checkpoints.csv"
    csv_path.write_text(csv_path.read_text().splitlines()[0] + "\n50,100,0.0")
    assert not is_complete(folder)


@pytest.mark.slow
def test_two_grids_share_work(tmp_path: Path, library: Path) -> None:
    from dmfbench.experiments.backends import LocalBackend
    from dmfbench.experiments.grid import GridSpec, plan, run_grid

    grid = GridSpec(["ddpg-her", "ddpg-her-mgr"], ["push"], ["env-1", "env-3"], [0], "smoke",
                    TINY)
    import threading

    results: list = []
    threads = [threading.Thread(target=lambda: results.append(
        run_grid(plan(grid, tmp_path), LocalBackend(1)))) for _ in range(2)]
    for t in threads:
        t.start()
    for t in threads:
        t.join(timeout=600)
    first, second = results
    trained = sum(o.state == "done" for o in first) + sum(o.state == "done" for o in second)
    assert trained == 4, "each run trained exactly once across the two grids"
    assert all(o.state in ("done", "skipped") for o in first + second)


@pytest.mark.slow
def test_plain_rerun_resumes_and_restart_discards(tmp_path: Path) -> None:
    """A killed `dmfbench run` continues when run again as it was; `--restart` starts over."""
    sets = [x for item in LONGER for x in ("--set", item)]
    args = [sys.executable, "-m", "dmfbench.cli", "run", "--method", "ddpg-her", "--task", "push",
            "--env", "env-1", "-o", str(tmp_path), *sets]

    def kill_after_first_snapshot() -> Path:
        proc = subprocess.Popen(args, stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
        deadline = time.monotonic() + 300
        while not list(tmp_path.glob("push_env-1_ddpg-her_*/state.json")):
            assert proc.poll() is None and time.monotonic() < deadline
            time.sleep(0.05)
        os.kill(proc.pid, signal.SIGKILL)
        proc.wait()
        return next(tmp_path.glob("push_env-1_ddpg-her_*"))

    folder = kill_after_first_snapshot()
    # The plan counts what is left to train, not what the snapshot already holds.
    plan = subprocess.run([*args, "--dry-run"], capture_output=True, text=True, timeout=300)
    assert plan.returncode == 0 and "more resumed from snapshots" in plan.stdout, plan.stdout
    over = subprocess.run([*args, "--dry-run", "--restart"], capture_output=True, text=True,
                          timeout=300)
    assert over.returncode == 0 and "resumed" not in over.stdout, over.stdout
    again = subprocess.run(args, capture_output=True, text=True, timeout=300)
    assert again.returncode == 0, again.stderr
    assert "resuming" in again.stderr and "after checkpoint" in again.stderr
    import shutil

    shutil.rmtree(folder)
    kill_after_first_snapshot()
    fresh = subprocess.run([*args, "--restart"], capture_output=True, text=True, timeout=300)
    assert fresh.returncode == 0, fresh.stderr
    assert "discarding its snapshot" in fresh.stderr and "resuming" not in fresh.stderr


def test_one_table_maps_exceptions_to_exit_codes() -> None:
    """Every command and worker classifies errors the same way; unexpected ones are bugs."""
    from dmfbench.envs.spec import VariantError
    from dmfbench.experiments.exits import AlreadyComplete, ExitCode, exit_code
    from dmfbench.experiments.render import RenderUnavailable
    from dmfbench.rl.errors import TrainingDiverged

    # The numbers are the interface (scripts read them): compared as ints, not as members.
    assert exit_code(FolderLocked("x")) == ExitCode.LOCKED and int(ExitCode.LOCKED) == 75
    assert exit_code(AlreadyComplete("x")) == ExitCode.COMPLETE and int(ExitCode.COMPLETE) == 76
    assert exit_code(TrainingDiverged("nan")) == ExitCode.FAILED and int(ExitCode.FAILED) == 1
    assert exit_code(VariantError("bad")) == exit_code(ValueError()) == ExitCode.USAGE
    assert int(ExitCode.USAGE) == 2
    assert exit_code(RenderUnavailable("no GL")) == exit_code(OSError("full")) == 2
    assert exit_code(RuntimeError("mat1 and mat2 shapes cannot be multiplied")) is None
    assert exit_code(KeyError("x")) is None


def test_an_unexpected_error_keeps_its_traceback() -> None:
    """A bug (here a RuntimeError from inside a command) is not dressed up as bad input."""
    import typer

    from dmfbench.cli.options import user_errors

    @user_errors
    def broken() -> None:
        raise RuntimeError("mat1 and mat2 shapes cannot be multiplied")

    @user_errors
    def bad_input() -> None:
        raise ValueError("--seed -1: must be in 0..2147483647")

    with pytest.raises(RuntimeError, match="shapes"):
        broken()
    with pytest.raises(typer.Exit) as caught:
        bad_input()
    assert caught.value.exit_code == 2


def test_a_lock_is_never_held_on_a_folder_its_last_holder_removed(tmp_path: Path,
                                                                  monkeypatch) -> None:
    """A holder that made a folder and wrote nothing removes it (lock file and folder) as it
    releases; a process waiting for it may have opened the lock file just before and get its
    lock just after. That lock is on a file no longer at the path (another process would lock
    a new one and train beside it): the waiter must notice and lock afresh, a folder that
    exists. Here the removal is made to fall between the waiter's open and its lock."""
    from dmfbench import safe_io
    from dmfbench.experiments import locks

    folder = tmp_path / "run"
    folder.mkdir()
    (folder / locks.LOCK).write_text("")
    real_open = safe_io.open_no_follow
    removed: list[bool] = []

    def open_then_lose_the_race(path: Path, flags: int) -> int:
        fd = real_open(path, flags)
        if not removed:  # the previous holder's cleanup, right after this open
            removed.append(True)
            (folder / locks.LOCK).unlink()
            folder.rmdir()
        return fd

    monkeypatch.setattr(locks, "open_no_follow", open_then_lose_the_race)
    with folder_lock(folder):
        assert removed and folder.is_dir()
        assert locks.lock_held(folder / locks.LOCK)  # the file at the path is the one locked
    assert not folder.exists()  # this call made the folder again, and wrote nothing in it
