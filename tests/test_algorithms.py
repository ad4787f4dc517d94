"""The algorithm table: one entry per algorithm the config accepts, each building its SB3 class
with its own policies and options."""

from __future__ import annotations

import pytest
from stable_baselines3 import SAC, TD3

from dmfbench.rl.algorithms import ALGORITHMS, get_algorithm
from dmfbench.rl.config import ALGO_SECTIONS, ALGOS, apply_overrides, get_profile
from dmfbench.rl.ddpg import HerDDPG
from dmfbench.rl.methods import parse_method
from dmfbench.rl.policies import GoalSACPolicy, GoalTD3Policy
from dmfbench.rl.training import build_model, make_env

from .conftest import TINY


def test_the_table_and_the_config_name_the_same_algorithms() -> None:
    assert tuple(ALGORITHMS) == ALGOS and set(ALGO_SECTIONS) == set(ALGOS)
    with pytest.raises(ValueError, match="unknown algo 'ppo'; valid: ddpg, td3, sac"):
        get_algorithm("ppo")


@pytest.mark.parametrize(("algo", "model_class", "policy", "first_layer"), [
    ("ddpg", HerDDPG, GoalTD3Policy, "actor.mu.0"),
    ("td3", TD3, GoalTD3Policy, "actor.mu.0"),
    ("sac", SAC, GoalSACPolicy, "actor.latent_pi.0")])
def test_each_entry_builds_its_class_with_its_options(algo: str, model_class: type, policy: type,
                                                      first_layer: str) -> None:
    config = apply_overrides(get_profile("smoke"), [*TINY, f"algo={algo}", "random_eps=0.25"])
    env = make_env("push", "env-1", config, mgr=False, noise_std=0.0, seed=0)
    model = build_model(parse_method("ddpg-her"), config, env, 0)
    assert type(model) is model_class and isinstance(model.policy, policy)
    assert get_algorithm(algo).first_layer == first_layer
    assert f"{first_layer}.weight" in model.policy.state_dict()
    # The recipe's extras reach DDPG alone; Gaussian noise reaches DDPG and TD3.
    assert (getattr(model, "random_eps", None) == 0.25) == (algo == "ddpg")
    assert (model.action_noise is not None) == (algo != "sac")
