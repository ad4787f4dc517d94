"""Integrity and security: no injected MJCF, no stale or corrupt result reused, every hostile input
a one-line error with exit 2, grid exit codes, workers that die with their grid."""

from __future__ import annotations

import dataclasses
import json
import os
import signal
import subprocess
import sys
import time
import xml.etree.ElementTree as ET
from pathlib import Path

import mujoco
import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st
from typer.testing import CliRunner

from dmfbench.cli import app
from dmfbench.envs import VariantError, get_variant, load_variants_file
from dmfbench.envs.mjcf import link_assets, variant_xml
from dmfbench.envs.spec import variant_from_dict
from dmfbench.experiments.rundir import RunFolder
from dmfbench.experiments.runs import execute
from dmfbench.experiments.spec import make_spec

from .conftest import TINY

runner = CliRunner()

INJECTIONS = [
    'wood --><geom name="evilwall" type="box" size="0.3 0.3 0.3" pos="0 0 0.5"/><!-- x',
    '--><include file="/etc/passwd"/><!--',
    "wood\n<geom/>",
    "a & b",
    "x\x00y",
]


def _variant_dict(**changes: object) -> dict:
    base: dict[str, object] = {
            "name": "probe", "task": "push", "role": "target", "description": "a probe",
            "object": {"shape": "box", "size": [0.02, 0.02, 0.02], "mass": 1.0},
            "surface": {"name": "cork", "friction": 0.8}, "obstacles": []}
    base.update(changes)
    return base


def _geoms(xml: str) -> list[str]:
    root = ET.fromstring(xml)
    return [g.get("name", "") for g in root.iter("geom")]


@pytest.mark.parametrize("payload", INJECTIONS)
def test_markup_in_names_and_descriptions_is_refused(payload: str) -> None:
    for where in ("surface", "description", "name"):
        data = _variant_dict()
        if where == "surface":
            data["surface"] = {"name": payload, "friction": 0.8}
        else:
            data[where] = payload
        with pytest.raises(VariantError, match=where):
            variant_from_dict(data, "v.toml", "variant[0]")


@pytest.mark.parametrize("payload", INJECTIONS)
def test_a_spec_built_in_python_cannot_inject_either(payload: str, tmp_path: Path) -> None:
    spec = get_variant("push", "env-3")
    hostile = dataclasses.replace(spec, description=payload,
                                  surface=dataclasses.replace(spec.surface, name=payload))
    xml = variant_xml(hostile)
    assert _geoms(xml) == _geoms(variant_xml(spec))
    root = ET.fromstring(xml)
    assert [i.get("file") for i in root.iter("include")] == [
        "fetch_assets/fetch/shared.xml", "fetch_assets/fetch/robot.xml"]
    path = tmp_path / "hostile.xml"
    path.write_text(xml)
    link_assets(tmp_path)
    assert mujoco.MjModel.from_xml_path(str(path)).ngeom == \
        mujoco.MjModel.from_xml_path(str(_write_xml(tmp_path, spec))).ngeom


def _write_xml(folder: Path, spec) -> Path:
    path = folder / "benign.xml"
    path.write_text(variant_xml(spec))
    return path


finite = st.floats(min_value=-1e3, max_value=1e3, allow_nan=False)
anything = st.one_of(st.floats(), st.integers(), st.text(max_size=30), st.none(), st.booleans(),
                     st.lists(st.floats(), max_size=4))


@settings(max_examples=150, deadline=None, suppress_health_check=[HealthCheck.too_slow])
@given(name=st.one_of(st.text(max_size=20), anything), description=st.one_of(st.text(), anything),
       surface=st.one_of(st.text(max_size=30), anything),
       size=st.one_of(st.lists(finite, min_size=1, max_size=4), anything),
       mass=st.one_of(finite, anything), friction=st.one_of(finite, anything),
       rgba=st.one_of(st.lists(finite, min_size=4, max_size=4), anything),
       shape=st.sampled_from(["box", "cylinder", "bread", "lemon", "cereal_box", "<geom/>"]),
       obstacles=st.lists(st.fixed_dictionaries({
           "xy": st.lists(finite, min_size=2, max_size=2),
           "size": st.lists(st.floats(0.001, 0.5), min_size=3, max_size=3)}), max_size=3))
