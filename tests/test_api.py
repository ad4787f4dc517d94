"""DMF and MGR reused on a task dmfbench does not define, with plain stable-baselines3: the
README's Python API example, run for real on gymnasium-robotics' stock FetchPush-v4."""

from __future__ import annotations

from typing import Any

import gymnasium as gym
import gymnasium_robotics
import numpy as np
import pytest
import torch
from stable_baselines3 import DDPG

from dmfbench.rl.fusion import DMFPolicy, PrimitiveWeights, critic_from_primitive
from dmfbench.rl.mgr import MGRReplayBuffer, MGRWrapper, mgr_reward
from dmfbench.rl.normalize import NormalizerCallback
from dmfbench.rl.policies import GoalTD3Policy

gym.register_envs(gymnasium_robotics)

SMALL: dict[str, Any] = {"learning_starts": 100, "batch_size": 32, "buffer_size": 5000,
         "replay_buffer_class": MGRReplayBuffer, "verbose": 0}


@pytest.mark.slow
def test_dmf_and_mgr_on_a_stock_gymnasium_robotics_task() -> None:
    env = MGRWrapper(gym.make("FetchPush-v4"), noise_std=0.0, seed=0)
    obs, info = env.reset(seed=0)
    # A stock Fetch env has no info["gripper_pos"]: the wrapper reads it from the observation.
    np.testing.assert_allclose(info["gripper_pos"], obs["observation"][:3])
    reward = env.compute_reward(obs["achieved_goal"], obs["desired_goal"], info)
    assert np.isclose(reward, mgr_reward(d_og=info["d_og"], d_oe=info["d_oe"], d_es=None))

    primitives, models = [], []
    for seed in (0, 1):  # two "primitives" trained by the user with plain SB3 and MGR
        model = DDPG(GoalTD3Policy, env, seed=seed, policy_kwargs={"net_arch": [32, 32]}, **SMALL)
        model.learn(200, callback=NormalizerCallback())
        primitives.append(PrimitiveWeights.from_policy(model.policy, f"push-seed{seed}"))
        models.append(model)
    assert primitives[0].obs_std.ne(1.0).any(), "the normaliser learned the inputs' statistics"

    dmf = DDPG(DMFPolicy, env, seed=2, **SMALL,
               policy_kwargs={"net_arch": [32, 32], "primitives": primitives})
    fused: Any = dmf.policy.actor.mu[0]  # NormalizedFusion: each branch with its own statistics
    # Before training, each branch is its primitive's first layer with its own statistics.
    for layer, norm, primitive in zip(fused.fusion.branches, fused.normalizers, primitives):
        torch.testing.assert_close(layer.weight, primitive.weight)
        torch.testing.assert_close(norm.std, primitive.obs_std)
    # The variant that transfers: the critic (and its input statistics) from the first primitive.
    critic_from_primitive(dmf.policy, models[0].policy.state_dict())
    source: Any = models[0].policy  # SB3 types submodules by attribute name as Tensor | Module
    critic: Any = dmf.policy.critic
    torch.testing.assert_close(critic.qf0[0].weight, source.critic.qf0[0].weight)
    torch.testing.assert_close(dmf.policy.obs_normalizer.mean, source.obs_normalizer.mean)
    dmf.learn(200, callback=NormalizerCallback())
    action, _ = dmf.predict(obs, deterministic=True)
    assert action.shape == env.action_space.shape and np.all(np.abs(action) <= 1.0)


def test_a_policy_without_dmfbenchs_normaliser_is_refused_by_name() -> None:
    """`PrimitiveWeights.from_policy` takes what `model.policy` is to a type checker (SB3's
    BasePolicy); a plain SB3 policy, which has no input normaliser to carry, is refused with a
    message that says which policy to train with."""
    model = DDPG("MultiInputPolicy", gym.make("FetchPush-v4"), buffer_size=100, verbose=0,
                 policy_kwargs={"net_arch": [8]})
    with pytest.raises(TypeError, match=r"GoalTD3Policy .* not MultiInputPolicy, which has no"):
        PrimitiveWeights.from_policy(model.policy, "plain")
