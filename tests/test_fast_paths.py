"""The speed-ups that fork library code give the library's numbers: ``GoalTD3Policy.predict``
returns exactly the actions SB3's own ``predict`` returns, for one env's observation and for a
batch, deterministic or not, plain and fused (DMF) actors."""

from __future__ import annotations

from pathlib import Path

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
    batch = model.env.reset()  # (1, dim) per key, as SB3's VecEnv gives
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
        model = build_model(parse_method("ddpg-her-mgr"), config, make_env(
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
