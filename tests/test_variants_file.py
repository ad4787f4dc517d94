"""User variant files: a valid file registers real environments; bad ones give one-line errors."""

from __future__ import annotations

from pathlib import Path

import gymnasium as gym
import pytest
from typer.testing import CliRunner

from dmfbench.cli import app
from dmfbench.envs import VariantError, load_variants_file

GOOD = """
[[variant]]
name = "mug"
task = "push"
role = "target"
description = "a squat mug on cork"
object = { shape = "cylinder", size = [0.03, 0.04], mass = 0.4, friction = 0.9 }
surface = { name = "cork", friction = 1.2 }
obstacles = [ { xy = [0.1, -0.12], shape = "box", size = [0.02, 0.02, 0.04] } ]
"""


def _write(tmp_path: Path, text: str, name: str = "variants.toml") -> Path:
    path = tmp_path / name
    path.write_text(text)
    return path


def test_good_file_registers_a_working_env(tmp_path: Path) -> None:
    specs = load_variants_file(_write(tmp_path, GOOD))
    assert [s.name for s in specs] == ["mug"]
    env = gym.make("dmfbench/Push-mug-v0")
    obs, info = env.reset(seed=0)
    assert info["obstacle_pos"].shape == (1, 3)
    assert obs["observation"].shape == (25,)
    env.step(env.action_space.sample())


def test_yaml_file(tmp_path: Path) -> None:
    text = ("variant:\n  - name: yam\n    task: slide\n    object: {shape: lemon, size: "
            "[0.03, 0.02, 0.02]}\n")
    assert load_variants_file(_write(tmp_path, text, "v.yaml"))[0].task == "slide"


@pytest.mark.parametrize(("change", "field", "hint"), [
    ("mass = 0.4", "object.mass", "must be in [0.01, 50] kg"),
    ("friction = 0.9 }", "object.friction", "must be in [0, 5]"),
    ('shape = "cylinder"', "object.shape", "valid: box, cylinder, bread, lemon, cereal_box"),
    ('friction = 1.2', "surface.friction", "expected a finite number"),
    ('xy = [0.1, -0.12], shape = "box", size = [0.02, 0.02, 0.04]', "obstacles", "cover"),
    ('task = "push"', "task", "valid: push, slide"),
])
def test_bad_fields_name_file_field_and_valid_values(tmp_path: Path, change: str, field: str,
                                                     hint: str) -> None:
    bad = {
        "object.mass": 'mass = -1.0',
        "object.friction": 'friction = -0.5 }',
        "object.shape": 'shape = "teapot"',
        "surface.friction": 'friction = "high"',
        "obstacles": 'xy = [0.05, 0.05], shape = "box", size = [0.2, 0.2, 0.04]',
        "task": 'task = "stack"',
    }[field]
    path = _write(tmp_path, GOOD.replace(change, bad, 1))
    with pytest.raises(VariantError) as err:
        load_variants_file(path)
    message = str(err.value)
    assert str(path) in message and hint in message
    assert "\n" not in message
    if field != "obstacles":
        assert field.split(".")[-1] in message


def test_cli_reports_bad_file_with_nonzero_exit(tmp_path: Path) -> None:
    path = _write(tmp_path, GOOD.replace('shape = "cylinder"', 'shape = "teapot"'))
    result = CliRunner().invoke(app, ["envs", "list", "--variants", str(path)])
    assert result.exit_code == 2
    assert "teapot" in result.output and str(path) in result.output.replace("\n", "")


def test_clash_with_builtin_is_an_error(tmp_path: Path) -> None:
    with pytest.raises(VariantError, match="clashes with a built-in"):
        load_variants_file(_write(tmp_path, GOOD.replace('name = "mug"', 'name = "env-1"')))


def test_unknown_field_is_an_error(tmp_path: Path) -> None:
    with pytest.raises(VariantError, match="unknown field 'colour'"):
        load_variants_file(_write(tmp_path, GOOD.replace('mass = 0.4', 'colour = 1, mass = 0.4')))
