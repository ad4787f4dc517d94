"""HerBuffer draws exactly SB3's HerReplayBuffer minibatches (the same numbers, dtypes and
shapes, plain and MGR), before and after the buffer wraps."""

from __future__ import annotations

import copy

import numpy as np
import pytest
import torch
from stable_baselines3 import HerReplayBuffer

from dmfbench.rl.buffers import HerBuffer
from dmfbench.rl.config import apply_overrides, get_profile
from dmfbench.rl.methods import parse_method
from dmfbench.rl.training import build_model, make_env


def _same_samples(fast: HerBuffer) -> None:
    plain = copy.copy(fast)
    plain.__class__ = HerReplayBuffer  # SB3's own sample() on the very same arrays
    plain.env = fast.env  # copy() drops it, as SB3 does when pickling
    for seed in range(3):
        np.random.seed(seed)
        a = [fast.sample(64) for _ in range(3)]
        np.random.seed(seed)
        b = [plain.sample(64) for _ in range(3)]
        for x, y in zip(a, b):
            pairs = [(x.actions, y.actions), (x.rewards, y.rewards), (x.dones, y.dones)]
            for key in x.observations:
                pairs += [(x.observations[key], y.observations[key]),
                          (x.next_observations[key], y.next_observations[key])]
            for ours, theirs in pairs:
                assert ours.dtype == theirs.dtype and ours.shape == theirs.shape
                assert torch.equal(ours, theirs)


@pytest.mark.parametrize("method", ["ddpg-her", "ddpg-her-mgr"])
def test_her_buffer_matches_sb3_and_tracks_new_data(method: str) -> None:
    config = apply_overrides(get_profile("smoke"), ["buffer_size=420", "learning_starts=100"])
    parsed = parse_method(method)
    model = build_model(parsed, config, make_env("push", "p1", config, mgr=parsed.uses_mgr,
                                                 noise_std=0.0), seed=0)
    buffer = model.replay_buffer
    assert isinstance(buffer, HerBuffer)
    model.learn(300)
    _same_samples(buffer)
    before = buffer._valid_indices().copy()
    model.learn(300, reset_num_timesteps=False)  # wraps: old episodes are overwritten
    assert buffer.full
    assert not np.array_equal(before, buffer._valid_indices())
    _same_samples(buffer)
