"""A results folder can come from anyone: nothing read from one makes dmfbench read, write or
delete outside it. Here the snapshot pointer (``state.json``): a pointer that names a folder
outside the run (``..``, an absolute path, a link) is no snapshot at all, so a resume refuses it
and replacing the snapshot never deletes what it names."""

from __future__ import annotations

import json
from pathlib import Path
from typing import Any

import pytest

from dmfbench.rl.config import apply_overrides, get_profile
from dmfbench.rl.methods import parse_method
from dmfbench.rl.models import ModelFileError
from dmfbench.rl.normalize import NormalizerCallback
from dmfbench.rl.snapshot import POINTER, load_snapshot, read_pointer, save_snapshot
from dmfbench.rl.training import build_model, make_env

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
    (run / POINTER).write_text(json.dumps({"folder": name, "label": 1, "sha256": {},
                                           "rows_sha256": "0" * 64}))
    assert read_pointer(run) is None
    with pytest.raises(ModelFileError, match="--restart"):
        load_snapshot(None, run)  # refused before the model is used

    # Replacing it with a real snapshot deletes nothing outside the run.
    config = apply_overrides(get_profile("smoke"), TINY)
    model = build_model(parse_method("ddpg-her"), config,
                        make_env("push", "p1", config, mgr=False, noise_std=0.0, seed=0), 0)
    model.learn(100, callback=NormalizerCallback())
    save_snapshot(model, run, 2, "0" * 64)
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
    save_snapshot(model, run, 3, "0" * 64)
    assert not (run / "state-3").is_symlink() and (run / "state-3" / "policy.safetensors").is_file()
    assert all(p.read_text() == "precious" for p in outside.iterdir())


def test_writing_to_a_device_never_replaces_it(tmp_path: Path) -> None:
    """``--csv /dev/full`` once renamed a regular file over the device node: a device is written
    as it is (here the error names it), and an ordinary result gets the umask's permissions.
    A pipe planted where a record belongs is replaced, never written to (that would hang)."""
    import os
    import stat

    from dmfbench.safe_io import atomic_write_text, write_output

    with pytest.raises(OSError, match="cannot write /dev/full"):
        write_output(Path("/dev/full"), "x")
    assert stat.S_ISCHR(os.stat("/dev/full").st_mode)
    write_output(Path("/dev/null"), "x")
    assert stat.S_ISCHR(os.stat("/dev/null").st_mode)
    os.mkfifo(tmp_path / "config.json")
    atomic_write_text(tmp_path / "config.json", "{}")
    assert (tmp_path / "config.json").read_text() == "{}"
    mask = os.umask(0o022)
    try:
        atomic_write_text(tmp_path / "r.csv", "x")
    finally:
        os.umask(mask)
    assert stat.S_IMODE(os.stat(tmp_path / "r.csv").st_mode) == 0o644


def test_a_lock_or_log_that_is_a_link_is_refused_not_written_through(tmp_path: Path) -> None:
    """A ``.lock`` link once truncated its target and wrote a PID into it; an ``errors.log``
    link received a traceback."""
    from dmfbench.experiments.jobs import ERRORS
    from dmfbench.experiments.locks import LOCK, folder_lock
    from dmfbench.safe_io import append_text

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

    from dmfbench.experiments.runs import parse_seeds

    start = time.perf_counter()
    with pytest.raises(ValueError, match="--seeds"):
        parse_seeds(seeds)
    assert time.perf_counter() - start < 1.0


def test_episode_counts_are_bounded(tmp_path: Path) -> None:
    from dmfbench.experiments.evaluate import evaluate_run

    for episodes in (0, 10 ** 23):
        with pytest.raises(ValueError, match="--episodes"):
            evaluate_run(tmp_path / "no-run", episodes=episodes)


class _Stop(Exception):
    """Raised from the progress hook: a run interrupted after its first snapshot."""


def _partial_run(root: Path, spec) -> Path:  # spec: a RunSpec
    from dmfbench.experiments.runs import execute

    def stop_after_first_snapshot(_: str, steps: int, total: int) -> None:
        if list(root.glob("push_env-1_*/state.json")) and steps > total // 2:
            raise _Stop

    with pytest.raises(_Stop):
        execute(spec, root, progress=stop_after_first_snapshot, log=lambda _: None)
    folder = next(root.glob("push_env-1_*"))
    assert read_pointer(folder) is not None
    return folder


