"""Every method end to end on a tiny budget, the run folder's records, TL initialisation, and
saved models that act as the trained ones."""

from __future__ import annotations

import csv
import json
from pathlib import Path
from typing import Any

import numpy as np
import pytest
import torch
from typer.testing import CliRunner

from dmfbench.cli import app
from dmfbench.experiments.primitives import list_library
from dmfbench.experiments.provenance import code_digest, cpu_identity
from dmfbench.experiments.runs import execute
from dmfbench.experiments.spec import make_spec, needed_primitives
from dmfbench.rl.methods import LISTED, parse_method
from dmfbench.rl.models import ModelFileError, load_state
from dmfbench.rl.training import build_model, make_env

from .conftest import TINY


@pytest.mark.slow
@pytest.mark.parametrize("method", LISTED)
def test_every_method_runs_end_to_end(method: str, library: Path) -> None:
    spec = make_spec(method, "push", "env-2", 0, "smoke", TINY)
    folder, rows = execute(spec, library, log=lambda _: None)
    # Checkpoint 0 is the initial policy, before any update.
    assert [r.label for r in rows] == [0, 50, 100, 150, 200]
    assert [r.env_steps for r in rows] == [0, 100, 200, 300, 400]
    assert all(0.0 <= r.success_rate <= 1.0 for r in rows)
    assert all(-50.0 <= r.sparse_return <= 0.0 for r in rows)
    record = json.loads((folder / "config.json").read_text())
    assert record["status"] == "done" and record["seed"] == 0
    assert record["checkpoint_env_steps"] == {"0": 0, "50": 100, "100": 200, "150": 300,
                                              "200": 400}
    assert record["config"]["epoch_steps"] == 2 and record["code_version"]
    assert record["code_digest"] == code_digest()  # the files that trained it, exactly
    assert record["wall_s"] > 0 and record["versions"]["mujoco"]
    assert record["host"]["cpu"]  # the machine behind the wall time (/proc/cpuinfo names it)
    assert record["host"]["cpu_id"] == cpu_identity()  # and its core: vendor, family, model
    assert record["versions"]["blas"] and record["host"]["torch_threads"] == 1
    n_prims = parse_method(method).n_primitives
    assert len(record["primitives"]) == n_prims
    with (folder / "checkpoints.csv").open() as handle:
        assert len(list(csv.DictReader(handle))) == 5
    assert (folder / "model.safetensors").is_file() and list((folder / "tb").iterdir())


def test_tl_starts_from_the_primitive(library: Path) -> None:
    spec = make_spec("tl", "push", "env-1", 0, "smoke", TINY)
    source = Path(next(r["path"] for r in list_library(library) if r["variant"] == "p1"))
    state, _ = load_state(source)
    env = make_env("push", "env-1", spec.config, mgr=False, noise_std=0.0)
    model = build_model(parse_method("tl"), spec.config, env, 0, [source])
    for key, value in model.policy.state_dict().items():
        torch.testing.assert_close(value, state[key])


@pytest.mark.parametrize(("part", "fresh"), [("critic", "actor"), ("actor", "critic")])
def test_tl_of_one_part_leaves_the_other_fresh(library: Path, part: str, fresh: str) -> None:
    """``tl_transfer=critic`` (or ``actor``): that part and its target are the primitive's, the
    other part is what a scratch run of the same seed starts with, the normaliser is the
    primitive's."""
    spec = make_spec("tl", "push", "env-1", 0, "smoke", [*TINY, f"tl_transfer={part}"])
    source = Path(next(r["path"] for r in list_library(library) if r["variant"] == "p1"))
    state, _ = load_state(source)
    env = make_env("push", "env-1", spec.config, mgr=False, noise_std=0.0)
    model = build_model(parse_method("tl"), spec.config, env, 0, [source]).policy.state_dict()
    scratch = build_model(parse_method("ddpg-her"), spec.config, env, 0).policy.state_dict()
    moved = [k for k in model if k.startswith((f"{part}.", f"{part}_target."))
             and ".normalizer." not in k]
    kept = [k for k in model if k.startswith((f"{fresh}.", f"{fresh}_target."))
            and ".normalizer." not in k]
    assert moved and kept
    for key in moved:
        torch.testing.assert_close(model[key], state[key])
    for key in kept:
        torch.testing.assert_close(model[key], scratch[key])
    assert not any(torch.equal(model[k], state[k]) for k in kept if k.endswith(".weight"))
    torch.testing.assert_close(model["obs_normalizer.mean"], state["obs_normalizer.mean"])