def test_fuzzed_variants_are_refused_or_hold_exactly_their_geoms(
        name, description, surface, size, mass, friction, rgba, shape, obstacles) -> None:
    data = _variant_dict(name=name, description=description, obstacles=obstacles,
                         object={"shape": shape, "size": size, "mass": mass,
                                 "friction": friction, "rgba": rgba},
                         surface={"name": surface, "friction": 0.5})
    try:
        spec = variant_from_dict(data, "fuzz.toml", "variant[0]")
    except VariantError as exc:
        assert "\n" not in str(exc) and str(exc).startswith("fuzz.toml: ")
        return
    geoms = _geoms(variant_xml(spec))
    expected_object = {"box": 1, "cereal_box": 1, "cylinder": 1, "bread": 2, "lemon": 3}
    assert sum(g.startswith("object0") for g in geoms) == expected_object[spec.object.shape]
    assert sum(g.startswith("obstacle") for g in geoms) == len(spec.obstacles)
    assert set(geoms) - {"floor0", "table0"} <= {
        g for g in geoms if g.startswith(("object0", "obstacle", "robot0:"))}


def test_duplicate_names_in_one_file(tmp_path: Path) -> None:
    text = "".join(f'[[variant]]\nname = "twin"\ntask = "push"\ndescription = "{d}"\n'
                   for d in ("first", "second"))
    path = tmp_path / "v.toml"
    path.write_text(text)
    with pytest.raises(VariantError, match="'twin' is defined twice"):
        load_variants_file(path)


def test_yaml_alias_bomb_binary_and_oversized_files(tmp_path: Path) -> None:
    bomb = tmp_path / "bomb.yaml"
    lines = ['a: &a ["x","x","x","x","x","x","x","x","x"]']
    lines += [f"{chr(98 + i)}: &{chr(98 + i)} [*{chr(97 + i)},*{chr(97 + i)},*{chr(97 + i)}]"
              for i in range(8)]
    bomb.write_text("\n".join(lines) + "\nvariant: [*i]\n")
    start = time.monotonic()
    with pytest.raises(VariantError, match=r"anchors|aliases"):
        load_variants_file(bomb)
    assert time.monotonic() - start < 2
    binary = tmp_path / "blob.toml"
    binary.write_bytes(bytes(range(256)) * 4)
    with pytest.raises(VariantError, match=f"{binary}: not UTF-8 text"):
        load_variants_file(binary)
    big = tmp_path / "big.toml"
    big.write_text("# " + "x" * (2 << 20))
    with pytest.raises(VariantError, match="larger than 1,048,576 bytes"):
        load_variants_file(big)


@pytest.mark.slow
def test_redefined_variant_is_another_run_and_its_spec_is_recorded(tmp_path: Path) -> None:
    mug = tmp_path / "a.toml"
    mug.write_text('[[variant]]\nname = "thing"\ntask = "push"\n'
                   'object = { shape = "cylinder", size = [0.03, 0.03], mass = 0.4 }\n')
    load_variants_file(mug)
    first = make_spec("ddpg-her", "push", "thing", 0, "smoke", TINY)
    first_id = first.run_id
    folder, _ = execute(first, tmp_path / "r", log=lambda _: None)
    recorded = json.loads((folder / "config.json").read_text())["variant"]
    assert recorded["object"]["mass"] == 0.4
    heavy = tmp_path / "b.toml"
    heavy.write_text('[[variant]]\nname = "thing"\ntask = "push"\n'
                     'object = { shape = "box", size = [0.03, 0.03, 0.03], mass = 10.0 }\n'
                     'surface = { name = "ice", friction = 0.02 }\n'
                     'obstacles = [ { xy = [0.12, 0.12] } ]\n')
    load_variants_file(heavy)
    second = make_spec("ddpg-her", "push", "thing", 0, "smoke", TINY)
    assert second.run_id != first_id
    assert first.run_id == first_id, "a spec keeps the identity it was made with"
    again, _ = execute(second, tmp_path / "r", log=lambda _: None)
    assert again != folder and json.loads((again / "config.json").read_text())["variant"][
        "object"]["mass"] == 10.0


