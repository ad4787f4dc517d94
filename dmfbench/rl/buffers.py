"""SB3's HerReplayBuffer with its per-sample bookkeeping cached (same samples, less work).

``HerReplayBuffer.sample`` recomputes the indices of valid transitions (``ep_length > 0``) over
the whole buffer at every call: with 40 updates between two env steps and a 10^6-transition
buffer, that scan is repeated 40 times on unchanged data. :class:`HerBuffer` keeps the result
until the buffer changes (a new transition moves ``pos``), so ``np.random`` draws the very same
minibatches.
"""

from __future__ import annotations

import copy
from typing import Any

import numpy as np
import torch as th
from stable_baselines3 import HerReplayBuffer
from stable_baselines3.common.type_aliases import DictReplayBufferSamples


class HerBuffer(HerReplayBuffer):
    """``HerReplayBuffer`` whose valid-transition indices are computed once per buffer change."""

    def __init__(self, *args: Any, **kwargs: Any) -> None:
        super().__init__(*args, **kwargs)
        self._valid_key: tuple[int, bool] | None = None
        self._valid: np.ndarray | None = None

    def _valid_indices(self) -> np.ndarray:
        key = (self.pos, self.full)
        if self._valid is None or key != self._valid_key:
            self._valid = np.flatnonzero(self.ep_length > 0)
            self._valid_key = key
        return self._valid

    def add(self, *args: Any, **kwargs: Any) -> None:
        """Store a transition (and forget the cached indices)."""
        self._valid = None
        super().add(*args, **kwargs)

    def sample(self, batch_size: int, env: Any = None) -> DictReplayBufferSamples:  # type: ignore[override]
        """SB3's ``HerReplayBuffer.sample`` with the valid-index scan cached, gathered in one pass.

        SB3 gathers the real and the virtual part of a batch separately, converts each array to a
        tensor and concatenates the pairs (22 tensor copies and 8 ``cat`` calls a batch, at
        every update). This gathers both parts at once, in SB3's order (real rows first), with
        the same ``np.random`` draws in the same order, and makes each tensor once: the same
        numbers, dtypes and shapes (``tests/test_buffers.py``)."""
        if env is not None:  # VecNormalize rescales each part: SB3's own path
            return super().sample(batch_size, env)
        valid_indices = self._valid_indices()
        if valid_indices.size == 0:
            raise ValueError("unable to sample before the end of the first episode; raise "
                               "learning_starts above the episode length")
        sampled = np.random.choice(valid_indices, size=batch_size, replace=True)
        batch_indices, env_indices = np.unravel_index(sampled, self.ep_length.shape)
        nb_virtual = int(self.her_ratio * batch_size)
        n_real = batch_size - nb_virtual
        virtual_batch, real_batch = np.split(batch_indices, [nb_virtual])
        virtual_env, real_env = np.split(env_indices, [nb_virtual])
        rows = np.concatenate((real_batch, virtual_batch))
        envs = np.concatenate((real_env, virtual_env))
        obs = {key: value[rows, envs] for key, value in self.observations.items()}
        next_obs = {key: value[rows, envs] for key, value in self.next_observations.items()}
        infos: Any
        if self.copy_info_dict:
            infos = copy.deepcopy(self.infos[virtual_batch, virtual_env])
        else:
            infos = [{} for _ in range(nb_virtual)]
        new_goals = self._sample_goals(virtual_batch, virtual_env)
        obs["desired_goal"][n_real:] = new_goals
        next_obs["desired_goal"][n_real:] = new_goals
        assert self.env is not None, "HerBuffer needs its VecEnv to compute relabelled rewards"
        # The reward of the next achieved goal under the new goal, as SB3 computes it.
        virtual_rewards = self.env.env_method("compute_reward", next_obs["achieved_goal"][n_real:],
                                              new_goals, infos, indices=[0])[0]
        rewards = np.concatenate((self.rewards[real_batch, real_env],
                                  virtual_rewards.astype(np.float32)))
        dones = self.dones[rows, envs] * (1 - self.timeouts[rows, envs])
        return DictReplayBufferSamples(
            observations={key: th.from_numpy(value).to(self.device) for key, value in obs.items()},
            actions=th.from_numpy(self.actions[rows, envs]).to(self.device),
            next_observations={key: th.from_numpy(value).to(self.device)
                               for key, value in next_obs.items()},
            dones=th.from_numpy(dones.reshape(-1, 1)).to(self.device),
            rewards=th.from_numpy(rewards.reshape(-1, 1)).to(self.device),
        )