@pytest.mark.slow
@pytest.mark.parametrize("damage", ["garbage", "changed value", "timing garbage"])
def test_a_resume_never_seals_rows_changed_since_its_snapshot(tmp_path: Path,
                                                              damage: str) -> None:
    """A partial run whose ``checkpoints.csv`` was replaced resumes from the start, not on top of
    rows nobody computed: the sealed run equals an uninterrupted one."""
    from dmfbench.experiments.runs import execute
    from dmfbench.experiments.spec import make_spec

    spec = make_spec("ddpg-her", "push", "env-1", 0, "smoke", [*TINY, "epoch_steps=4"])
    reference, _ = execute(spec, tmp_path / "reference", log=lambda _: None)
    folder = _partial_run(tmp_path / "victim", spec)
    csv_path = folder / "checkpoints.csv"
    if damage == "garbage":
        csv_path.write_text("label,env_steps\nnot,numbers\n")
    elif damage == "changed value":
        lines = csv_path.read_text().splitlines()
        cells = lines[1].split(",")
        cells[2] = "0.99"
        lines[1] = ",".join(cells)
        csv_path.write_text("\n".join(lines) + "\n")
    else:
        (folder / "timing.csv").write_bytes(b"\xff\xfe garbage")
    said: list[str] = []
    again, _ = execute(spec, tmp_path / "victim", resume=True, log=said.append)
    assert (again / "checkpoints.csv").read_text() == (reference / "checkpoints.csv").read_text()
    if damage != "timing garbage":
        assert any("training it from the start" in line for line in said), said


@pytest.mark.slow
@pytest.mark.parametrize(("column", "value"), [
    ("success_rate", "1.5"), ("success_rate", "inf"), ("success_rate", "-3"),
    ("env_steps", "-100"), ("eval_episodes", "0"), ("sparse_return", "nan"),
    ("mgr_return", "-inf"), ("sparse_return", "5")])
def test_impossible_values_make_a_run_corrupt_named_by_the_report(
        tmp_path: Path, column: str, value: str) -> None:
    """A record with an impossible value (its manifest recomputed to match) is never published:
    the report names the run and why."""
    import csv
    import io

    from dmfbench.analysis.report import write_report
    from dmfbench.experiments.rundir import RunFolder
    from dmfbench.experiments.runs import execute
    from dmfbench.experiments.spec import make_spec

    results = tmp_path / "results"
    good, _ = execute(make_spec("ddpg-her", "push", "env-1", 0, "smoke", TINY), results,
                      log=lambda _: None)
    bad, _ = execute(make_spec("ddpg-her", "push", "env-1", 1, "smoke", TINY), results,
                     log=lambda _: None)
    rows = list(csv.DictReader(io.StringIO((bad / "checkpoints.csv").read_text())))
    rows[-1][column] = value
    out = io.StringIO()
    writer = csv.DictWriter(out, fieldnames=list(rows[0]), lineterminator="\n")
    writer.writeheader()
    writer.writerows(rows)
    (bad / "checkpoints.csv").write_text(out.getvalue())
    RunFolder(bad).write_manifest()
    assert not RunFolder(bad).is_complete()
    report = write_report(results, tmp_path / "report", figures=False)
    skipped = dict(report.skipped)
    assert bad.name in skipped and column.split("_")[0] in skipped[bad.name].replace(
        " ", "_").lower(), skipped
    assert RunFolder(good).is_complete() and good.name not in skipped