def test_primitive_keys_follow_their_variants_spec() -> None:
    from dmfbench.envs import register_variant
    from dmfbench.experiments.primitives import primitive_key

    config = make_spec("ddpg-her", "push", "env-1", 0, "smoke", TINY).config
    stock = get_variant("push", "p2")
    before = primitive_key("push", "p2", "smoke", 0, config)
    try:
        register_variant(dataclasses.replace(stock, object=dataclasses.replace(
            stock.object, mass=3.0)), replace=True)
        assert primitive_key("push", "p2", "smoke", 0, config) != before
    finally:
        register_variant(stock, replace=True)
    assert primitive_key("push", "p2", "smoke", 0, config) == before
    # A target run's own budget is not the primitives': they are shared, not retrained.
    longer = make_spec("ddpg-her", "push", "env-1", 0, "smoke", [*TINY, "epoch_steps=7",
                                                                 "checkpoints=1,2"]).config
    assert primitive_key("push", "p2", "smoke", 0, longer) == before


CORRUPTIONS = {
    "weights truncated": lambda f: _cut(f / "model.safetensors", 100),
    "weights garbage": lambda f: (f / "model.safetensors").write_bytes(b"garbage" * 50),
    "weights empty": lambda f: (f / "model.safetensors").write_bytes(b""),
    "weights deleted": lambda f: (f / "model.safetensors").unlink(),
    "tensor bytes flipped": lambda f: _flip(f / "model.safetensors"),
    "last csv row cut": lambda f: _cut(f / "checkpoints.csv", -6),
    "csv value abc": lambda f: _replace_value(f / "checkpoints.csv"),
    "model.json garbage": lambda f: (f / "model.json").write_text("{not json"),
    "timing.csv garbage": lambda f: (f / "timing.csv").write_bytes(b"\xff\xfe\x00garbage"),
    "config.json profile 5": lambda f: _edit_record(f, profile=5),
    "config.json checkpoints 1.5": lambda f: _edit_record(f, config={"checkpoints": [1.5, 2]}),
    "manifest deleted": lambda f: (f / "manifest.json").unlink(),
}


def _cut(path: Path, n: int) -> None:
    data = path.read_bytes()
    path.write_bytes(data[:n])  # n < 0 cuts from the end


def _flip(path: Path) -> None:
    data = bytearray(path.read_bytes())
    data[-10] ^= 0xFF  # inside the tensor data, after the header
    path.write_bytes(bytes(data))


def _replace_value(path: Path) -> None:
    lines = path.read_text().splitlines()
    cells = lines[-1].split(",")
    cells[2] = "abc"
    lines[-1] = ",".join(cells)
    path.write_text("\n".join(lines) + "\n")


def _edit_record(folder: Path, **changes: object) -> None:
    record = json.loads((folder / "config.json").read_text())
    record.update(changes)
    (folder / "config.json").write_text(json.dumps(record))


@pytest.fixture(scope="module")
def finished(tmp_path_factory: pytest.TempPathFactory) -> Path:
    """One complete smoke run, copied for each corruption."""
    root = tmp_path_factory.mktemp("finished")
    folder, _ = execute(make_spec("ddpg-her", "push", "env-1", 0, "smoke", TINY), root,
                        log=lambda _: None)
    return folder


@pytest.mark.slow
@pytest.mark.parametrize("name", sorted(CORRUPTIONS))
def test_every_corruption_is_detected_skipped_and_retrained(name: str, finished: Path,
                                                            tmp_path: Path) -> None:
    import shutil

    from dmfbench.analysis.report import write_report
    from dmfbench.experiments.status import folder_state

    results = tmp_path / "results"
    folder = results / finished.name
    shutil.copytree(finished, folder)
    assert RunFolder(folder).is_complete()
    CORRUPTIONS[name](folder)
    assert RunFolder(folder).problems(need_model=True), name
    assert folder_state(folder) == "corrupt"
    # The report skips it and says why (here it is the only run: a clear error instead).
    with pytest.raises(ValueError, match="no complete runs"):
        write_report(results, tmp_path / "out", figures=False)
    status = runner.invoke(app, ["status", "--results", str(results)])
    assert "corrupt" in status.output
    # A plain run trains it again and keeps the damaged folder aside as evidence.
    spec = make_spec("ddpg-her", "push", "env-1", 0, "smoke", TINY)
    again, _ = execute(spec, results, log=lambda _: None)
    assert RunFolder(again).is_complete(need_model=True)
    assert (results / f"{finished.name}.corrupt-1").is_dir()


