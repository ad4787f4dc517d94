"""Variants are physically what their specs say: the object-table contact uses the surface's
friction, and a scripted pusher does not tip any object over (real MuJoCo, fixed seeds)."""

from __future__ import annotations

import dataclasses
import json
from typing import Any

import gymnasium as gym
import numpy as np
import pytest
from typer.testing import CliRunner

from dmfbench.cli import app
from dmfbench.envs import get_variant, list_variants
from dmfbench.envs.probe import (
    measured_table_friction,
    pusher_action,
    scripted_push,
    table_contact_friction,
)
from dmfbench.envs.registry import register_variant

VARIANTS = [(v.task, v.name) for v in list_variants() if not v.name.startswith("test-")]
# 20 episodes a variant: "at most 5%" is at most one tipped object.
EPISODES = 20
MAX_TIP_RATE = 0.05
# Push's kind-(b) shift targets, chosen so that no primitive solves them: the scripted pusher,
# tuned on wood, slides the tiny cube past its goal (or off the table) on ice and pushes the
# lemon past its goal (3 and 9 of 40 reach it); whether RL learns them is the shift pilot's
# (docs/USAGE.md, "Shift targets"). On ice the stock 2 kg block slides on after the push, off
# the table in 14 of 40 episodes (10 reach the goal): the pusher's wood-tuned speed, as p1's;
# the cube on the less slippery ice of `shift-cube` reaches its goal in 5 of 40, the 1 kg lemon of
# `shift-heavy` in 9 (8 off the table).
PUSHER_FAILS = {"shift-tiny", "shift-lemon", "shift-stock", "shift-cube", "shift-heavy"}


@pytest.mark.parametrize(("task", "name"), VARIANTS)
def test_object_table_contact_uses_the_surface_friction(task: str, name: str) -> None:
    spec = get_variant(task, name)
    env = gym.make(spec.gym_id)
    env.reset(seed=0)
    measured = None
    for _ in range(5):  # the object rests on the table from the first step
        env.step(np.zeros(4))
        measured = measured_table_friction(env)
        if measured is not None:
            break
    assert measured is not None, "no object-table contact found"
    assert measured == pytest.approx(spec.surface.friction)
    raw: Any = env.unwrapped  # MuJoCo's model is no Env's
    assert table_contact_friction(raw.model) == pytest.approx(spec.surface.friction)
    assert spec.table_contact_friction == spec.surface.friction
    env.close()
    shown = json.loads(CliRunner().invoke(app, ["envs", "show", name, "--task", task,
                                                "--json"]).stdout)
    assert shown["table_contact_friction"] == pytest.approx(measured)


def test_a_surface_slipperier_than_the_object_takes_effect() -> None:
    # Without the explicit object-table pair MuJoCo would use max(0.9, 0.6) = 0.9 on push env-2.
    spec = get_variant("push", "env-2")
    assert spec.object.friction > spec.surface.friction
    env = gym.make(spec.gym_id)
    env.reset(seed=0)
    env.step(np.zeros(4))
    assert measured_table_friction(env) == pytest.approx(spec.surface.friction)
    env.close()


@pytest.mark.parametrize(("task", "name"), VARIANTS)
def test_scripted_pusher_does_not_tip_the_object(task: str, name: str) -> None:
    report = scripted_push(get_variant(task, name), episodes=EPISODES, seed=0)
    on_table = report.episodes - report.off_table
    assert on_table >= EPISODES // 2, f"the pusher pushed the object off the table {report}"
    assert report.tip_rate <= MAX_TIP_RATE, (
        f"{task}/{name}: tipped in {report.tipped} of {on_table} episodes "
        f"(pose offsets {[round(o.pose_offset, 4) for o in report.outcomes]})")
    if task == "push" and name not in PUSHER_FAILS:
        # the probe is a real pusher: it gets objects to their goals
        assert report.successes >= EPISODES // 5


def test_the_probe_detects_an_object_that_tips() -> None:
    # The cereal box env-3 had before: stood upright, 2.5 cm deep and 10 cm tall.
    lying = get_variant("push", "env-3")
    upright = dataclasses.replace(
        lying, name="test-upright-cereal",
        object=dataclasses.replace(lying.object, size=(0.0125, 0.035, 0.05)))
    register_variant(upright, replace=True)
    report = scripted_push(upright, episodes=10, seed=0)
    assert report.tip_rate >= 0.5


def test_pusher_moves_toward_the_goal_once_behind_the_object() -> None:
    env = gym.make(get_variant("push", "p1").gym_id)
    obs, _ = env.reset(seed=3)
    obj, goal = obs["observation"][3:6], obs["desired_goal"]
    # Put the observed gripper right behind the object at its centre height.
    u = (goal[:2] - obj[:2]) / np.linalg.norm(goal[:2] - obj[:2])
    fake = {k: v.copy() for k, v in obs.items()}
    fake["observation"][:2] = obj[:2] - 0.05 * u
    fake["observation"][2] = obj[2]
    action = pusher_action(env, fake)
    assert float(action[:2] @ u) > 0.3
    env.close()
