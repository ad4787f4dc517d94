"""A results folder can come from anyone: nothing read from one makes dmfbench read, write or
delete outside it. Here the snapshot pointer (``state.json``): a pointer that names a folder
outside the run (``..``, an absolute path, a link) is no snapshot at all, so a resume refuses it
and replacing the snapshot never deletes what it names."""

from __future__ import annotations

import json
from pathlib import Path

import pytest

from dmfbench.config import apply_overrides, get_profile
from dmfbench.methods import parse_method
from dmfbench.models import ModelFileError
from dmfbench.normalize import NormalizerCallback
from dmfbench.snapshot import POINTER, load_snapshot, read_pointer, save_snapshot
from dmfbench.training import build_model, make_env

from .conftest import TINY


def _sentinel(tmp_path: Path) -> Path:
    """A folder outside the run holding files a snapshot would have."""
    outside = tmp_path / "outside"
    outside.mkdir()
    for name in ("state.json", "policy.safetensors", "buffer.npz"):
        (outside / name).write_text("precious")
    return outside


@pytest.mark.parametrize("name", ["../outside", "ABSOLUTE", "state-1/../../outside", "link"])
def test_a_pointer_outside_the_run_is_no_snapshot(tmp_path: Path, name: str) -> None:
    outside = _sentinel(tmp_path)
    run = tmp_path / "run"
    run.mkdir()
    if name == "link":
        (run / "state-7").symlink_to(outside, target_is_directory=True)
        name = "state-7"
    elif name == "ABSOLUTE":
        name = str(outside)
    (run / POINTER).write_text(json.dumps({"folder": name, "label": 1, "sha256": {}}))
    assert read_pointer(run) is None
    with pytest.raises(ModelFileError, match="--restart"):
        load_snapshot(None, run)  # type: ignore[arg-type]  # refused before the model is used

    # Replacing it with a real snapshot deletes nothing outside the run.
    config = apply_overrides(get_profile("smoke"), TINY)
    model = build_model(parse_method("ddpg-her"), config,
                        make_env("push", "p1", config, mgr=False, noise_std=0.0, seed=0), 0)
    model.learn(100, callback=NormalizerCallback())
    save_snapshot(model, run, 2)
    assert sorted(p.name for p in outside.iterdir()) == ["buffer.npz", "policy.safetensors",
                                                         "state.json"]
    assert all(p.read_text() == "precious" for p in outside.iterdir())
    assert read_pointer(run)["folder"] == "state-2"  # type: ignore[index]


def test_a_snapshot_folder_that_is_a_link_is_replaced_not_written_through(
        tmp_path: Path) -> None:
    outside = _sentinel(tmp_path)
    run = tmp_path / "run"
    run.mkdir()
    (run / "state-3").symlink_to(outside, target_is_directory=True)
    config = apply_overrides(get_profile("smoke"), TINY)
    model = build_model(parse_method("ddpg-her"), config,
                        make_env("push", "p1", config, mgr=False, noise_std=0.0, seed=0), 0)
    model.learn(100, callback=NormalizerCallback())
    save_snapshot(model, run, 3)
    assert not (run / "state-3").is_symlink() and (run / "state-3" / "policy.safetensors").is_file()
    assert all(p.read_text() == "precious" for p in outside.iterdir())


def test_writing_to_a_device_never_replaces_it(tmp_path: Path) -> None:
    """``--csv /dev/full`` once renamed a regular file over the device node: a device is written
    as it is (here the error names it), and an ordinary result gets the umask's permissions."""
    import os
    import stat

    from dmfbench.models import atomic_write_text

    with pytest.raises(OSError, match="cannot write /dev/full"):
        atomic_write_text(Path("/dev/full"), "x")
    assert stat.S_ISCHR(os.stat("/dev/full").st_mode)
    atomic_write_text(Path("/dev/null"), "x")
    assert stat.S_ISCHR(os.stat("/dev/null").st_mode)
    mask = os.umask(0o022)
    try:
        atomic_write_text(tmp_path / "r.csv", "x")
    finally:
        os.umask(mask)
    assert stat.S_IMODE(os.stat(tmp_path / "r.csv").st_mode) == 0o644


def test_a_lock_or_log_that_is_a_link_is_refused_not_written_through(tmp_path: Path) -> None:
    """A ``.lock`` link once truncated its target and wrote a PID into it; an ``errors.log``
    link received a traceback."""
    from dmfbench.jobs import ERRORS, LOCK, folder_lock
    from dmfbench.models import append_text

    target = tmp_path / "precious.txt"
    target.write_text("precious")
    run = tmp_path / "run"
    run.mkdir()
    (run / LOCK).symlink_to(target)
    with pytest.raises(OSError, match="is a link"), folder_lock(run):
        pass
    (run / ERRORS).symlink_to(target)
    with pytest.raises(OSError, match="is a link"):
        append_text(run / ERRORS, "Traceback ...")
    assert target.read_text() == "precious"


@pytest.mark.parametrize("seeds", ["99999999999", "0-99999999999", "2147483648", "0-5000",
                                   "1e9", "-3", "3-"])
def test_seed_lists_are_bounded_before_they_are_built(seeds: str) -> None:
    """``--seeds 99999999999`` once raised MemoryError and ``2147483648`` ran on for minutes: a
    one-line error names the input, at once."""
    import time

    from dmfbench.runs import parse_seeds

    start = time.perf_counter()
    with pytest.raises(ValueError, match="--seeds"):
        parse_seeds(seeds)
    assert time.perf_counter() - start < 1.0


def test_episode_counts_are_bounded(tmp_path: Path) -> None:
    from dmfbench.evaluate import evaluate_run

    for episodes in (0, 10 ** 23):
        with pytest.raises(ValueError, match="--episodes"):
            evaluate_run(tmp_path / "no-run", episodes=episodes)
