"""Primitives trained until competent: the stopping rule, the recipe, and the library's reuse of
a primitive that was already competent."""

from __future__ import annotations

import csv
import dataclasses
import json
import shutil
from pathlib import Path

import pytest

from tests.conftest import TINY


def _row(label: int, success: float):
    from dmfbench.experiments.rundir import CheckpointResult

    return CheckpointResult(label, label * 10, success, -1.0, -1.0, 2, 1.0, 100.0)


def test_stopping_rule_reads_the_last_checkpoint() -> None:
    from dmfbench.experiments.trainer import reached_stop
    from dmfbench.rl.config import TrainConfig

    rule = TrainConfig(stop_success=0.9, stop_from=2)
    assert not reached_stop(rule, [])
    assert not reached_stop(rule, [_row(1, 1.0)])  # before stop_from
    assert not reached_stop(rule, [_row(1, 1.0), _row(2, 0.5)])
    assert reached_stop(rule, [_row(1, 0.0), _row(2, 0.9)])
    assert not reached_stop(TrainConfig(), [_row(1, 1.0), _row(2, 1.0)])  # no rule


def test_competence_recipe_extends_the_primitives_budget() -> None:
    from dmfbench.experiments.primitives import primitive_config
    from dmfbench.rl.config import get_profile

    quick = get_profile("quick")
    recipe = primitive_config(quick, "quick")
    assert recipe.epoch_steps == 37_500 and recipe.checkpoints == tuple(range(1, 9))
    assert (recipe.stop_success, recipe.stop_from) == (0.9, 4)
    plain = primitive_config(dataclasses.replace(quick, primitive_min_success=0.0), "quick")
    assert plain.checkpoints == (1, 2, 3, 4) and plain.stop_success == 0.0


def test_run_only_options_leave_the_primitives_alone() -> None:
    """A DMF arm's critic warm-up (or learner, or acting) is the run's: its primitives are the
    library's."""
    from dmfbench.experiments.primitives import primitive_key
    from dmfbench.rl.config import apply_overrides, get_profile

    quick = get_profile("quick")
    base = primitive_key("push", "p1", "quick", 0, quick)
    for option in ("critic_warmup=2500", "learner=eager", "acting=numpy", "dmf_head=exact"):
        assert primitive_key("push", "p1", "quick", 0, apply_overrides(quick, [option])) == base
    warmed = apply_overrides(quick, ["primitive_set=critic_warmup=100"])
    assert primitive_key("push", "p1", "quick", 0, warmed) != base


def test_fields_added_later_leave_identities_alone() -> None:
    from dmfbench.experiments.spec import make_spec

    def run_id(*options: str) -> str:
        return make_spec("ddpg-her-mgr", "push", "env-1", 0, "quick", list(options)).run_id

    assert run_id() == run_id("stop_success=0", "stop_from=0")  # at default: not named
    assert run_id() != run_id("stop_success=0.5")
    # A scratch run never reads the primitives' section: the competence rule does not re-key it.
    assert run_id() == run_id("primitive_min_success=0")
    with pytest.raises(ValueError, match=r"stop_success=1.5: must be in \[0, 1\]"):
        run_id("stop_success=1.5")


def test_training_stops_at_the_first_competent_checkpoint(tmp_path: Path,
                                                          monkeypatch: pytest.MonkeyPatch) -> None:
    """The evaluation is scripted (the rule is under test, not the learner): success 1.0 at
    checkpoint 1 does not count (before stop_from), 0.95 at checkpoint 3 ends training."""
    from dmfbench.experiments import trainer as training
    from dmfbench.experiments.rundir import RunFolder
    from dmfbench.experiments.spec import make_spec

    script = iter([0.0, 1.0, 0.2, 0.95, 0.0, 0.0, 0.0])  # checkpoint 0 first
    monkeypatch.setattr(training, "evaluate", lambda *_: (next(script), -1.0, -1.0))
    spec = make_spec("ddpg-her", "push", "env-1", 0, "smoke",
                     [*TINY, "checkpoints=1,2,3,4,5,6", "stop_success=0.9", "stop_from=2"])
    out = tmp_path / spec.run_id
    rows = training.train_run(spec, out, log=lambda _: None)
    assert [r.label for r in rows] == [0, 1, 2, 3]
    folder = RunFolder(out)
    assert folder.is_complete(need_model=True)
    record = folder.read_record()
    assert record["stopped_at"] == 3 and set(record["checkpoint_env_steps"]) == {"0", "1", "2",
                                                                                "3"}
    assert not list(out.glob("state-*")) and not (out / "state.json").exists()


