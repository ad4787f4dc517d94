"""FetchPickAndPlace as a third task, added through the task registry and the suite alone: its
variants, MGR and DMF train on it, and it appears in `envs list`, grids and Table I's layout."""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pytest
from typer.testing import CliRunner

from dmfbench.cli import app
from dmfbench.experiments.runs import execute
from dmfbench.experiments.spec import make_spec

from .conftest import TINY
from .test_report import make_run

runner = CliRunner()


def test_pick_is_in_the_suite_and_opens_its_gripper() -> None:
    import gymnasium as gym

    from dmfbench.envs import get_variant

    rows = json.loads(runner.invoke(app, ["envs", "list", "--task", "pick", "--json"]).output)
    assert {r["name"] for r in rows} == {"p1", "p2", "p3", "env-1", "env-2", "env-3"}
    env = gym.make(get_variant("pick", "env-2").gym_id)
    obs, info = env.reset(seed=1)
    heights = [env.reset(seed=s)[0]["desired_goal"][2] for s in range(20)]
    assert max(heights) - min(heights) > 0.05, "half of pick's goals are in the air"
    fingers = obs["observation"][9:11].copy()
    for _ in range(10):
        obs, *_ = env.step(np.array([0.0, 0.0, 0.0, 1.0]))  # open
    assert (obs["observation"][9:11] > fingers + 0.01).all(), "the fingers move"
    assert info["obstacle_pos"].shape == (1, 3)


@pytest.mark.slow
def test_dmf_with_mgr_trains_on_pick(tmp_path: Path) -> None:
    folder, rows = execute(make_spec("dmf2-mgr", "pick", "env-3", 0, "smoke", TINY), tmp_path,
                           log=lambda _: None)
    record = json.loads((folder / "config.json").read_text())
    assert record["task"] == "pick" and record["status"] == "done"
    assert [p.split("/")[:3] for p in record["primitives"]] == [
        ["primitives", "pick", "p1"], ["primitives", "pick", "p2"]]
    assert len(rows) == 5 and np.isfinite([r.mgr_return for r in rows]).all()


@pytest.mark.slow
def test_pick_joins_grids_and_table_one_without_further_edits(tmp_path: Path) -> None:
    plan = runner.invoke(app, ["grid", "--dry-run", "--tasks", "pick", "--methods",
                               "ddpg-her,dmf3-mgr", "-o", str(tmp_path)])
    assert plan.exit_code == 0, plan.output
    assert "pick/env-3 dmf3-mgr" in plan.output and "primitive pick/p3" in plan.output
    for env in ("env-1", "env-2", "env-3"):
        for seed in range(2):
            make_run(tmp_path / "results", "pick", env, "ddpg-her", seed, [0.1, 0.2, 0.3, 0.4])
            make_run(tmp_path / "results", "pick", env, "dmf3-mgr", seed, [0.3, 0.5, 0.6, 0.7])
    result = runner.invoke(app, ["report", "--results", str(tmp_path / "results")])
    assert result.exit_code == 0, result.output
    table = (tmp_path / "results" / "report" / "quick" / "table.md").read_text()
    for env in ("env-1", "env-2", "env-3"):
        assert f"| Pick and place | {env} |" in table