def test_report_names_a_corrupt_run_beside_good_ones(finished: Path, tmp_path: Path) -> None:
    import shutil

    from dmfbench.analysis.report import write_report

    results = tmp_path / "results"
    shutil.copytree(finished, results / finished.name)
    bad = results / (finished.name[:-1] + "x")
    shutil.copytree(finished, bad)
    _replace_value(bad / "checkpoints.csv")
    report = write_report(results, tmp_path / "out", figures=False)
    skipped = dict(report.skipped)
    assert bad.name in skipped and "SHA-256" in skipped[bad.name]


def test_records_only_export_reports_and_verifies(finished: Path, tmp_path: Path) -> None:
    exported = RunFolder(finished).export_records(tmp_path / "ship" / finished.name)
    assert exported.is_complete() and not exported.is_complete(need_model=True)
    assert not (exported.path / "model.safetensors").exists()
    manifest = exported.read_manifest()
    assert set(manifest["not_shipped"]) == {"model.safetensors", "model.json"}
    # Exported again (a shipped record copied into a results folder and exported back): the
    # weights' sizes and hashes are still on record, the manifest unchanged to the byte.
    again = exported.export_records(tmp_path / "again" / finished.name)
    assert again.file("manifest.json").read_bytes() == exported.file("manifest.json").read_bytes()
    _cut(exported.path / "checkpoints.csv", -3)
    assert not exported.is_complete()


@pytest.mark.parametrize(("args", "needle"), [
    (["--set", "buffer_size=1000000000000"], "buffer_size"),
    (["--set", "net_arch=65536,65536,65536"], "the networks need at least"),
    (["--set", "batch_size=1000000", "--set", "buffer_size=1000000",
      "--set", "net_arch=65536"], "the networks need at least"),
    (["--set", "batch_size=100000000"], "batch_size"),
    (["--set", "mgr_mu=nan"], "mgr_mu"),
    (["--set", "noise_std=inf"], "noise_std"),
    (["--set", "epoch_steps=1e23"], "epoch_steps"),
    (["--set", "epoch_steps=100000000000"], "epoch_steps"),
    (["--method", "tl", "--primitives", "p1,p2"], "--primitives"),
    (["--seed", str(2 ** 40)], "--seed"),
    (["--set", "device=cuda"], "device=cuda"),
])
def test_bad_run_inputs_are_one_line_errors_and_leave_no_folder(args: list[str], needle: str,
                                                                tmp_path: Path) -> None:
    import torch

    if "device=cuda" in args and torch.cuda.is_available():
        pytest.skip("this machine has a GPU")
    base = ["run", "--task", "push", "--env", "env-1", "--profile", "smoke", "-o", str(tmp_path)]
    if "--method" not in args:
        base += ["--method", "ddpg-her"]
    result = runner.invoke(app, base + args)
    assert result.exit_code == 2, result.output
    lines = [ln for ln in result.output.splitlines() if ln.strip()]
    assert len(lines) == 1 and needle in lines[0] and lines[0].startswith("error:"), result.output
    assert not [p for p in tmp_path.iterdir() if p.name != "primitives"]


