"""The gymnasium environment of one variant: gymnasium-robotics' Fetch code on the variant's MJCF.

Differences from stock FetchPush-v4 / FetchSlide-v4, and why:

* the model is generated from the :class:`~dmfbench.envs.spec.VariantSpec` (object shape, surface,
  obstacles);
* object and goal sampling reject positions whose footprint would touch an obstacle, so an episode
  never starts inside one; without obstacles the random draws are those of the stock code;
* obstacles are fixed for a variant, so they are *not* in the observation (every variant of a task
  has the stock 25-dimensional observation) but they are in ``info``;
* ``info`` of ``reset`` and ``step`` carries what MGR needs: ``gripper_pos`` (3,), ``object_pos`` (3,)
  and ``obstacle_pos`` (k, 3), k the number of obstacles (0 for none), besides ``is_success``.
"""

from __future__ import annotations

import contextlib
import io
from typing import Any

import mujoco
import numpy as np
from gymnasium.utils.ezpickle import EzPickle

# gymnasium-robotics prints a notice about Adroit envs (which dmfbench does not use) on import.
with contextlib.redirect_stderr(io.StringIO()):
    from gymnasium_robotics.envs.fetch import MujocoFetchEnv
    from gymnasium_robotics.utils import rotations

from dmfbench.envs.layout import is_free, obstacle_centres
from dmfbench.envs.mjcf import materialise
from dmfbench.envs.spec import VariantSpec
from dmfbench.envs.tasks import get_task

# The stock Fetch code keeps a new object at least this far (xy) from the gripper's start.
MIN_OBJECT_GRIPPER_START = 0.1


def euler_of(xmat: np.ndarray) -> np.ndarray:
    """``rotations.mat2euler`` of one rotation matrix (9 numbers, row-major), as the stock
    observation takes it: the same operations on the same numbers, so the same bits
    (``tests/test_envs.py``), in a fifth of the time. The stock code is written for stacks of
    matrices: it evaluates both sides of each ``np.where`` (six ``arctan2`` for three angles)
    on 0-d arrays; here only the side it keeps, on floats (the same IEEE products and sums;
    ``arctan2`` stays numpy's, whose implementation can differ from the C library's)."""
    m00, m01, m02, m10, m11, m12, _, _, m22 = np.asarray(xmat, dtype=np.float64).ravel().tolist()
    cy = np.sqrt(m22 * m22 + m12 * m12)
    if cy > rotations._EPS4:
        return np.array([-np.arctan2(m12, m22), -np.arctan2(-m02, cy), -np.arctan2(m01, m00)])
    return np.array([0.0, -np.arctan2(-m02, cy), -np.arctan2(-m10, m11)])


def fetch_env(env: Any) -> VariantFetchEnv:
    """The :class:`VariantFetchEnv` under a (wrapped) gymnasium env; a clear error otherwise."""
    base = env.unwrapped
    if not isinstance(base, VariantFetchEnv):
        raise TypeError(f"expected a dmfbench variant env, got {type(base).__name__}")
    return base


