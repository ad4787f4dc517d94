"""The vectorised env a run trains in: SB3's ``DummyVecEnv`` without its per-step deepcopies.

SB3 wraps a gymnasium env as ``DummyVecEnv([lambda: Monitor(env)])`` and, at every step,
returns ``deepcopy`` of its observation buffers and of the step's info dicts. ``deepcopy`` walks
every array's attributes and every dict entry (~0.07 ms an env step on Fetch, a few percent of a
training step), while what it protects against needs far less: the observation buffers are
overwritten in place at the next step, so the caller gets a copy of each array; the info dicts
are new dicts from the env at every step (Fetch and :class:`~dmfbench.rl.mgr.MGRWrapper` build
them afresh, their arrays copied), so the caller gets a new list of new dicts holding the same
values. What a run sees is the same values (``tests/test_fast_paths.py``).
"""

from __future__ import annotations

from collections import OrderedDict
from typing import Any

import gymnasium as gym
import numpy as np
from stable_baselines3.common.env_util import is_wrapped
from stable_baselines3.common.monitor import Monitor
from stable_baselines3.common.vec_env import DummyVecEnv
from stable_baselines3.common.vec_env.base_vec_env import VecEnvObs, VecEnvStepReturn
from stable_baselines3.common.vec_env.util import dict_to_obs


class LeanDummyVecEnv(DummyVecEnv):
    """``DummyVecEnv`` returning copies of its buffers' arrays and of its info dicts instead
    of ``deepcopy`` of them (see the module docstring)."""

    def step_wait(self) -> VecEnvStepReturn:
        """SB3's ``step_wait`` (the same loop on the same buffers), returning a list of
        copies of the info dicts instead of their ``deepcopy``."""
        for env_idx in range(self.num_envs):
            obs, self.buf_rews[env_idx], terminated, truncated, self.buf_infos[env_idx] = \
                self.envs[env_idx].step(self.actions[env_idx])
            self.buf_dones[env_idx] = terminated or truncated
            self.buf_infos[env_idx]["TimeLimit.truncated"] = truncated and not terminated
            if self.buf_dones[env_idx]:
                self.buf_infos[env_idx]["terminal_observation"] = obs
                obs, self.reset_infos[env_idx] = self.envs[env_idx].reset()
            self._save_obs(env_idx, obs)
        return (self._obs_from_buf(), np.copy(self.buf_rews), np.copy(self.buf_dones),
                [dict(info) for info in self.buf_infos])

    def _obs_from_buf(self) -> VecEnvObs:
        return dict_to_obs(self.observation_space,
                           OrderedDict((key, value.copy()) for key, value in self.buf_obs.items()))


def training_vec_env(env: gym.Env) -> LeanDummyVecEnv:
    """``env`` as SB3 would wrap it for training (a ``Monitor`` in a one-env vec env)."""
    monitored: Any = env if is_wrapped(env, Monitor) else Monitor(env)
    return LeanDummyVecEnv([lambda: monitored])