@pytest.mark.parametrize(("toml", "needle"), [
    ('object = { size = [1e-12, 0.02, 0.02] }', "object.size[0]"),
    ('object = { mass = 1e-300 }', "object.mass"),
    ('object = { size = [5.0, 0.02, 0.02] }', "object.size[0]"),
    ('object = { size = [1e300, 0.02, 0.02] }', "object.size[0]"),
    ('object = { rgba = [2.0, 0.0, 0.0, 1.0] }', "object.rgba[0]"),
    ('obstacles = [ { xy = [0.1, 0.1], size = [100.0, 0.02, 0.02] } ]', "obstacles[0].size[0]"),
    ("obstacles = [" + ",".join("{ xy = [0.2, 0.3] }" for _ in range(3000)) + "]", "at most 8"),
    ('description = { a = 1 }', "description"),
])
def test_bad_variant_files_are_one_line_errors(toml: str, needle: str, tmp_path: Path) -> None:
    path = tmp_path / "v.toml"
    path.write_text(f'[[variant]]\nname = "odd"\ntask = "push"\n{toml}\n')
    result = runner.invoke(app, ["envs", "list", "--variants", str(path)])
    assert result.exit_code == 2
    lines = [ln for ln in result.output.splitlines() if ln.strip()]
    assert len(lines) == 1 and needle in lines[0] and str(path) in result.output, result.output


def test_status_and_grid_plan_errors(tmp_path: Path) -> None:
    afile = tmp_path / "file"
    afile.write_text("x")
    result = runner.invoke(app, ["status", "--results", str(afile)])
    assert result.exit_code == 2 and "is a file" in result.output
    for content in (b"\x00\xff binary", b'{"jobs": [{"folder": 3}]}', b"[1, 2]"):
        (tmp_path / "grid.json").write_bytes(content)
        result = runner.invoke(app, ["status", "--results", str(tmp_path)])
        assert result.exit_code == 2 and "grid.json: " in result.output, result.output
        assert "not a grid plan" in result.output


@pytest.mark.parametrize("record", [
    {"status": "running"}, {"status": "running", "method": 3},
    {"status": "running", "method": "dmf2-mgr", "profile": "quick", "config": {"algo": [1]}},
    {"status": "running", "method": "dmf2-mgr", "profile": "quick", "config": {},
     "identity": {"primitives": 7}},
    {"status": "running", "method": "ddpg-her", "code_version": ["x"]},
])
def test_status_reads_a_malformed_record_as_data(record: dict, tmp_path: Path) -> None:
    """A run folder someone handed you whose ``config.json`` lacks a field or holds one of the
    wrong type is still a row of ``status`` (its plan's name for it), never a traceback."""
    (tmp_path / "grid.json").write_text(json.dumps({"jobs": [
        {"kind": "run", "folder": "r", "task": "push", "env": "env-1", "method": "ddpg-her",
         "seed": 0, "total_env_steps": 100}]}))
    (tmp_path / "r").mkdir()
    (tmp_path / "r" / "config.json").write_text(json.dumps(record))
    (tmp_path / "r" / "state.json").write_text("{}")
    result = runner.invoke(app, ["status", "--results", str(tmp_path)], terminal_width=120)
    assert result.exit_code == 0 and "interrupted" in result.output, result.output
    assert "push/env-1 " in result.output


@pytest.mark.slow
def test_grid_exit_codes(tmp_path: Path) -> None:
    base = ["grid", "--methods", "ddpg-her", "--tasks", "push", "--envs", "env-1", "--seeds", "1",
            "-o", str(tmp_path / "ok"), "--workers", "1"]
    sets = [x for item in TINY for x in ("--set", item)]
    assert runner.invoke(app, base + sets).exit_code == 0
    failing = [*base[:-4], "-o", str(tmp_path / "bad"), "--workers", "1", "--retries", "0"]
    result = runner.invoke(app, failing + sets + ["--set", "learning_rate=1e30",
                                                 "--set", "obs_norm=false"])
    assert result.exit_code == 1, result.output
    assert "error: 1" not in result.output
    assert runner.invoke(app, ["grid", "--methods", "nope"]).exit_code == 2


