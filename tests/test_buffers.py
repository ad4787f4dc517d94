"""HerBuffer draws exactly SB3's HerReplayBuffer minibatches (the same numbers, dtypes and
shapes, plain and MGR), before and after the buffer wraps, one at a time or a cycle's at once."""

from __future__ import annotations

import copy
from typing import Any

import numpy as np
import pytest
import torch
from stable_baselines3 import HerReplayBuffer

from dmfbench.rl.buffers import HerBuffer
from dmfbench.rl.config import apply_overrides, get_profile
from dmfbench.rl.methods import parse_method
from dmfbench.rl.training import build_model, make_env


def _pairs(x, y) -> list:
    pairs = [(x.actions, y.actions), (x.rewards, y.rewards), (x.dones, y.dones)]
    for key in x.observations:
        pairs += [(x.observations[key], y.observations[key]),
                  (x.next_observations[key], y.next_observations[key])]
    return pairs


def _global_key() -> np.ndarray:
    """A copy of numpy's global Mersenne Twister key: where the global generator stands."""
    state = np.random.get_state()
    assert isinstance(state, tuple)
    return state[1].copy()


def _same_samples(fast: HerBuffer) -> None:
    plain: Any = copy.copy(fast)
    plain.__class__ = HerReplayBuffer  # SB3's own sample() on the very same arrays
    plain.env = fast.env  # copy() drops it, as SB3 does when pickling
    for seed in range(3):
        np.random.seed(seed)
        a = [fast.sample(64) for _ in range(3)]
        np.random.seed(seed)
        b = [plain.sample(64) for _ in range(3)]
        for x, y in zip(a, b):
            for ours, theirs in _pairs(x, y):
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


@pytest.mark.parametrize("method", ["ddpg-her", "ddpg-her-mgr"])
def test_a_cycles_batches_at_once_equal_one_at_a_time(method: str) -> None:
    """sample_batches(n) is n sample() calls: the same np.random draws in the same order, and,
    for MGR with its distance noise on, the same draws of the env's noise generator."""
    from dmfbench.rl.buffers import split_batches

    config = apply_overrides(get_profile("smoke"), ["buffer_size=420", "learning_starts=100"])
    parsed = parse_method(method)
    model = build_model(parsed, config, make_env("push", "p1", config, mgr=parsed.uses_mgr,
                                                 noise_std=0.01, seed=0), seed=0)
    model.learn(300)
    buffer = model.replay_buffer
    assert isinstance(buffer, HerBuffer)
    vec_env: Any = buffer.env  # a DummyVecEnv, whose envs hold the wrappers
    wrapper = vec_env.envs[0]
    while not hasattr(wrapper, "noise_rng") and hasattr(wrapper, "env"):
        wrapper = wrapper.env
    noise_state = copy.deepcopy(getattr(wrapper, "noise_rng", None))
    assert (noise_state is not None) == parsed.uses_mgr  # MGR's noise generator is exercised
    np.random.seed(5)
    one_by_one = [buffer.sample(64) for _ in range(4)]
    after = _global_key()
    if noise_state is not None:  # MGR: rewind its noise generator too
        wrapper.noise_rng = noise_state
    np.random.seed(5)
    stacked = buffer.sample_batches(64, 4)
    assert np.array_equal(_global_key(), after)  # the generator ends where it did
    assert stacked.actions.shape[0] == 256
    for x, y in zip(split_batches(stacked, 4), one_by_one):
        for ours, theirs in _pairs(x, y):
            assert ours.dtype == theirs.dtype and ours.shape == theirs.shape
            assert torch.equal(ours, theirs)


@pytest.mark.parametrize("method", ["ddpg-her-mgr", "dmf2-mgr"])
def test_float32_observations_train_the_very_same_weights(method: str, tmp_path,
                                                          monkeypatch: pytest.MonkeyPatch) -> None:
    """Observations stored as float32 (goals as float64) give the learner the numbers SB3's
    float64 store gives it: the same weights after training, bit for bit."""
    from dmfbench.rl.training import untrained_primitives

    config = apply_overrides(get_profile("smoke"), ["buffer_size=420", "learning_starts=100"])
    parsed = parse_method(method)
    folders = untrained_primitives(config, tmp_path, parsed.n_primitives)
    weights = []
    for dtype in (None, np.float32):
        monkeypatch.setattr(HerBuffer, "observation_dtype", dtype)
        model = build_model(parsed, config, make_env("push", "p1", config, mgr=parsed.uses_mgr,
                                                     noise_std=0.0), 0, folders)
        assert model.replay_buffer is not None
        store = model.replay_buffer.observations
        assert store["observation"].dtype == (dtype or np.float64)
        assert store["desired_goal"].dtype == np.float64
        model.learn(300)
        weights.append({k: v.clone() for k, v in model.policy.state_dict().items()})
    assert weights[0].keys() == weights[1].keys()
    for key in weights[0]:
        assert torch.equal(weights[0][key], weights[1][key]), key
