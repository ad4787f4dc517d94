"""torch's Adam state, for the learners that take Adam's step themselves (``learner=compiled``
and ``learner=jax``): they read and write the optimisers' own tensors, so that snapshots,
resumes and an eager step afterwards see what torch's Adam would hold."""

from __future__ import annotations

from collections.abc import Sequence
from typing import Any

import torch

from dmfbench.rl.errors import LearnerUnsupported


def check_plain_adam(optimizers: Sequence[torch.optim.Optimizer], learner: str) -> None:
    """Refuse what those learners do not implement: weight decay, AMSGrad, maximising, more than
    one parameter group."""
    for optimizer in optimizers:
        group = optimizer.param_groups[0]
        if group.get("weight_decay", 0) or group.get("amsgrad") or group.get("maximize") or \
                len(optimizer.param_groups) != 1:
            raise LearnerUnsupported(f"learner={learner} implements plain Adam; use "
                                     "learner=eager")


def adam_states(optimizer: torch.optim.Optimizer, params: Sequence[torch.Tensor]
                ) -> list[dict[str, Any]]:
    """The optimiser's state of each of ``params``, created as torch's Adam creates it on its
    first step when it does not exist yet."""
    states = []
    for p in params:
        state = optimizer.state[p]
        if not state:
            state["step"] = torch.tensor(0.0)
            state["exp_avg"] = torch.zeros_like(p, memory_format=torch.preserve_format)
            state["exp_avg_sq"] = torch.zeros_like(p, memory_format=torch.preserve_format)
        states.append(state)
    return states
