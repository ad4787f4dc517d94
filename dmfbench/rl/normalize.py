"""Running mean/std normalisation of observations and goals, as in OpenAI's HER baselines.

The normaliser lives inside the policy (torch buffers), so acting, training and a saved model all
apply the same statistics, and a DMF branch can carry the statistics of its own primitive.
"""

from __future__ import annotations

from typing import Any

import numpy as np
import torch
from gymnasium import spaces
from stable_baselines3.common.callbacks import BaseCallback
from stable_baselines3.common.torch_layers import BaseFeaturesExtractor
from torch import nn

GOAL_OBS_KEYS = ("observation", "desired_goal")


class RunningNormalizer(nn.Module):
    """``clip((x - mean) / max(std, eps), -clip, clip)`` with statistics updated from data.

    ``update`` accumulates exact sums (float64), as OpenAI's ``Normalizer`` does; ``eps`` bounds the
    std from below (0.01) so constant inputs do not explode.
    """

    # Buffers (registered in __init__), declared for the type checker.
    count: torch.Tensor
    sum: torch.Tensor
    sumsq: torch.Tensor
    mean: torch.Tensor
    std: torch.Tensor

    def __init__(self, size: int, clip: float = 5.0, eps: float = 1e-2,
                 enabled: bool = True) -> None:
        super().__init__()
        self.clip, self.eps, self.enabled = float(clip), float(eps), enabled
        self.register_buffer("count", torch.zeros((), dtype=torch.float64))
        self.register_buffer("sum", torch.zeros(size, dtype=torch.float64))
        self.register_buffer("sumsq", torch.zeros(size, dtype=torch.float64))
        self.register_buffer("mean", torch.zeros(size, dtype=torch.float32))
        self.register_buffer("std", torch.ones(size, dtype=torch.float32))

    def update(self, batch: np.ndarray | torch.Tensor) -> None:
        """Add a batch (n, size) to the statistics and refresh mean and std."""
        if self.sum.device.type == "cpu":
            # Called once per env step: numpy on views of the CPU buffers costs a fraction of the
            # equivalent torch calls on such small arrays, for the same float64 arithmetic (and
            # needs no ``no_grad``, whose context costs as much as this update's arithmetic).
            count, total, total_sq, mean_out, std_out = self._cpu_views()
            rows = np.asarray(batch, dtype=np.float64).reshape(-1, total.size)
            count += rows.shape[0]
            total += rows.sum(0)
            total_sq += (rows * rows).sum(0)
            mean = total / count
            var = np.maximum(total_sq / count - mean * mean, 0.0)
            mean_out[:] = mean
            std_out[:] = np.sqrt(np.maximum(var, self.eps**2))
            return
        with torch.no_grad():
            x: torch.Tensor = torch.as_tensor(np.asarray(batch), dtype=torch.float64,
                                device=self.sum.device).reshape(-1, self.sum.numel())
            self.count += x.shape[0]
            self.sum += x.sum(0)
            self.sumsq += (x * x).sum(0)
            mean_t = self.sum / self.count
            var_t = torch.clamp(self.sumsq / self.count - mean_t * mean_t, min=0.0)
            self.mean.copy_(mean_t.float())
            self.std.copy_(torch.sqrt(torch.clamp(var_t, min=self.eps**2)).float())

    def _cpu_views(self) -> tuple[np.ndarray, ...]:
        """numpy views of the five CPU buffers (count, sum, sumsq, mean, std), made once: a
        ``Tensor.numpy()`` costs microseconds and the update ran five an env step. Made again
        whenever a buffer is another tensor (``.to()``, ``.double()`` and the like replace
        them; ``load_state_dict`` copies into them, so views stay valid)."""
        buffers = (self.count, self.sum, self.sumsq, self.mean, self.std)
        cached = self.__dict__.get("_views")
        if cached is None or any(a is not b for a, b in zip(cached[0], buffers)):
            cached = self.__dict__["_views"] = (buffers, tuple(b.numpy() for b in buffers))
        return cached[1]

    def __getstate__(self) -> dict[str, Any]:
        # A copy (deepcopy, pickle) gets new buffers: views of the old ones must not go with it.
        state = self.__dict__.copy()
        state.pop("_views", None)
        return state

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        """Normalise and clip ``x`` (identity when disabled)."""
        if not self.enabled:
            return x
        return torch.clamp((x - self.mean) / self.std, -self.clip, self.clip)


def goal_obs_dim(observation_space: spaces.Dict) -> int:
    """Size of the policy input: the observation and the desired goal, concatenated."""
    return sum(int(np.prod(observation_space[k].shape or ())) for k in GOAL_OBS_KEYS)


def flatten_goal_obs(obs: dict[str, np.ndarray]) -> np.ndarray:
    """numpy twin of :class:`GoalObsExtractor`'s concatenation, for normaliser updates."""
    return np.concatenate([np.asarray(obs[k]).reshape(len(obs[k]), -1) for k in GOAL_OBS_KEYS],
                          axis=-1)


class GoalObsExtractor(BaseFeaturesExtractor):
    """Features = normaliser(observation || desired_goal).

    ``achieved_goal`` is left out: in Fetch it is the object position, already in ``observation``.
    ``normalizer=None`` gives the raw concatenation (DMF branches then normalise themselves).
    """

    def __init__(self, observation_space: spaces.Dict,
                 normalizer: RunningNormalizer | None = None) -> None:
        super().__init__(observation_space, features_dim=goal_obs_dim(observation_space))
        self.normalizer = normalizer

    def forward(self, observations: dict[str, torch.Tensor]) -> torch.Tensor:
        """Concatenate and (optionally) normalise."""
        x = torch.cat([observations[k].float().flatten(1) for k in GOAL_OBS_KEYS], dim=1)
        return x if self.normalizer is None else self.normalizer(x)


class NormalizerCallback(BaseCallback):
    """Feed every collected observation and goal to the policy's running normaliser: pass it to
    ``learn`` (``model.learn(n, callback=NormalizerCallback())``), as dmfbench's runs do; without
    it the normaliser keeps its initial statistics."""

    def _on_step(self) -> bool:
        normalizer = getattr(self.model.policy, "obs_normalizer", None)
        if normalizer is not None:
            normalizer.update(flatten_goal_obs(self.locals["new_obs"]))
        return True