@pytest.mark.parametrize(("field", "value", "named"), [
    ("checkpoint_env_steps", None, "checkpoint_env_steps"),
    ("checkpoint_env_steps", {"5": "x"}, "checkpoint_env_steps"),
    ("wall_s", [1], "wall_s"), ("wall_s", -1, "wall_s"),
    ("host", "x", "host"), ("host", {"cpu": 3}, "host"),
    ("code_version", "<img src=x onerror=alert(1)>", "code_version"),
    ("code_version", ["0.1.0"], "code_version"),
    ("updated_at", "**now**", "updated_at"),
])
def test_a_record_whose_provenance_is_not_data_is_named_not_reported(
        tmp_path: Path, field: str, value: object, named: str) -> None:
    """What a record says of its training (env steps, wall time, CPU, code version, date; its
    manifest recomputed to match) is counted and printed by the report: a field of the wrong
    type or with markup makes the run skipped and named, the other runs reported, and none of
    it reaches the report's text."""
    import shutil

    from dmfbench.analysis.report import write_report
    from dmfbench.experiments.rundir import RunFolder

    shipped = Path(__file__).resolve().parent.parent / "results" / "quick"
    results = tmp_path / "results"
    for seed in (0, 1):
        name = f"push_env-1_ddpg-her_s{seed}_quick_5d069fa9"
        shutil.copytree(shipped / name, results / name)
    bad = results / "push_env-1_ddpg-her_s1_quick_5d069fa9"
    record = json.loads((bad / "config.json").read_text())
    record[field] = value
    (bad / "config.json").write_text(json.dumps(record))
    RunFolder(bad).write_manifest(("checkpoints.csv", "config.json", "timing.csv"))
    report = write_report(results, tmp_path / "report", figures=False)
    skipped = dict(report.skipped)
    assert list(skipped) == [bad.name] and named in skipped[bad.name], skipped
    text = "".join(p.read_text() for p in (tmp_path / "report").glob("*.md"))
    assert "<img" not in text and "**now**" not in text
    # Export ships what the report would publish: the run is left out, named with why.
    from dmfbench.analysis.results import export_results

    written, left_out = export_results(results, tmp_path / "ship", primitives=False)
    assert [p.name for p in written] == ["push_env-1_ddpg-her_s0_quick_5d069fa9"]
    assert [name for name, _ in left_out] == [bad.name] and named in left_out[0][1]
    assert not (tmp_path / "ship" / bad.name).exists()
    # Alone, it is a one-line error that names it and why (no report lists it then).
    shutil.rmtree(results / "push_env-1_ddpg-her_s0_quick_5d069fa9")
    with pytest.raises(ValueError, match=f"no complete runs .*{bad.name}: config.json: {named}"):
        write_report(results, tmp_path / "alone", figures=False)


def _precious(tmp_path: Path) -> Path:
    outside = tmp_path / "outside"
    outside.mkdir(exist_ok=True)
    (outside / "precious.txt").write_text("precious")
    return outside


def _untouched(outside: Path) -> bool:
    return [p.name for p in outside.iterdir()] == ["precious.txt"] and \
        (outside / "precious.txt").read_text() == "precious"


def _invoke(*args: str):  # -> a typer Result
    from typer.testing import CliRunner

    from dmfbench.cli import app

    return CliRunner().invoke(app, list(args))


@pytest.mark.slow
def test_links_inside_a_results_folder_are_never_written_through(tmp_path: Path) -> None:
    """A planted ``tb``, ``report`` or run-folder link: the command refuses,
    naming the link, and nothing outside the results folder is written."""
    from dmfbench.experiments.spec import make_spec

    outside = _precious(tmp_path)
    results = tmp_path / "results"
    spec = make_spec("ddpg-her", "push", "env-1", 0, "smoke", TINY)
    sets = [x for item in TINY for x in ("--set", item)]
    run = ["run", "-m", "ddpg-her", "-t", "push", "-e", "env-1", "--profile", "smoke",
           "-o", str(results), *sets]
    # The run folder itself a link.
    results.mkdir()
    (results / spec.run_id).symlink_to(outside, target_is_directory=True)
    result = _invoke(*run)
    assert result.exit_code == 2 and "is a link" in result.output, result.output
    assert _untouched(outside)
    (results / spec.run_id).unlink()
    # Its tb/ and mujoco.log links.
    folder = results / spec.run_id
    folder.mkdir()
    (folder / "tb").symlink_to(outside, target_is_directory=True)
    result = _invoke(*run)
    assert result.exit_code == 2 and "tb is a link" in result.output, result.output
    assert _untouched(outside)
    (folder / "tb").unlink()
    assert _invoke(*run).exit_code == 0
    assert _untouched(outside)
    # A `report` link in the results folder receives nothing.
    (results / "report").symlink_to(outside, target_is_directory=True)
    result = _invoke("report", "-r", str(results))
    assert result.exit_code == 2 and "is a link" in result.output, result.output
    assert _untouched(outside)
    # export -o: a run folder there that is a link.
    ship = tmp_path / "ship"
    ship.mkdir()
    (ship / spec.run_id).symlink_to(outside, target_is_directory=True)
    result = _invoke("export", "-r", str(results), "-o", str(ship))
    assert result.exit_code == 2 and "is a link" in result.output, result.output
    assert _untouched(outside)