@pytest.mark.slow
def test_killing_the_grid_stops_its_workers(tmp_path: Path) -> None:
    """Its workers die with it, and it leaves nothing in the temporary folder (the jobs go to
    the workers on their standard input)."""
    sets = [x for item in [*TINY, "epoch_steps=400"] for x in ("--set", item)]
    temp = tmp_path / "temp"
    temp.mkdir()
    grid = subprocess.Popen([sys.executable, "-m", "dmfbench.cli", "grid", "--methods",
                             "ddpg-her", "--tasks", "push", "--envs", "env-1", "--seeds", "1",
                             "-o", str(tmp_path / "results"), "--workers", "1", *sets],
                            stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL,
                            env={**os.environ, "TMPDIR": str(temp)})
    deadline = time.monotonic() + 120
    workers: list[int] = []
    while not workers and time.monotonic() < deadline:
        out = subprocess.run(["pgrep", "-P", str(grid.pid), "-f", "dmfbench.experiments.worker"],
                             capture_output=True, text=True).stdout
        workers = [int(p) for p in out.split()]
        time.sleep(0.2)
    assert workers, "no worker started"
    os.kill(grid.pid, signal.SIGKILL)
    grid.wait()
    deadline = time.monotonic() + 30
    while time.monotonic() < deadline and any(_alive(p) for p in workers):
        time.sleep(0.2)
    assert not any(_alive(p) for p in workers), "a worker outlived its grid"
    assert not [p.name for p in temp.iterdir() if p.name.startswith("dmfbench")]


def _alive(pid: int) -> bool:
    try:
        os.kill(pid, 0)
    except ProcessLookupError:
        return False
    try:  # a zombie waiting for its (dead) parent's reaper is not running
        return Path(f"/proc/{pid}/stat").read_text().split()[2] != "Z"
    except OSError:
        return False


def test_mujoco_warnings_go_to_the_run_folder(tmp_path: Path, monkeypatch) -> None:
    from dmfbench.experiments.trainer import _log_mujoco_warnings

    monkeypatch.chdir(tmp_path)
    _log_mujoco_warnings(tmp_path / "run" / "mujoco.log")
    (tmp_path / "run").mkdir()
    model = mujoco.MjModel.from_xml_string(
        '<mujoco><worldbody><body><freejoint/><geom size="0.1"/></body></worldbody></mujoco>')
    data = mujoco.MjData(model)
    data.qvel[:] = 1e30
    mujoco.mj_step(model, data)
    assert "unstable" in (tmp_path / "run" / "mujoco.log").read_text()
    assert not (tmp_path / "MUJOCO_LOG.TXT").exists()


@pytest.mark.slow
def test_exported_records_give_the_same_report(tmp_path: Path, library: Path) -> None:
    import shutil

    from dmfbench.analysis.report import write_report
    from dmfbench.analysis.results import export_results
    from dmfbench.experiments.backends import LocalBackend
    from dmfbench.experiments.grid import GridSpec, plan, run_grid

    results = tmp_path / "results"
    shutil.copytree(library / "primitives", results / "primitives")
    grid = GridSpec(["ddpg-her", "dmf2"], ["push"], ["env-1"], [0, 1], "smoke", TINY)
    outcomes = run_grid(plan(grid, results), LocalBackend(2))
    assert all(o.state in ("done", "skipped") for o in outcomes)
    shipped = tmp_path / "shipped"
    written, _ = export_results(results, shipped, "smoke")
    assert len([w for w in written if "primitives" not in str(w)]) == 4
    assert not list(shipped.glob("*/model.safetensors")) and not list(shipped.glob("*/tb"))
    assert list(shipped.glob("primitives/push/p1/*/model.safetensors"))
    write_report(results, tmp_path / "a", figures=False)
    write_report(shipped, tmp_path / "b", figures=False)
    for name in ("table.csv", "table.md", "table.tex", "paper_vs_measured.csv", "verdicts.json"):
        assert (tmp_path / "a" / name).read_text() == (tmp_path / "b" / name).read_text(), name
    # Exported onto itself: a one-line error before anything is written (it once copied each
    # run's records onto themselves, then failed on the first primitive with shutil's message).
    before = {p: p.read_bytes() for p in shipped.rglob("*") if p.is_file()}
    same = runner.invoke(app, ["export", "--results", str(shipped), "-o",
                               str(shipped / ".." / "shipped")])
    assert same.exit_code == 2 and "is the results folder itself" in same.output, same.output
    assert len(same.output.strip().splitlines()) == 1
    assert {p: p.read_bytes() for p in shipped.rglob("*") if p.is_file()} == before
