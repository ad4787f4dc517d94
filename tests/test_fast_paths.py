"""The speed-ups that fork library code give the library's numbers: ``GoalTD3Policy.predict``
returns exactly the actions SB3's own ``predict`` returns, for one env's observation and for a
batch, deterministic or not, plain and fused (DMF) actors; exploring, storing a transition, the
vector env and the normaliser likewise."""

from __future__ import annotations

from pathlib import Path
from typing import Any

import gymnasium as gym
import numpy as np
import pytest
from stable_baselines3.common.policies import BasePolicy

from dmfbench.rl.config import apply_overrides, get_profile
from dmfbench.rl.methods import parse_method
from dmfbench.rl.normalize import NormalizerCallback
from dmfbench.rl.training import build_model, make_env, untrained_primitives

from .conftest import TINY


@pytest.mark.parametrize("method", ["ddpg-her", "dmf2"])
def test_predict_equals_sb3s(method: str, tmp_path: Path) -> None:
    config = apply_overrides(get_profile("smoke"), TINY)
    parsed = parse_method(method)
    folders = untrained_primitives(config, tmp_path, parsed.n_primitives)
    model = build_model(parsed, config, make_env("push", "env-1", config, mgr=False,
                                                 noise_std=0.0, seed=0), 0, folders)
    model.learn(200, callback=NormalizerCallback())  # a normaliser that is not the identity
    policy = model.policy
    vec_env: Any = model.env  # SB3's VecEnv on a dict observation space
    batch = vec_env.reset()  # (1, dim) per key, as SB3's VecEnv gives
    single = {k: v[0] for k, v in batch.items()}
    for obs in (batch, single, {k: np.repeat(v, 3, axis=0) for k, v in batch.items()}):
        for deterministic in (True, False):
            ours, _ = policy.predict(obs, deterministic=deterministic)
            theirs, _ = BasePolicy.predict(policy, obs, deterministic=deterministic)
            assert ours.shape == theirs.shape and ours.dtype == theirs.dtype
            assert np.array_equal(ours, theirs)


def test_storing_a_transition_keeps_sb3s_values() -> None:
    """``HerDDPG._store_transition`` (copies in place of a deepcopy) fills the replay buffer
    with the very values SB3's own does, terminal observations of finished episodes included,
    and training on it gives the same weights."""
    import torch
    from stable_baselines3.common.off_policy_algorithm import OffPolicyAlgorithm

    config = apply_overrides(get_profile("smoke"), TINY)

    def trained(sb3s: bool):
        model: Any = build_model(parse_method("ddpg-her-mgr"), config, make_env(
            "push", "env-1", config, mgr=True, noise_std=0.0, seed=0), 0, [])
        if sb3s:
            model._store_transition = OffPolicyAlgorithm._store_transition.__get__(model)
        model.learn(260, callback=NormalizerCallback())
        return model

    ours, theirs = trained(False), trained(True)
    a, b = ours.replay_buffer, theirs.replay_buffer
    assert a.pos == b.pos > 0
    for store in ("observations", "next_observations"):
        for key in getattr(a, store):
            assert np.array_equal(getattr(a, store)[key], getattr(b, store)[key]), (store, key)
    for field in ("actions", "rewards", "dones", "timeouts"):
        assert np.array_equal(getattr(a, field), getattr(b, field)), field
    assert all(torch.equal(x, y) for x, y in zip(ours.policy.parameters(),
                                                 theirs.policy.parameters()))


@pytest.mark.parametrize("method", ["ddpg-her-mgr", "dmf2-mgr"])
def test_exploring_gives_sb3s_actions(method: str, tmp_path: Path) -> None:
    """``HerDDPG._explore`` (the policy's output, scaled, noised and unscaled without SB3's
    calls around it) gives the actions and stored actions SB3's ``_sample_action`` gives for
    the same random state, one env's observation and a batch, and a run acting with it
    trains the very weights of one acting with SB3's (noise and random actions included)."""
    import torch
    from stable_baselines3.common.off_policy_algorithm import OffPolicyAlgorithm

    config = apply_overrides(get_profile("smoke"), TINY)
    parsed = parse_method(method)
    folders = untrained_primitives(config, tmp_path, parsed.n_primitives)

    def trained(sb3s: bool):
        model: Any = build_model(parsed, config, make_env("push", "env-1", config, mgr=True,
                                                     noise_std=0.0, seed=0), 0, folders)
        if sb3s:
            model._explore = lambda noise: None
        model.learn(260, callback=NormalizerCallback())
        return model

    ours, theirs = trained(False), trained(True)
    assert ours.random_eps > 0 and ours.action_noise is not None
    assert all(torch.equal(x, y) for x, y in zip(ours.policy.parameters(),
                                                 theirs.policy.parameters()))
    assert np.array_equal(ours.replay_buffer.actions, theirs.replay_buffer.actions)
    batch = ours._last_obs
    for obs in (batch, {k: np.repeat(v, 3, axis=0) for k, v in batch.items()}):
        ours._last_obs = obs
        for noise in (ours.action_noise, None):
            np.random.seed(1)
            explored = ours._explore(noise)
            np.random.seed(1)
            sb3s = OffPolicyAlgorithm._sample_action(ours, 0, noise, len(obs["observation"]))
            assert explored is not None
            for a, b in zip(explored, sb3s):
                assert a.dtype == b.dtype and a.shape == b.shape and np.array_equal(a, b)