def _competent_copy(library: Path, root: Path, success: float) -> Path:
    """A copy of the library's p1 whose last evaluation says ``success`` (a fixture: the
    library's reuse rule is under test, not how well a smoke primitive learns)."""
    from dmfbench.experiments.grid import plan_primitives
    from dmfbench.experiments.rundir import RunFolder
    from dmfbench.experiments.spec import make_spec

    # The library's own p1 (the folder its fixture planned): other tests may add primitives
    # of other configs beside it, in whatever order the workers run them.
    config = make_spec("ddpg-her", "push", "env-1", 0, "smoke", TINY).config
    source = plan_primitives(library, "push", ["p1"], "smoke", [0], config)[0].folder
    target = root / "primitives" / "push" / "p1" / source.name
    shutil.copytree(source, target)
    path = target / "checkpoints.csv"
    with path.open() as handle:
        rows = list(csv.DictReader(handle))
    rows[-1]["success_rate"] = str(success)
    with path.open("w", newline="") as handle:
        writer = csv.DictWriter(handle, fieldnames=list(rows[0]))
        writer.writeheader()
        writer.writerows(rows)
    RunFolder(target).write_manifest()
    return target


@pytest.mark.slow
@pytest.mark.parametrize(("success", "reused"), [(0.96, True), (0.5, False)])
def test_library_reuses_a_primitive_that_was_already_competent(
        library: Path, tmp_path: Path, success: float, reused: bool) -> None:
    from dmfbench.experiments.grid import plan_run
    from dmfbench.experiments.spec import make_spec

    plain = _competent_copy(library, tmp_path, success)
    spec = make_spec("tl", "push", "env-1", 0, "smoke",
                     [*TINY, "primitive_min_success=0.9", "primitive_max_steps=800"])
    jobs = plan_run(spec, tmp_path)
    primitive = jobs[0]
    assert primitive.kind == "primitive"
    if reused:  # the rule would have stopped at the same checkpoint: nothing to train
        assert primitive.folder == plain and primitive.is_complete()
        assert primitive.spec.config.stop_success == 0.0
    else:  # below the rule: a primitive of its own, trained on to 800 env steps
        assert primitive.folder != plain and not primitive.is_complete()
        assert primitive.spec.config.checkpoints == tuple(range(1, 9))
        assert json.loads(primitive.spec.identity_json)["config"]["stop_success"] == 0.9
    assert jobs[-1].primitive_dirs == [primitive.folder]


def test_primitives_list_says_whether_the_rule_was_met(tmp_path: Path,
                                                       monkeypatch: pytest.MonkeyPatch) -> None:
    """`primitives list`: a primitive trained under the competence rule says whether it got
    there or its step cap ended it short (slide's primitives at `quick` do not reach 0.9)."""
    from typer.testing import CliRunner

    from dmfbench.cli import app
    from dmfbench.experiments import trainer as training
    from dmfbench.experiments.spec import make_spec

    # Each script starts with checkpoint 0, the initial policy.
    for variant, script in (("p1", [0.0, 0.2, 0.95]), ("p2", [0.0, 0.2, 0.3, 0.4])):
        scores = iter(script)
        monkeypatch.setattr(training, "evaluate", lambda *_, s=scores: (next(s), -1.0, -1.0))
        spec = make_spec("ddpg-her", "push", variant, 0, "smoke",
                         [*TINY, "checkpoints=1,2,3", "stop_success=0.9", "stop_from=1"])
        training.train_run(spec, tmp_path / "primitives" / "push" / variant / "key",
                           log=lambda _: None)
    result = CliRunner().invoke(app, ["primitives", "list", "--results", str(tmp_path)],
                                env={"COLUMNS": "80"})
    assert result.exit_code == 0, result.output
    lines = {line.split()[0]: line for line in result.output.splitlines()
             if line.strip().startswith("push/")}
    assert "0.90, met" in lines["push/p1"] and "0.95" in lines["push/p1"]
    assert "0.90, not met" in lines["push/p2"] and "0.40" in lines["push/p2"]
    assert max(len(line) for line in result.output.splitlines()) <= 80
