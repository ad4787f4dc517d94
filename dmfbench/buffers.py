"""SB3's HerReplayBuffer with its per-sample bookkeeping cached (same samples, less work).

``HerReplayBuffer.sample`` recomputes the indices of valid transitions (``ep_length > 0``) over
the whole buffer at every call: with 40 updates between two env steps and a 10^6-transition
buffer, that scan is repeated 40 times on unchanged data. :class:`HerBuffer` keeps the result
until the buffer changes (a new transition moves ``pos``), so ``np.random`` draws the very same
minibatches.
"""

from __future__ import annotations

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
        """SB3's ``HerReplayBuffer.sample`` step by step, with the valid-index scan cached."""
        valid_indices = self._valid_indices()
        if valid_indices.size == 0:
            raise ValueError("unable to sample before the end of the first episode; raise "
                               "learning_starts above the episode length")
        sampled = np.random.choice(valid_indices, size=batch_size, replace=True)
        batch_indices, env_indices = np.unravel_index(sampled, self.ep_length.shape)
        nb_virtual = int(self.her_ratio * batch_size)
        virtual_batch, real_batch = np.split(batch_indices, [nb_virtual])
        virtual_env, real_env = np.split(env_indices, [nb_virtual])
        real = self._get_real_samples(real_batch, real_env, env)
        virtual = self._get_virtual_samples(virtual_batch, virtual_env, env)
        return DictReplayBufferSamples(
            observations={key: th.cat((real.observations[key], virtual.observations[key]))
                          for key in virtual.observations},
            actions=th.cat((real.actions, virtual.actions)),
            next_observations={key: th.cat((real.next_observations[key],
                                            virtual.next_observations[key]))
                               for key in virtual.next_observations},
            dones=th.cat((real.dones, virtual.dones)),
            rewards=th.cat((real.rewards, virtual.rewards)),
        )