@pytest.mark.slow
def test_saved_model_acts_like_the_trained_one(library: Path) -> None:
    spec = make_spec("dmf2-mgr", "push", "env-1", 1, "smoke", TINY, ["p1", "p3"])
    # Seed 1 has no primitives yet: they are trained first.
    folder, _ = execute(spec, library, log=lambda _: None)
    record = json.loads((folder / "config.json").read_text())
    assert [Path(p).parent.name for p in record["primitives"]] == ["p1", "p3"]
    env = make_env("push", "env-1", spec.config, mgr=False, noise_std=0.0)
    dirs = [library / p for p in record["primitives"]]  # relative to the results root
    fresh = build_model(parse_method("dmf2-mgr"), spec.config, env, 5, dirs)
    state, meta = load_state(folder)
    fresh.policy.load_state_dict(state, strict=True)
    assert meta["env_steps"] == 400
    obs, _ = env.reset(seed=3)
    trained_norm = state["obs_normalizer.mean"]
    assert float(trained_norm.abs().sum()) > 0, "the normaliser statistics are saved"
    action, _ = fresh.predict(obs, deterministic=True)
    again, _ = fresh.predict(obs, deterministic=True)
    np.testing.assert_array_equal(action, again)
    # Acting with the loaded weights equals acting with the state dict's own actor.
    with torch.no_grad():
        obs_t = {k: torch.as_tensor(v[None], dtype=torch.float32) for k, v in obs.items()}
        actor: Any = fresh.policy.actor
        direct = actor(obs_t).numpy()[0]
    np.testing.assert_allclose(action, direct, atol=1e-6)


def test_second_execution_reuses_the_run(tmp_path: Path) -> None:
    spec = make_spec("ddpg-her", "push", "env-2", 0, "smoke", [*TINY, "checkpoints=1"])
    folder, rows = execute(spec, tmp_path, log=lambda _: None)
    messages: list[str] = []
    again, same = execute(spec, tmp_path, log=messages.append)
    assert any("already complete" in m for m in messages)
    assert again == folder and same == rows


def test_pickle_in_place_of_weights_is_refused(tmp_path: Path) -> None:
    import pickle

    marker = tmp_path / "pwned"

    class Payload:
        def __reduce__(self):
            return (Path.touch, (marker,))

    (tmp_path / "model.safetensors").write_bytes(pickle.dumps(Payload()))
    (tmp_path / "model.json").write_text("{}")
    with pytest.raises(ModelFileError, match="not a valid safetensors"):
        load_state(tmp_path)
    assert not marker.exists(), "the pickle payload must never run"


def test_primitive_choice_errors() -> None:
    spec = make_spec("ddpg-her", "push", "env-1", 0, "smoke", TINY)
    with pytest.raises(ValueError, match="target variant"):
        needed_primitives(parse_method("dmf2"), "push", spec.config, ["p1", "env-1"])
    with pytest.raises(ValueError, match="fuses 3 primitives"):
        needed_primitives(parse_method("dmf3"), "push", spec.config, ["p1", "p2"])
    with pytest.raises(ValueError, match="needs 4 primitives"):
        make_spec("dmf4-mgr", "push", "env-1", 0, "smoke")


@pytest.mark.slow
def test_cli_run_prints_table(library: Path) -> None:
    args = ["run", "--method", "ddpg-her-mgr", "--task", "push", "--env", "env-3", "--out",
            str(library)]
    for item in TINY:
        args += ["--set", item]
    result = CliRunner().invoke(app, args)
    assert result.exit_code == 0, result.output
    assert "checkpoint" in result.output and "results in" in result.output


@pytest.mark.slow
def test_run_waits_for_a_folder_another_process_trains(library: Path) -> None:
    """``run`` is a one-job grid: a folder locked by someone else is waited for (and then
    trained or reused), never trained twice at once."""
    import threading
    import time

    from dmfbench.experiments.locks import folder_lock

    spec = make_spec("ddpg-her", "push", "env-3", 0, "smoke", TINY)
    held, release = threading.Event(), threading.Event()

    def holder() -> None:
        with folder_lock(library / spec.run_id):
            held.set()
            release.wait(30)

    thread = threading.Thread(target=holder)
    thread.start()
    held.wait(10)
    messages: list[str] = []
    threading.Timer(2.0, release.set).start()
    started = time.monotonic()
    folder, rows = execute(spec, library, log=messages.append)
    thread.join()
    assert time.monotonic() - started >= 2.0
    assert any("being trained by another process; waiting" in m for m in messages)
    assert len(rows) == 1 + len(spec.config.checkpoints) and (folder / "manifest.json").exists()


