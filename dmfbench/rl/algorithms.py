"""The algorithms a run trains with, one table entry each (as rl-zoo's ``ALGOS``).

An entry says which SB3 class learns, which policy it uses plain and under DMF, and what the
algorithm adds to the constructor; the config sections an algorithm reads are data in
:data:`dmfbench.rl.config.ALGO_SECTIONS` (config validation stays torch-free). Adding an
algorithm is one entry here and one there (``tests/test_algorithms.py`` checks they agree).
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass
from typing import Any

from stable_baselines3 import SAC, TD3
from stable_baselines3.common.off_policy_algorithm import OffPolicyAlgorithm

from dmfbench.rl.config import ALGO_SECTIONS, TrainConfig
from dmfbench.rl.ddpg import HerDDPG
from dmfbench.rl.fusion import DMFPolicy, DMFSACPolicy
from dmfbench.rl.policies import GoalSACPolicy, GoalTD3Policy


@dataclass(frozen=True)
class Algorithm:
    """One learner: its SB3 class, its policies, and its own constructor options."""

    name: str
    model: type[OffPolicyAlgorithm]  # HER needs a replay buffer: off-policy learners only
    policy: type[GoalTD3Policy] | type[GoalSACPolicy]
    dmf_policy: type[DMFPolicy] | type[DMFSACPolicy]
    # Options only this algorithm's constructor takes, from the config.
    options: Callable[[TrainConfig], dict[str, Any]]
    # Gaussian action noise (DDPG and TD3; SAC explores through its entropy term).
    action_noise: bool
    # dmf_head=primitive copies a primitive's actor head, built for a deterministic actor.
    primitive_head: bool

    @property
    def first_layer(self) -> str:
        """The actor's first layer, the one DMF fuses (``actor.mu.0``, SAC's
        ``actor.latent_pi.0``): the policy class knows it."""
        return self.policy.first_layer


def _ddpg_options(config: TrainConfig) -> dict[str, Any]:
    # The OpenAI HER recipe's extras (dmfbench.rl.ddpg), on SB3's DDPG alone.
    return {"random_eps": config.random_eps, "action_l2": config.action_l2,
            "clip_return": config.clip_return, "target_update": config.target_update,
            "critic_warmup": config.critic_warmup}


ALGORITHMS: dict[str, Algorithm] = {
    "ddpg": Algorithm("ddpg", HerDDPG, GoalTD3Policy, DMFPolicy, _ddpg_options,
                      action_noise=True, primitive_head=True),
    "td3": Algorithm("td3", TD3, GoalTD3Policy, DMFPolicy, lambda _: {},
                     action_noise=True, primitive_head=True),
    "sac": Algorithm("sac", SAC, GoalSACPolicy, DMFSACPolicy, lambda _: {},
                     action_noise=False, primitive_head=False),
}
assert set(ALGORITHMS) == set(ALGO_SECTIONS), "every algorithm declares its config sections"


def get_algorithm(name: str) -> Algorithm:
    """The entry called ``name``; a one-line error lists the valid names otherwise."""
    try:
        return ALGORITHMS[name]
    except KeyError:
        raise ValueError(f"unknown algo {name!r}; valid: {', '.join(ALGORITHMS)}") from None