def test_envs_xml_write_replaces_a_link_instead_of_writing_through_it(tmp_path: Path) -> None:
    outside = _precious(tmp_path)
    folder = tmp_path / "envs_xml"
    folder.mkdir()
    (folder / "push-env-1.xml").symlink_to(outside / "precious.txt")
    result = _invoke("envs", "xml", "--write", "--folder", str(folder))
    assert result.exit_code == 0, result.output
    assert not (folder / "push-env-1.xml").is_symlink()
    assert "<mujoco" in (folder / "push-env-1.xml").read_text()
    assert _untouched(outside)


@pytest.mark.parametrize("damage", ["extra geom", "truncated", "link"])
def test_the_mjcf_cache_is_verified_and_rebuilt(tmp_path: Path, damage: str) -> None:
    """A cached XML edited (one more geom), cut short or replaced by a link is written again
    from its spec, so every env is built from exactly the physics its variant names."""
    import gymnasium as gym

    from dmfbench.envs import get_variant
    from dmfbench.envs.mjcf import materialise

    path = materialise(get_variant("push", "env-1"))
    good = path.read_text()
    raw: Any = gym.make("dmfbench/Push-env-1-v0").unwrapped  # MuJoCo's model is no Env's
    ngeom = raw.model.ngeom
    if damage == "extra geom":
        path.write_text(good.replace("</worldbody>", '<geom type="sphere" size="0.1"/>'
                                     "</worldbody>", 1))
    elif damage == "truncated":
        path.write_text(good[: len(good) // 2])
    else:
        (tmp_path / "other.xml").write_text(good.replace("</worldbody>", '<geom type="sphere" '
                                                          'size="0.1"/></worldbody>', 1))
        path.unlink()
        path.symlink_to(tmp_path / "other.xml")
    env = gym.make("dmfbench/Push-env-1-v0")
    raw = env.unwrapped
    assert raw.model.ngeom == ngeom
    assert path.read_text() == good and not path.is_symlink()
    env.close()


def test_outputs_inside_a_run_folder_are_refused(tmp_path: Path) -> None:
    from dmfbench.experiments.runs import execute
    from dmfbench.experiments.spec import make_spec

    results = tmp_path / "results"
    folder, _ = execute(make_spec("ddpg-her", "push", "env-1", 0, "smoke", TINY), results,
                        log=lambda _: None)
    for args in (["report", "-r", str(results), "-o", str(folder / "report")],
                 ["export", "-r", str(results), "-o", str(folder / "ship")],
                 ["grid", "--profile", "smoke", "--tasks", "push", "--envs", "env-1",
                  "--methods", "ddpg-her", "--seeds", "1", "-o", str(folder / "more")],
                 ["run", "-m", "ddpg-her", "--profile", "smoke", "-o", str(folder)]):
        result = _invoke(*args)
        assert result.exit_code == 2 and "inside the run folder" in result.output, (args,
                                                                                   result.output)
    assert not (folder / "report").exists() and not (folder / "ship").exists() and \
        not (folder / "more").exists()


def test_a_primitive_library_folder_that_is_a_link_is_refused(tmp_path: Path,
                                                              library: Path) -> None:
    """``primitives/<task>`` planted as a link: training a primitive there is refused, and
    copying a primitive onto a link refuses too."""
    from dmfbench.experiments.primitives import copy_primitive

    outside = _precious(tmp_path)
    results = tmp_path / "results"
    (results / "primitives").mkdir(parents=True)
    (results / "primitives" / "push").symlink_to(outside, target_is_directory=True)
    sets = [x for item in TINY for x in ("--set", item)]
    result = _invoke("primitives", "train", "-t", "push", "--profile", "smoke",
                     "-o", str(results), *sets)
    assert result.exit_code in (1, 2) and "is a link" in result.output, result.output
    assert _untouched(outside)
    source = next(library.glob("primitives/push/p1/*"))
    (tmp_path / "dest").symlink_to(outside, target_is_directory=True)
    with pytest.raises(ValueError, match="is a link"):
        copy_primitive(source, tmp_path / "dest")
    assert _untouched(outside)


@pytest.mark.parametrize("content", ["fifo", "binary", "digits", "deep toml", "deep yaml",
                                     "yaml twice", "folder"])
@pytest.mark.parametrize("option", ["--variants", "--config"])
def test_variant_and_config_files_that_are_not_ours_are_one_line_errors(
        tmp_path: Path, content: str, option: str) -> None:
    """A pipe (once reported "not found", and a blocking read), a binary file, an integer of
    5,000 digits, nesting 10,000 deep, a YAML key given twice (the last silently won), a folder:
    each a one-line error naming the file, exit 2, nothing trained."""
    import os

    suffix = ".yaml" if "yaml" in content else ".toml"
    path = tmp_path / f"input{suffix}"
    if content == "fifo":
        os.mkfifo(path)
    elif content == "binary":
        path.write_bytes(bytes(range(256)))
    elif content == "digits":
        path.write_text("[[variant]]\nname = 'x'\ntask = 'push'\nseed = " + "9" * 5000 + "\n"
                        if option == "--variants" else "seed = " + "9" * 5000 + "\n")
    elif content == "deep toml":
        path.write_text("a = " + "[" * 10_000 + "]" * 10_000 + "\n")
    elif content == "deep yaml":
        path.write_text("a: " + "[" * 10_000 + "]" * 10_000 + "\n")
    elif content == "yaml twice":
        path.write_text("gamma: 0.9\ngamma: 0.5\n" if option == "--config" else
                        "variant:\n- name: a\n  name: b\n")
    else:
        path.mkdir()
    results = tmp_path / "results"
    result = _invoke("run", "-m", "ddpg-her", "--profile", "smoke", "-o", str(results),
                     option, str(path))
    lines = [ln for ln in result.output.splitlines() if ln.strip()]
    assert result.exit_code == 2 and len(lines) == 1, result.output
    assert lines[0].startswith("error:") and str(path) in lines[0], result.output
    assert not results.exists() or not any(results.iterdir())


@pytest.mark.slow
def test_nonsense_options_are_one_line_errors(tmp_path: Path) -> None:
    """Options that were accepted and silently did nothing, or crashed: each a one-line error."""
    from dmfbench.experiments.runs import execute
    from dmfbench.experiments.spec import make_spec

    results = tmp_path / "results"
    folder, _ = execute(make_spec("ddpg-her", "push", "env-1", 0, "smoke", TINY), results,
                        log=lambda _: None)
    (tmp_path / "a-file").write_text("in the way")
    for args, needle in (
            (["export", "-r", str(results), "-o", str(tmp_path / "x"), "--profile", "quick"],
             "no complete run"),
            (["evaluate", "--run", str(folder), "-n", "1", "--episode-seed", "-1"],
             "--episode-seed -1"),
            (["envs", "render", "env-1", "--width", "-5", "-o", str(tmp_path / "x.png")],
             "--width -5"),
            (["run", "-m", "ddpg-her", "--profile", "smoke", "-o", str(results), "--set",
              "primitive_max_steps=10"], "primitive_max_steps=10"),
            # A mistyped folder read as a grid with no runs, or an empty library.
            (["status", "-r", str(tmp_path / "resluts")], "resluts does not exist"),
            (["primitives", "list", "-r", str(tmp_path / "resluts")], "resluts does not exist"),
            (["primitives", "list", "-r", str(folder / "config.json")], "is a file"),
            # An OS error in words, not "[Errno 17] File exists: '...'".
            (["report", "-r", str(results), "-o", str(tmp_path / "a-file")],
             "a-file: a file is there, where a folder is needed")):
        result = _invoke(*args)
        lines = [ln for ln in result.output.splitlines() if ln.strip()]
        assert result.exit_code == 2 and len(lines) == 1 and needle in lines[0], (args,
                                                                                 result.output)
    assert not (tmp_path / "x").exists() and not (tmp_path / "x.png").exists()
