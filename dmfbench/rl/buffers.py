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
    """``HerReplayBuffer`` whose valid-transition indices are computed once per buffer change,
    and whose ``observation`` arrays hold float32."""

    # What the observations (not the goals) are stored as. Every learner reads them as float32
    # (the features extractors' ``.float()``), so storing them so gives the learner the very
    # same numbers (float64 -> float32 rounds the same in numpy and torch) in half the memory
    # and without a conversion at each update. The goals keep the env's float64: relabelled
    # rewards are computed from them. None keeps SB3's dtype (the equivalence test's reference).
    observation_dtype: type | None = np.float32

    def __init__(self, *args: Any, **kwargs: Any) -> None:
        super().__init__(*args, **kwargs)
        self._valid_key: tuple[int, bool] | None = None
        self._valid: np.ndarray | None = None
        if self.observation_dtype is not None and "observation" in self.observations:
            for store in (self.observations, self.next_observations):
                store["observation"] = store["observation"].astype(self.observation_dtype)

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
        return self._gather([self._draw(batch_size)], batch_size)

    def sample_batches(self, batch_size: int, n: int) -> DictReplayBufferSamples:
        """``n`` successive :meth:`sample` calls' batches, stacked: batch ``i`` is rows
        ``i * batch_size`` to ``(i + 1) * batch_size``, and equals what the ``i``-th call would
        return. The random draws are made batch by batch in SB3's order (which transitions, then
        their future goals); the gathering, the relabelled rewards (one ``compute_reward`` call:
        it is row-wise, and its noise generator is drawn in the same order) and the tensors are
        made once for all ``n``. A learner that runs a cycle's updates back to back uses it."""
        return self._gather([self._draw(batch_size) for _ in range(n)], batch_size)

    def _draw(self, batch_size: int) -> tuple[np.ndarray, ...]:
        """One batch's random draws, as SB3's ``sample`` makes them: the transitions (real rows
        first in the batch, then the relabelled ones) and the relabelled rows' new goals."""
        valid_indices = self._valid_indices()
        if valid_indices.size == 0:
            raise ValueError("unable to sample before the end of the first episode; raise "
                               "learning_starts above the episode length")
        sampled = np.random.choice(valid_indices, size=batch_size, replace=True)
        batch_indices, env_indices = np.unravel_index(sampled, self.ep_length.shape)
        nb_virtual = int(self.her_ratio * batch_size)
        virtual_batch, real_batch = np.split(batch_indices, [nb_virtual])
        virtual_env, real_env = np.split(env_indices, [nb_virtual])
        new_goals = self._sample_goals(virtual_batch, virtual_env)
        return real_batch, real_env, virtual_batch, virtual_env, new_goals

    def _gather(self, draws: list[tuple[np.ndarray, ...]], batch_size: int
                ) -> DictReplayBufferSamples:
        """The batches of ``draws``, stacked in order, each laid out as SB3's (real rows, then
        relabelled)."""
        real_batch, real_env, virtual_batch, virtual_env, new_goals = (
            np.concatenate(part) for part in zip(*draws))
        n_real = len(draws[0][0])
        # Row positions in the stacked batch: each batch's first n_real rows are its real ones.
        within = np.arange(batch_size) < n_real
        is_real = np.tile(within, len(draws))
        rows, envs = np.empty(is_real.size, dtype=np.intp), np.empty(is_real.size, dtype=np.intp)
        rows[is_real], rows[~is_real] = real_batch, virtual_batch
        envs[is_real], envs[~is_real] = real_env, virtual_env
        obs = {key: value[rows, envs] for key, value in self.observations.items()}
        next_obs = {key: value[rows, envs] for key, value in self.next_observations.items()}
        infos: Any
        if self.copy_info_dict:
            infos = copy.deepcopy(self.infos[virtual_batch, virtual_env])
        else:
            infos = [{} for _ in range(len(virtual_batch))]
        obs["desired_goal"][~is_real] = new_goals
        next_obs["desired_goal"][~is_real] = new_goals
        assert self.env is not None, "HerBuffer needs its VecEnv to compute relabelled rewards"
        # The reward of the next achieved goal under the new goal, as SB3 computes it.
        virtual_rewards = self.env.env_method("compute_reward",
                                              next_obs["achieved_goal"][~is_real],
                                              new_goals, infos, indices=[0])[0]
        rewards = np.empty(is_real.size, dtype=np.float32)
        rewards[is_real] = self.rewards[real_batch, real_env]
        rewards[~is_real] = virtual_rewards.astype(np.float32)
        dones = self.dones[rows, envs] * (1 - self.timeouts[rows, envs])
        return DictReplayBufferSamples(
            observations={key: th.from_numpy(value).to(self.device) for key, value in obs.items()},
            actions=th.from_numpy(self.actions[rows, envs]).to(self.device),
            next_observations={key: th.from_numpy(value).to(self.device)
                               for key, value in next_obs.items()},
            dones=th.from_numpy(dones.reshape(-1, 1)).to(self.device),
            rewards=th.from_numpy(rewards.reshape(-1, 1)).to(self.device),
        )


def split_batches(stacked: DictReplayBufferSamples, n: int) -> list[DictReplayBufferSamples]:
    """The ``n`` equal batches of a :meth:`HerBuffer.sample_batches` result, as views."""

    def parts(tensor: th.Tensor) -> tuple[th.Tensor, ...]:
        return th.chunk(tensor, n)

    obs = {key: parts(value) for key, value in stacked.observations.items()}
    next_obs = {key: parts(value) for key, value in stacked.next_observations.items()}
    actions, dones, rewards = parts(stacked.actions), parts(stacked.dones), parts(stacked.rewards)
    return [DictReplayBufferSamples(
        observations={key: value[i] for key, value in obs.items()}, actions=actions[i],
        next_observations={key: value[i] for key, value in next_obs.items()},
        dones=dones[i], rewards=rewards[i]) for i in range(n)]