class VariantFetchEnv(MujocoFetchEnv, EzPickle):
    """A Fetch push, slide or pick-and-place environment built from a variant spec (see module
    docstring)."""

    def __init__(self, variant: VariantSpec, reward_type: str = "sparse", **kwargs: Any) -> None:
        self.variant = variant
        self.task = get_task(variant.task)
        task = self.task
        self._obstacle_pos = obstacle_centres(variant, task)
        object_z = task.table_top + variant.object.half_height + 0.001
        initial_qpos = {
            "robot0:slide0": task.robot_slide0,
            "robot0:slide1": 0.48,
            "robot0:slide2": 0.0,
            "object0:joint": [*task.object_park_xy, object_z, 1.0, 0.0, 0.0, 0.0],
        }
        MujocoFetchEnv.__init__(
            self,
            model_path=str(materialise(variant)),
            has_object=True,
            block_gripper=task.block_gripper,
            n_substeps=20,
            gripper_extra_height=task.gripper_extra_height,
            target_in_the_air=task.target_in_the_air,
            target_offset=np.asarray(task.target_offset),
            obj_range=task.obj_range,
            target_range=task.target_range,
            distance_threshold=task.distance_threshold,
            initial_qpos=initial_qpos,
            reward_type=reward_type,
            **kwargs,
        )
        EzPickle.__init__(self, variant=variant, reward_type=reward_type, **kwargs)

    def _initialize_simulation(self) -> None:
        super()._initialize_simulation()
        self._cache_indices()

    def _cache_indices(self) -> None:
        """Look names up once. The stock Fetch code resolves every site and joint by name at every
        step (``mj_name2id`` in Python loops), which costs about as much as the physics."""
        m = self.model
        self._grip_site = mujoco.mj_name2id(m, mujoco.mjtObj.mjOBJ_SITE, "robot0:grip")
        self._object_site = mujoco.mj_name2id(m, mujoco.mjtObj.mjOBJ_SITE, "object0")
        robot = [n for n in self._model_names.joint_names if n.startswith("robot")]
        fingers = [mujoco.mj_name2id(m, mujoco.mjtObj.mjOBJ_JOINT, n) for n in robot[-2:]]
        self._finger_qpos = np.array([m.jnt_qposadr[j] for j in fingers])
        self._finger_qvel = np.array([m.jnt_dofadr[j] for j in fingers])
        self._block_qpos = np.array([m.jnt_qposadr[mujoco.mj_name2id(
            m, mujoco.mjtObj.mjOBJ_JOINT, f"robot0:{side}_gripper_finger_joint")]
            for side in ("l", "r")])
        # The mocap bodies' welds, as the stock ``reset_mocap2body_xpos`` finds them at every step:
        # (mocap index, the body welded to it).
        self._mocap_welds = []
        for eq_type, obj1, obj2 in zip(m.eq_type, m.eq_obj1id, m.eq_obj2id):
            if eq_type == mujoco.mjtEq.mjEQ_WELD:
                mocap = int(m.body_mocapid[obj1])
                self._mocap_welds.append((mocap, int(obj2)) if mocap != -1
                                         else (int(m.body_mocapid[obj2]), int(obj1)))
        self._jacp = np.zeros((3, m.nv))
        self._jacr = np.zeros((3, m.nv))

    def _site_velocities(self, site: int) -> tuple[np.ndarray, np.ndarray]:
        mujoco.mj_jacSite(self.model, self.data, self._jacp, self._jacr, site)
        return self._jacp @ self.data.qvel, self._jacr @ self.data.qvel

    def generate_mujoco_observations(self) -> tuple[np.ndarray, ...]:
        """The stock observation, computed from cached indices (identical values; a test checks)."""
        data = self.data
        dt = self.n_substeps * self.model.opt.timestep
        grip_pos = data.site_xpos[self._grip_site].copy()
        grip_velp = self._site_velocities(self._grip_site)[0] * dt
        object_pos = data.site_xpos[self._object_site].copy()
        object_rot = euler_of(data.site_xmat[self._object_site])
        object_velp, object_velr = self._site_velocities(self._object_site)
        object_velp = object_velp * dt - grip_velp
        object_velr = object_velr * dt
        gripper_state = data.qpos[self._finger_qpos].copy()
        gripper_vel = data.qvel[self._finger_qvel] * dt
        return (grip_pos, object_pos, object_pos - grip_pos, gripper_state, object_rot,
                object_velp, object_velr, grip_velp, gripper_vel)

    def _set_action(self, action: np.ndarray) -> None:
        """The stock action (the base Fetch code's 9 numbers), applied as the stock
        ``ctrl_set_action`` and ``mocap_set_action`` do, with the welds looked up once: the same
        values written to ``ctrl``, ``mocap_pos`` and ``mocap_quat``."""
        action = super(MujocoFetchEnv, self)._set_action(action)
        model, data = self.model, self.data
        if model.nu:  # the Fetch models have none, but a variant's XML could
            self._utils.ctrl_set_action(model, data, action)
        if model.nmocap:
            delta = action[:model.nmocap * 7].reshape(model.nmocap, 7)
            for mocap, body in self._mocap_welds:
                data.mocap_pos[mocap] = data.xpos[body]
                data.mocap_quat[mocap] = data.xquat[body]
            data.mocap_pos[:] = data.mocap_pos + delta[:, :3]
            data.mocap_quat[:] = data.mocap_quat + delta[:, 3:]

    def _step_callback(self) -> None:
        # As the stock code: keep blocked fingers closed (by cached address), then bring the
        # positions the observation reads up to date. The stock code runs all of mj_forward;
        # the observation needs only kinematics (site positions, frames) and com positions
        # (the site Jacobians), and the next mj_step runs its own full forward pass from qpos
        # and qvel (mj_forward leaves qacc_warmstart alone), so states, observations and
        # rewards are the same bits (tests/test_envs.py) for a third of the cost.
        if self.block_gripper:
            self.data.qpos[self._block_qpos] = 0.0
            mujoco.mj_kinematics(self.model, self.data)
            mujoco.mj_comPos(self.model, self.data)

    @property
    def obstacle_positions(self) -> np.ndarray:
        """World xyz of the obstacles' centres, shape (k, 3)."""
        return self._obstacle_pos.copy()

    def _free(self, xy: np.ndarray) -> bool:
        return bool(is_free(xy, self.variant, self.task, self.variant.object.footprint_radius))

    def _reset_sim(self) -> bool:
        self._mujoco.mj_resetData(self.model, self.data)
        self.data.time = self.initial_time
        self.data.qpos[:] = np.copy(self.initial_qpos)
        self.data.qvel[:] = np.copy(self.initial_qvel)
        if self.model.na != 0:
            self.data.act[:] = None
        start = self.initial_gripper_xpos[:2]
        object_xpos = start
        while (np.linalg.norm(object_xpos - start) < MIN_OBJECT_GRIPPER_START
               or not self._free(object_xpos)):
            object_xpos = start + self.np_random.uniform(-self.obj_range, self.obj_range, size=2)
        object_qpos = self._utils.get_joint_qpos(self.model, self.data, "object0:joint")
        object_qpos[:2] = object_xpos
        self._utils.set_joint_qpos(self.model, self.data, "object0:joint", object_qpos)
        self._mujoco.mj_forward(self.model, self.data)
        return True

    def _sample_goal(self) -> np.ndarray:
        while True:
            goal = super()._sample_goal()
            if self._free(goal[:2]):
                return goal

    def _mgr_info(self, obs: dict[str, np.ndarray]) -> dict[str, np.ndarray]:
        # The observation starts with the gripper's and the object's positions.
        return {"gripper_pos": obs["observation"][:3].copy(),
                "object_pos": obs["observation"][3:6].copy(),
                "obstacle_pos": self._obstacle_pos.copy()}

    def reset(self, *, seed: int | None = None, options: dict[str, Any] | None = None
              ) -> tuple[dict[str, np.ndarray], dict[str, Any]]:
        """Reset as the stock env; ``info`` also holds gripper, object and obstacle positions."""
        obs, info = super().reset(seed=seed, options=options)
        info.update(self._mgr_info(obs))
        return obs, info

    def step(self, action: np.ndarray) -> tuple[dict[str, np.ndarray], float, bool, bool,
                                                dict[str, Any]]:
        """Step as the stock env; ``info`` also holds gripper, object and obstacle positions."""
        obs, reward, terminated, truncated, info = super().step(action)
        info.update(self._mgr_info(obs))
        return obs, reward, terminated, truncated, info
