"""MGR (paper Eq. 4): hand-computed values, the wrapper, and rewards after HER relabelling."""

from __future__ import annotations

import math

import gymnasium as gym
import numpy as np
import pytest
from stable_baselines3 import DDPG, HerReplayBuffer

from dmfbench.rl.mgr import MGRReplayBuffer, MGRWrapper, distances, mgr_reward


def test_hand_computed_cases() -> None:
    # Not at the goal, no obstacle: -0.3 - 0.35 * 0.1 - 0.35 * 0.2.
    assert mgr_reward(0.2, 0.1, None) == pytest.approx(-0.3 - 0.035 - 0.07)
    # At the goal (d_og below eta), obstacle far (d_es >= mu): only the distance terms.
    assert mgr_reward(0.01, 0.05, 0.5) == pytest.approx(-0.35 * 0.05 - 0.35 * 0.01)
    # Obstacle close: + log(0.05) - log(0.1) = -log 2.
    assert mgr_reward(0.01, 0.05, 0.05, mu=0.1) == pytest.approx(
        -0.35 * 0.05 - 0.35 * 0.01 - math.log(2))
    # eta is a strict threshold and the weights are options.
    assert mgr_reward(0.05, 0.0, None, eta=0.05) == pytest.approx(-0.35 * 0.05)
    assert mgr_reward(0.2, 0.0, None, alpha=(1.0, 0.0, 0.0)) == pytest.approx(-1.0)


def test_vectorised() -> None:
    d_og = np.array([0.2, 0.01, 0.01])
    d_oe = np.array([0.1, 0.05, 0.05])
    d_es = np.array([1.0, 0.5, 0.05])
    expected = [mgr_reward(a, b, c) for a, b, c in zip(d_og, d_oe, d_es)]
    np.testing.assert_allclose(mgr_reward(d_og, d_oe, d_es), expected)


def test_wrapper_reward_is_eq4_of_the_step() -> None:
    env = MGRWrapper(gym.make("dmfbench/Push-env-2-v0"), noise_std=0.0)
    obs, info = env.reset(seed=0)
    for _ in range(20):
        obs, reward, _, _, info = env.step(env.action_space.sample())
        d_og, d_oe, d_es = distances(obs["achieved_goal"], obs["desired_goal"],
                                     info["gripper_pos"], info["obstacle_pos"])
        assert reward == pytest.approx(float(mgr_reward(d_og, d_oe, d_es)), abs=1e-6)
        assert info["sparse_reward"] in (-1.0, 0.0)


def test_noise_is_seeded_and_only_when_asked() -> None:
    def rewards(noise: float, seed: int) -> list[float]:
        env = MGRWrapper(gym.make("dmfbench/Push-env-1-v0"), noise_std=noise)
        env.reset(seed=seed)
        env.action_space.seed(seed)
        return [env.step(env.action_space.sample())[1] for _ in range(10)]

    assert rewards(0.01, 3) == rewards(0.01, 3)
    assert rewards(0.01, 3) != rewards(0.0, 3)
    assert rewards(0.0, 3) == rewards(0.0, 3)


def _relabelled_batch(buffer_class: type, **buffer_kwargs) -> tuple:
    env = MGRWrapper(gym.make("dmfbench/Push-env-3-v0"), noise_std=0.0)
    model = DDPG("MultiInputPolicy", env, replay_buffer_class=buffer_class,
                 replay_buffer_kwargs={"n_sampled_goal": 4, **buffer_kwargs},
                 learning_starts=10_000, buffer_size=2_000, seed=0,
                 policy_kwargs={"net_arch": [16]})
    model.learn(300)  # random actions only: fills the buffer with 6 episodes
    assert model.replay_buffer is not None
    samples = model.replay_buffer.sample(1024)
    return env, samples


@pytest.mark.parametrize(("buffer_class", "kwargs"), [
    (MGRReplayBuffer, {}), (HerReplayBuffer, {"copy_info_dict": True})])
def test_relabelled_rewards_are_eq4_at_the_new_goal(buffer_class: type, kwargs: dict) -> None:
    env, samples = _relabelled_batch(buffer_class, **kwargs)
    obs = {k: v.numpy() for k, v in samples.observations.items()}
    nxt = {k: v.numpy() for k, v in samples.next_observations.items()}
    # The gripper position is the first 3 observation entries of the next state.
    d_og, d_oe, d_es = distances(nxt["achieved_goal"], obs["desired_goal"],
                                 nxt["observation"][:, :3], env.unwrapped.obstacle_positions)
    expected = mgr_reward(d_og, d_oe, d_es)
    np.testing.assert_allclose(samples.rewards.numpy().ravel(), expected, atol=1e-5)
    # The next state carries the relabelled goal, and goals were really relabelled: 6 episodes
    # have 6 original goals, relabelling gives many more.
    np.testing.assert_array_equal(obs["desired_goal"], nxt["desired_goal"])
    assert len(np.unique(obs["desired_goal"], axis=0)) > 100


def test_plain_her_without_infos_is_refused_clearly() -> None:
    env = MGRWrapper(gym.make("dmfbench/Push-env-1-v0"))
    with pytest.raises(ValueError, match="MGRReplayBuffer"):
        env.compute_reward(np.zeros((2, 3)), np.ones((2, 3)), [{}, {}])
