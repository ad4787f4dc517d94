"""`dmfbench evaluate`: a trained policy rebuilt from its folder alone reproduces the run's last
checkpoint, on moved folders and DMF runs whose primitives are gone, and on other variants."""

from __future__ import annotations

import csv
import json
import shutil
from pathlib import Path

import pytest
from typer.testing import CliRunner

from dmfbench.cli import app
from dmfbench.experiments.evaluate import evaluate_run
from dmfbench.experiments.rundir import RunFolder
from dmfbench.experiments.runs import execute
from dmfbench.experiments.spec import make_spec

from .conftest import TINY

runner = CliRunner()


@pytest.mark.slow
@pytest.mark.parametrize(("method", "options"), [
    ("ddpg-her-mgr", []), ("tl", []), ("dmf3-mgr", []),
    ("dmf2-mgr", ["dmf_critic_init=fused"])])
def test_evaluate_reproduces_the_last_checkpoint_from_a_moved_folder(
        method: str, options: list[str], library: Path, tmp_path: Path) -> None:
    results = tmp_path / "results"
    shutil.copytree(library / "primitives", results / "primitives")
    folder, rows = execute(make_spec(method, "push", "env-2", 0, "smoke", [*TINY, *options]),
                           results, log=lambda _: None)
    record = json.loads((folder / "config.json").read_text())
    assert all(not Path(p).is_absolute() and (results / p / "manifest.json").is_file()
               for p in record["primitives"]), record["primitives"]
    moved = tmp_path / "elsewhere" / folder.name
    shutil.copytree(folder, moved)
    shutil.rmtree(results)  # primitives and all: the folder alone must do
    result = evaluate_run(moved, episodes=rows[-1].eval_episodes)
    assert result.success_rate == pytest.approx(rows[-1].success_rate)
    assert result.mean("sparse_return") == pytest.approx(rows[-1].sparse_return)
    assert result.mean("mgr_return") == pytest.approx(rows[-1].mgr_return, rel=1e-5)


@pytest.mark.slow
def test_evaluate_cli_other_variant_csv_and_errors(library: Path, tmp_path: Path) -> None:
    folder, _ = execute(make_spec("ddpg-her", "push", "env-1", 0, "smoke", TINY), tmp_path,
                        log=lambda _: None)
    out = tmp_path / "episodes.csv"
    result = runner.invoke(app, ["evaluate", "--run", str(folder), "--env", "env-3", "-n", "3",
                                 "--stochastic", "--csv", str(out)])
    assert result.exit_code == 0, result.output
    assert "on push/env-3, 3 stochastic episodes: success" in result.output
    rows = list(csv.DictReader(out.open()))
    assert [r["seed"] for r in rows] == ["10000", "10001", "10002"]
    assert all(r["length"] == "50" for r in rows)
    # "-" is standard output: the CSV alone, nothing else on it.
    piped = runner.invoke(app, ["evaluate", "--run", str(folder), "--env", "env-3", "-n", "3",
                                "--stochastic", "--csv", "-"])
    assert piped.exit_code == 0 and piped.output == out.read_text(), piped.output
    bad = runner.invoke(app, ["evaluate", "--run", str(tmp_path / "nope")])
    assert bad.exit_code == 2 and "cannot evaluate" in bad.output
    assert runner.invoke(app, ["evaluate", "--run", str(folder), "--video", "x.avi"]
                         ).exit_code == 2
    assert RunFolder(folder).rows()  # untouched


def test_a_missing_video_writer_is_named_before_any_episode(tmp_path, monkeypatch) -> None:
    """Without imageio-ffmpeg an MP4 is refused up front (the run folder is not even read),
    saying what to install; a GIF does not need it."""
    import importlib.util

    import pytest

    from dmfbench.experiments.evaluate import check_video_writer, evaluate_run

    real = importlib.util.find_spec
    monkeypatch.setattr(importlib.util, "find_spec",
                        lambda name, *a: None if name == "imageio_ffmpeg" else real(name, *a))
    with pytest.raises(ValueError, match="needs imageio-ffmpeg"):
        evaluate_run(tmp_path / "no-such-run", video=tmp_path / "out.mp4")
    if real("imageio") is not None:
        check_video_writer(tmp_path / "out.gif")  # imageio alone suffices


@pytest.mark.slow
def test_a_redefined_variant_is_named_not_silently_evaluated(tmp_path: Path) -> None:
    """A run trained on a user variant, evaluated where another file defines that name anew
    (mass 0.8 where it trained on 0.4), would meet other physics under the same name: a
    one-line error says so."""
    import dataclasses

    from dmfbench.envs import load_variants_file, register_variant

    variants = tmp_path / "v.toml"
    variants.write_text('[[variant]]\nname = "heavy"\ntask = "push"\nrole = "target"\n'
                        'description = "a heavy box"\nobject = { mass = 0.4 }\n')
    (trained,) = load_variants_file(variants)
    folder, _ = execute(make_spec("ddpg-her", "push", "heavy", 0, "smoke", TINY), tmp_path,
                        log=lambda _: None)
    # What loading another file that defines "heavy" in a fresh process leaves registered.
    register_variant(dataclasses.replace(trained, object=dataclasses.replace(
        trained.object, mass=0.8)), replace=True)
    try:
        with pytest.raises(ValueError, match=r"object.mass 0.4 -> 0.8.*--env NAME"):
            evaluate_run(folder, episodes=1)
    finally:
        register_variant(trained, replace=True)
    assert evaluate_run(folder, episodes=1).episodes