@pytest.mark.slow
def test_a_complete_run_needs_no_primitives(tmp_path: Path) -> None:
    """A finished DMF run whose primitives are not in the library (exported results) is reused
    as it is: neither ``run`` nor a grid trains primitives nothing needs."""
    import shutil

    from dmfbench.experiments.grid import GridSpec, plan

    spec = make_spec("dmf2-mgr", "push", "env-1", 0, "smoke", TINY)
    folder, rows = execute(spec, tmp_path, log=lambda _: None)
    shutil.rmtree(tmp_path / "primitives")
    messages: list[str] = []
    again, same = execute(spec, tmp_path, log=messages.append)
    assert (again, same) == (folder, rows) and any("already complete" in m for m in messages)
    assert not (tmp_path / "primitives").exists()
    grid = GridSpec(methods=["dmf2-mgr"], tasks=["push"], envs=["env-1"], seeds=[0, 1],
                    profile="smoke", overrides=TINY)
    kinds = [(j.kind, j.spec.seed) for j in plan(grid, tmp_path)]
    assert kinds == [("primitive", 1), ("primitive", 1), ("run", 0), ("run", 1)]


@pytest.mark.slow
def test_checkpoint_zero_changes_nothing_that_follows(tmp_path: Path, monkeypatch) -> None:
    """Checkpoint 0 evaluates the initial policy before any update; without that evaluation
    (skipped here) every later checkpoint is the same to the byte: it draws no number
    training draws."""
    import dmfbench.experiments.trainer as training

    spec = make_spec("ddpg-her-mgr", "push", "env-1", 0, "smoke", TINY)
    with_zero, rows = execute(spec, tmp_path / "a", log=lambda _: None)
    assert rows[0].label == 0 and rows[0].env_steps == 0
    from dmfbench.rl.training import evaluate as real  # what the trainer imports

    calls: list[int] = []

    def skip_the_first(model, env, episodes):
        calls.append(model.num_timesteps)
        return (0.0, 0.0, 0.0) if len(calls) == 1 else real(model, env, episodes)

    monkeypatch.setattr(training, "evaluate", skip_the_first)
    without, _ = execute(spec, tmp_path / "b", log=lambda _: None)
    assert calls[0] == 0
    later = lambda folder: (folder / "checkpoints.csv").read_text().splitlines()[2:]  # noqa: E731
    assert later(with_zero) == later(without)


def test_recorded_spec_reads_a_finished_run_back_as_its_spec():
    """A shipped record becomes the RunSpec it was made from: same identity, folder name and
    parsed method, so what reads records takes the method as planning does."""
    import json
    from pathlib import Path

    from dmfbench.experiments.spec import recorded_spec

    folder = next(Path(__file__).parents[1].glob("results/quick/push_env-1_dmf3-mgr_s0_quick_*"))
    record = json.loads((folder / "config.json").read_text())
    spec = recorded_spec(record)
    assert spec.run_id == record["run_id"] == folder.name
    assert spec.parsed_method.init == "dmf" and spec.parsed_method.n_primitives == 3
    assert spec.identity() == record["identity"]
    with pytest.raises(KeyError):
        recorded_spec({k: v for k, v in record.items() if k != "seed"})


def test_a_built_model_leaves_no_folders_in_the_temp_dir(tmp_path: Path, monkeypatch) -> None:
    """SB3's default logger makes an empty ``SB3-<date>`` folder in the temp dir at every
    ``learn``; a model from ``build_model`` logs nowhere until a run gives it its own."""
    import tempfile

    from dmfbench.rl.config import apply_overrides, get_profile

    monkeypatch.setattr(tempfile, "tempdir", str(tmp_path))
    config = apply_overrides(get_profile("smoke"), TINY)
    model = build_model(parse_method("ddpg-her"), config,
                        make_env("push", "env-1", config, mgr=False, noise_std=0.0), 0)
    model.learn(100)
    model.learn(100, reset_num_timesteps=False)
    assert not [p.name for p in tmp_path.iterdir() if p.name.startswith("SB3-")]
