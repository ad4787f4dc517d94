"""``import dmfbench.normalize`` keeps working: the public names of :mod:`dmfbench.rl.normalize`."""

from dmfbench.rl.normalize import (
    GoalObsExtractor,
    NormalizerCallback,
    RunningNormalizer,
    flatten_goal_obs,
    goal_obs_dim,
)

__all__ = [
    "GoalObsExtractor", "NormalizerCallback", "RunningNormalizer", "flatten_goal_obs",
    "goal_obs_dim",
]
