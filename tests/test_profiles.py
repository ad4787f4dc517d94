"""Profiles are data: the shipped TOML files give the shipped runs' configs (and so their keys),
and a user's copy, edited, is a profile of its own."""

from __future__ import annotations

from collections.abc import Iterator
from pathlib import Path

import pytest
from typer.testing import CliRunner

from dmfbench.cli import app
from dmfbench.rl.config import PROFILE_NAMES, PROFILES, TrainConfig, load_profile_file

PROFILE_DIR = Path(__file__).resolve().parents[1] / "dmfbench" / "profiles"


@pytest.fixture(autouse=True)
def _own_profiles() -> Iterator[None]:
    """Profiles a test registers stay in that test."""
    before = dict(PROFILES)
    yield
    PROFILES.clear()
    PROFILES.update(before)


def test_the_shipped_profiles_keep_the_shipped_runs_keys() -> None:
    # The digests every shipped run folder and primitive key was made under.
    assert {n: PROFILES[n].digest() for n in PROFILE_NAMES} == {
        "smoke": "69ed7583", "quick": "51a32a37", "slide": "c3f68597", "paper": "1b169836"}
    assert PROFILES["paper"] == TrainConfig()  # the dataclass's defaults are the paper's


def test_a_copied_profile_is_a_profile_of_its_own(tmp_path: Path) -> None:
    text = (PROFILE_DIR / "quick.toml").read_text()
    mine = tmp_path / "slide400.toml"
    mine.write_text(text.replace('name = "quick"', 'name = "slide400"')
                    .replace("epoch_steps = 500", "epoch_steps = 2000"))
    result = CliRunner().invoke(app, ["grid", "--methods", "ddpg-her-mgr", "--tasks", "slide",
                                      "--envs", "env-1", "--profile", str(mine), "-o",
                                      str(tmp_path / "r"), "--dry-run"])
    assert result.exit_code == 0, result.output
    assert "400,000 env steps" in result.output and "_slide400_" in result.output
    assert PROFILES["slide400"].epoch_steps == 2000
    assert PROFILES["slide400"].net_arch == PROFILES["quick"].net_arch
    assert not (tmp_path / "r").exists()


@pytest.mark.parametrize(("text", "message"), [
    ('name = "quick"\n[budget]\nepoch_steps = 7\n', "is a profile already, with other values"),
    ('name = "x"\n[learner]\nepoch_steps = 7\n', "[learner] epoch_steps: unknown field"),
    ('name = "x"\n[nonsense]\na = 1\n', "[nonsense]: not a section"),
    ('name = "x"\n[budget]\nepoch_steps = "many"\n', "epoch_steps = 'many': expected int"),
    ('name = "x"\n[learner]\nobs_norm = 1\n', "obs_norm = 1: expected bool"),
    ('name = "../up"\n', "a profile's name is letters, digits"),
    ('name = "x"\n[budget]\nepoch_steps = -5\n', "epoch_steps"),
])
def test_a_bad_profile_file_is_a_one_line_error(tmp_path: Path, text: str, message: str) -> None:
    path = tmp_path / "bad.toml"
    path.write_text(text)
    with pytest.raises(ValueError, match=message.replace("[", r"\[").replace("]", r"\]")):
        load_profile_file(path)
    result = CliRunner().invoke(app, ["run", "-m", "ddpg-her", "-t", "push", "-e", "env-1",
                                      "--profile", str(path), "-o", str(tmp_path / "r")])
    assert result.exit_code == 2 and not (tmp_path / "r").exists()


def test_an_integer_where_a_float_belongs_names_the_same_run(tmp_path: Path) -> None:
    one, other = tmp_path / "a.toml", tmp_path / "b.toml"
    one.write_text('name = "lr-a"\n[learner]\nlearning_rate = 1\n')
    other.write_text('name = "lr-b"\n[learner]\nlearning_rate = 1.0\n')
    load_profile_file(one)
    load_profile_file(other)
    assert PROFILES["lr-a"].digest() == PROFILES["lr-b"].digest()


def test_the_slide_profile_is_quicks_recipe_at_a_longer_budget() -> None:
    """``slide`` changes only how long a run and a primitive train, when they are scored and
    the primitives' reward: every field of the learner, exploration, HER, MGR, TL, DMF and
    compute sections is quick's, so slide's table and push's are one recipe at two budgets."""
    import dataclasses

    from dmfbench.rl.config import fields_in

    quick, slide = PROFILES["quick"], PROFILES["slide"]
    changed = {f.name for f in dataclasses.fields(TrainConfig)
               if getattr(quick, f.name) != getattr(slide, f.name)}
    assert changed == {"checkpoints", "primitive_steps", "primitive_reward",
                       "primitive_min_success", "primitive_max_steps"}
    assert changed <= set(fields_in("budget", "primitives"))
    assert slide.checkpoints[-1] * slide.epoch_steps == 600_000
    assert slide.primitive_reward == "sparse"  # the slide pilot's p1 learned better without MGR
