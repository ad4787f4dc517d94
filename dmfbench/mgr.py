"""``import dmfbench.mgr`` keeps working: the public names of :mod:`dmfbench.rl.mgr`."""

from dmfbench.rl.mgr import (
    MGRParams,
    MGRReplayBuffer,
    MGRWrapper,
    distances,
    goal_free_term,
    goal_term,
    mgr_reward,
)

__all__ = [
    "MGRParams", "MGRReplayBuffer", "MGRWrapper", "distances", "goal_free_term", "goal_term",
    "mgr_reward",
]