def _same(a: Any, b: Any) -> bool:
    """Equal values, arrays bit for bit, nested dicts and lists alike."""
    if isinstance(a, dict) and isinstance(b, dict):
        return a.keys() == b.keys() and all(_same(a[k], b[k]) for k in a)
    if isinstance(a, (list, tuple)) and isinstance(b, (list, tuple)):
        return len(a) == len(b) and all(_same(x, y) for x, y in zip(a, b))
    if isinstance(a, np.ndarray) or isinstance(b, np.ndarray):
        return np.array_equal(a, b)
    return bool(a == b) and type(a) is type(b)


def test_the_lean_vec_env_returns_what_sb3s_returns() -> None:
    """``LeanDummyVecEnv`` (copies in place of deepcopies) returns SB3's ``DummyVecEnv``'s
    observations, rewards, dones and info dicts (terminal observations and Monitor's episode
    records included) over several episodes, and nothing it returns is a buffer it reuses."""
    from stable_baselines3.common.monitor import Monitor
    from stable_baselines3.common.vec_env import DummyVecEnv

    from dmfbench.rl.vec_env import training_vec_env

    config = apply_overrides(get_profile("smoke"), TINY)

    def env() -> gym.Env:
        return make_env("slide", "env-2", config, mgr=True, noise_std=0.1, seed=4)

    sb3s_env = Monitor(env())  # as SB3 wraps an env it is given
    ours, theirs = training_vec_env(env()), DummyVecEnv([lambda: sb3s_env])
    for vec in (ours, theirs):
        vec.seed(4)
    assert _same(ours.reset(), theirs.reset())
    rng = np.random.default_rng(0)
    finished = 0
    for _ in range(120):  # two episodes and a part
        actions = rng.uniform(-1, 1, size=(1, 4)).astype(np.float32)
        a, b = ours.step(actions), theirs.step(actions)
        for step in (a, b):  # Monitor's episode record holds its wall time: not a value to match
            step[3][0].get("episode", {}).pop("t", None)
        assert _same(a, b)
        finished += "terminal_observation" in b[3][0] and "episode" in b[3][0]
        obs, _, _, infos = a
        assert isinstance(obs, dict)
        obs["observation"][:] = np.nan  # a caller may write into what it got
        infos[0]["written"] = True
    assert finished == 2
    final, _, _, final_infos = ours.step(actions)
    assert isinstance(final, dict)
    assert not np.isnan(final["observation"]).any() and "written" not in final_infos[0]


def test_the_normalisers_cached_views_follow_its_buffers() -> None:
    """The running normaliser updates numpy views of its buffers made once; a copy (deepcopy,
    pickle), a dtype change or loaded statistics must still update the buffers they hold, with
    the arithmetic of a fresh normaliser."""
    import copy
    import pickle

    import torch

    from dmfbench.rl.normalize import RunningNormalizer

    rows = np.random.default_rng(0).normal(size=(3, 5))
    fresh = RunningNormalizer(5)
    for row in rows:
        fresh.update(row[None])
    original = RunningNormalizer(5)
    original.update(rows[:1])
    for copied in (copy.deepcopy(original), pickle.loads(pickle.dumps(original))):
        for row in rows[1:]:
            copied.update(row[None])
        assert all(torch.equal(a, b) for a, b in zip(copied.state_dict().values(),
                                                     fresh.state_dict().values()))
    assert float(original.count) == 1.0  # its copies' updates did not reach it
    loaded = RunningNormalizer(5)
    loaded.update(rows[:1])  # views made ...
    loaded.load_state_dict(original.state_dict())  # ... then statistics copied into the buffers
    for row in rows[1:]:
        loaded.update(row[None])
    assert torch.equal(loaded.mean, fresh.mean) and float(loaded.count) == 3.0
    widened = copy.deepcopy(original).double()  # new buffers of another dtype
    widened.update(rows[1:2])
    assert widened.mean.dtype == torch.float64 and float(widened.count) == 2.0
