"""Physical checks of a variant on real MuJoCo: the friction its contacts really use, and whether a
scripted pusher tips its object over.

MuJoCo combines the frictions of two touching geoms by taking the larger of the two, unless their
``priority`` differs (then the higher-priority geom's friction is used as it is) or an explicit
``<contact><pair>`` names them (then the pair's friction is used). The generated model declares a
pair for each object geom with the table carrying the surface's friction, so the object-on-table
contact uses exactly that value while every other contact (the robot's with the table, which
decides where the gripper starts) is MuJoCo's default; the object's own friction applies to its
contacts with the gripper and obstacles. ``contact_friction`` applies these rules to a compiled
model; a test checks it against ``mjData.contact``.

The scripted pusher is a plain controller (go behind the object, lower the hand to the object's
centre height, push along the object-goal line). It is not a good policy, only an honest probe: if
the object lies on its side after the push, the goal (at the upright centre's height) asks a
different task of that variant than of the others.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any

import gymnasium as gym
import mujoco
import numpy as np

from dmfbench.envs.fetch import fetch_env
from dmfbench.envs.spec import VariantSpec

# An object whose centre rests more than this far from its upright resting height lies in another
# pose (on its side, on an edge, propped up).
POSE_TOLERANCE = 0.003
# After the episode, steps with the hand lifted away so the object comes to rest before it is
# measured (a damped joint, as p3's, lets a knocked object fall slowly).
SETTLE_STEPS = 25


def _geom(model: mujoco.MjModel, name: str) -> int:
    return mujoco.mj_name2id(model, mujoco.mjtObj.mjOBJ_GEOM, name)


def object_geoms(model: mujoco.MjModel) -> list[int]:
    """Geom ids of the object body."""
    body = mujoco.mj_name2id(model, mujoco.mjtObj.mjOBJ_BODY, "object0")
    return [g for g in range(model.ngeom) if model.geom_bodyid[g] == body]


def contact_friction(model: mujoco.MjModel, geom_a: int, geom_b: int) -> float:
    """The sliding friction MuJoCo uses for a contact between two geoms (its mixing rule)."""
    for i in range(model.npair):
        if {int(model.pair_geom1[i]), int(model.pair_geom2[i])} == {geom_a, geom_b}:
            return float(model.pair_friction[i][0])
    pa, pb = int(model.geom_priority[geom_a]), int(model.geom_priority[geom_b])
    if pa != pb:
        return float(model.geom_friction[geom_a if pa > pb else geom_b][0])
    return float(max(model.geom_friction[geom_a][0], model.geom_friction[geom_b][0]))


def table_contact_friction(model: mujoco.MjModel) -> float:
    """The friction of the object's contact with the table (the same for every object geom)."""
    table = _geom(model, "table0")
    values = {contact_friction(model, g, table) for g in object_geoms(model)}
    if len(values) != 1:
        raise AssertionError(f"object geoms meet the table with frictions {sorted(values)}")
    return values.pop()


def measured_table_friction(env: gym.Env) -> float | None:
    """The friction of an active object-table contact in ``env``'s current state, if any."""
    base = fetch_env(env)
    model, data = base.model, base.data
    table, obj = _geom(model, "table0"), set(object_geoms(model))
    for i in range(data.ncon):
        contact = data.contact[i]
        pair = {int(contact.geom1), int(contact.geom2)}
        if table in pair and pair & obj:
            return float(contact.friction[0])
    return None


def pusher_action(env: gym.Env, obs: dict[str, np.ndarray]) -> np.ndarray:
    """One action of the scripted pusher (fingers closed)."""
    base = fetch_env(env)
    variant: VariantSpec = base.variant
    grip, obj, goal = obs["observation"][:3], obs["observation"][3:6], obs["desired_goal"]
    table = base.task.table_top
    to_goal = goal[:2] - obj[:2]
    distance = float(np.linalg.norm(to_goal))
    u = to_goal / max(distance, 1e-6)
    radius = variant.object.footprint_radius
    behind = obj[:2] - u * (radius + 0.035)
    push_z = table + max(variant.object.half_height, 0.015)
    safe_z = table + 2 * variant.object.half_height + 0.05
    rel = grip[:2] - obj[:2]
    along = float(rel @ u)
    across = rel - along * u
    action = np.zeros(4)
    action[3] = -1.0
    if along < -0.8 * radius and np.linalg.norm(across) < 0.015:  # behind the object: push
        action[2] = (push_z - grip[2]) / 0.05
        action[:2] = (u * min(distance + 0.01, 0.02) - across) / 0.05
    elif grip[2] < safe_z - 0.01 and np.linalg.norm(behind - grip[:2]) > 0.03:  # lift first
        action[2] = (safe_z - grip[2]) / 0.05
    else:  # travel above, then lower behind the object
        action[:2] = (behind - grip[:2]) / 0.05
        if np.linalg.norm(behind - grip[:2]) < 0.01:
            action[2] = (push_z - grip[2]) / 0.05
    return np.clip(action, -1.0, 1.0)


@dataclass(frozen=True)
class PushOutcome:
    """How the object ended one scripted-push episode."""

    pose_offset: float  # |centre height - upright resting height| after settling, metres
    off_table: bool
    success: bool

    @property
    def tipped(self) -> bool:
        """Lying in another pose on the table."""
        return not self.off_table and self.pose_offset > POSE_TOLERANCE


@dataclass(frozen=True)
class ToppleReport:
    """Scripted-push outcomes of one variant over several episodes."""

    variant: str
    task: str
    outcomes: tuple[PushOutcome, ...]

    @property
    def episodes(self) -> int:
        return len(self.outcomes)

    @property
    def tipped(self) -> int:
        return sum(o.tipped for o in self.outcomes)

    @property
    def off_table(self) -> int:
        return sum(o.off_table for o in self.outcomes)

    @property
    def successes(self) -> int:
        return sum(o.success for o in self.outcomes)

    @property
    def tip_rate(self) -> float:
        on_table = self.episodes - self.off_table
        return self.tipped / on_table if on_table else float("nan")


def scripted_push(variant: VariantSpec, episodes: int = 20, seed: int = 0) -> ToppleReport:
    """Run the scripted pusher for ``episodes`` episodes (seeds ``seed``, ``seed + 1``, ...)."""
    env = gym.make(variant.gym_id)
    base = fetch_env(env)
    body = mujoco.mj_name2id(base.model, mujoco.mjtObj.mjOBJ_BODY, "object0")
    rest = base.task.table_top + variant.object.half_height
    lift = np.array([0.0, 0.0, 1.0, -1.0])
    table_xy = np.asarray(base.task.table_pos[:2])
    table_half = np.asarray(base.task.table_size[:2])
    outcomes = []
    try:
        for episode in range(episodes):
            obs, _ = env.reset(seed=seed + episode)
            info: dict[str, Any] = {}
            for _ in range(base.task.max_episode_steps):
                obs, _, _, _, info = env.step(pusher_action(env, obs))
            success = bool(info.get("is_success", False))
            for _ in range(SETTLE_STEPS):
                base.step(lift)
            x, y, z = (float(c) for c in base.data.xpos[body])
            off = bool(np.any(np.abs(np.array([x, y]) - table_xy) > table_half))
            outcomes.append(PushOutcome(abs(z - rest), off, success))
    finally:
        env.close()
    return ToppleReport(variant.name, variant.task, tuple(outcomes))
