"""The policies every dmfbench run trains: SB3's TD3/DDPG and SAC policies on observation ||
goal with one running input normaliser shared by actor and critic (the normaliser of OpenAI's
HER recipe, which SB3 lacks), and an acting path that skips SB3's per-call checks and copies.
A user's own task trains with them as with SB3's (``DDPG(GoalTD3Policy, env, ...)``); DMF's
policies (``fusion``) are these with a fused first layer."""

from __future__ import annotations

from typing import Any

import numpy as np
import torch
from gymnasium import spaces
from stable_baselines3.sac.policies import SACPolicy
from stable_baselines3.td3.policies import Actor, TD3Policy
from torch import nn
from torch.nn import functional as F

from dmfbench.rl import acting
from dmfbench.rl.normalize import (
    GOAL_OBS_KEYS,
    GoalObsExtractor,
    RunningNormalizer,
    flatten_goal_obs,
    goal_obs_dim,
)


def _normalizer_kwargs(observation_space: spaces.Dict, normalize: bool, obs_clip: float,
                       kwargs: dict[str, Any]) -> RunningNormalizer:
    normalizer = RunningNormalizer(goal_obs_dim(observation_space), clip=obs_clip,
                                   enabled=normalize)
    kwargs["features_extractor_class"] = GoalObsExtractor
    kwargs["features_extractor_kwargs"] = {"normalizer": normalizer}
    return normalizer


class GoalPolicy:
    """What the goal policies add to SB3's: one running normaliser of observation || goal
    shared by actor and critic, and a cheap mode switch (SB3 calls ``set_training_mode`` before
    every ``predict``, once per env step, and it walks every submodule; skipped when the actor
    and critic are already in that mode)."""

    training: bool
    first_layer: str  # the state-dict name of the actor's first Linear, which DMF fuses
    actor: Any  # SB3's Actor (TD3) or Actor (SAC): each policy class declares its own
    critic: Any
    obs_normalizer: RunningNormalizer

    def __init__(self, observation_space: spaces.Dict, action_space: spaces.Box, lr_schedule: Any,
                 *args: Any, normalize: bool = True, obs_clip: float = 5.0, **kwargs: Any) -> None:
        normalizer = _normalizer_kwargs(observation_space, normalize, obs_clip, kwargs)
        super().__init__(observation_space, action_space, lr_schedule, *args, **kwargs)  # type: ignore[call-arg]
        self.obs_normalizer = normalizer

    def set_training_mode(self, mode: bool) -> None:
        """Put the policy in training or evaluation mode (a no-op when it already is)."""
        if self.training == mode and self.actor.training == mode and self.critic.training == mode:
            return
        super().set_training_mode(mode)  # type: ignore[misc]


class GoalTD3Policy(GoalPolicy, TD3Policy):
    """SB3's TD3/DDPG policy on observation || goal, normalised by one shared running normaliser."""

    first_layer = "actor.mu.0"  # the actor's first Linear, which DMF fuses
    # How actor_output computes on the CPU: "torch" (the actor's modules, SB3's bits) or
    # "numpy" (dmfbench.rl.acting; equal up to float rounding, about half the cost). A run sets
    # it from its config's ``acting``.
    acting = "torch"
    _no_array_forward: tuple[nn.Module, ...] = ()  # an actor MLP without a forward on arrays

    def predict(self, observation: Any, state: Any = None, episode_start: Any = None,
                deterministic: bool = False) -> tuple[Any, Any]:
        """SB3's ``predict`` for a dict observation, without its per-call checks and copies
        (most of the cost: it runs at every env step and every evaluation step). The same
        actions, bit for bit (``tests/test_fast_paths.py``); anything else (a recurrent state,
        another observation type, an actor of another kind) goes to SB3's own."""
        raw = self.actor_output(observation) if state is None else None
        if raw is None:
            return super().predict(observation, state, episode_start, deterministic)
        actions, vectorized = raw
        assert isinstance(self.action_space, spaces.Box)
        actions = self.unscale_action(actions) if self.squash_output else \
            np.clip(actions, self.action_space.low, self.action_space.high)
        return (actions if vectorized else actions.squeeze(axis=0)), None

    def actor_output(self, observation: Any) -> tuple[np.ndarray, bool] | None:
        """What the actor outputs for ``observation`` (in ``[-1, 1]``, shape (n, action
        dims), float32) and whether the observation was a batch: the step of ``predict``
        before SB3 unscales the action. None for what only SB3's ``predict`` knows how to
        handle (not a dict of the policy's keys, or an actor or extractor of another kind)."""
        space, actor = self.observation_space, self.actor
        if not isinstance(observation, dict) or not isinstance(space, spaces.Dict) or \
                observation.keys() != space.spaces.keys() or \
                type(actor).forward is not Actor.forward or \
                not isinstance(actor.features_extractor, GoalObsExtractor):
            return None
        self.set_training_mode(False)
        first = next(iter(space.spaces))
        vectorized = np.ndim(observation[first]) > len(space[first].shape or ())
        # SB3's Actor.forward is mu(extract_features(obs)), whose preprocessing of a Box
        # observation is the float() cast GoalObsExtractor does itself: so build its input in
        # numpy (the same float32 rounding of the same values, concatenated in the same order)
        # and call the normaliser and mu directly (TD3's actor is deterministic either way).
        batch = {k: np.asarray(observation[k]).reshape((-1, *(space[k].shape or ())))
                 for k in GOAL_OBS_KEYS}
        inputs = flatten_goal_obs(batch).astype(np.float32, copy=False)
        normalizer = actor.features_extractor.normalizer
        shape = (-1, *(self.action_space.shape or ()))
        with torch.no_grad():
            # SB3's ``self.device`` walks every module; the normaliser lives with the weights.
            device = self.obs_normalizer.mean.device
            if self.acting == "numpy" and device.type == "cpu" and \
                    self._no_array_forward != (actor.mu,):
                try:
                    features = inputs if normalizer is None else acting.run(normalizer, inputs)
                    return acting.run(actor.mu, features).reshape(shape), vectorized
                except acting.NoArrayForward:
                    # Remembered (in a tuple: an attribute that is a module would become a
                    # submodule): this MLP acts through its modules from now on.
                    self._no_array_forward = (actor.mu,)
            features = torch.as_tensor(inputs, device=device)
            if normalizer is not None:
                # forward, not __call__: as _run_mlp does for the layers (no hooks to run).
                features = normalizer.forward(features)
            actions = _run_mlp(actor.mu, features)
        return actions.cpu().numpy().reshape(shape), vectorized


def _run_mlp(mlp: nn.Module, x: torch.Tensor) -> torch.Tensor:
    """``mlp(x)`` for a Sequential of Linear, ReLU and Tanh layers, calling the same kernels
    without ``nn.Module.__call__`` (its hook checks cost more than these small products at one
    row: ~0.05 ms an env step), and reading each Linear's weights from its parameter table
    (``nn.Module.__getattr__``, which ``layer.weight`` runs, costs ~1 us a call); the same
    bits. Any other module (a parametrised Linear is another class) is called as usual."""
    if not isinstance(mlp, nn.Sequential):
        return mlp(x)
    for layer in mlp:
        kind = type(layer)
        if kind is nn.Linear:
            weights = layer._parameters
            weight = weights["weight"]
            assert weight is not None  # a Linear always has one; its bias may be None
            x = F.linear(x, weight, weights["bias"])
        elif kind is nn.ReLU:
            x = torch.relu(x)
        elif kind is nn.Tanh:
            x = torch.tanh(x)
        else:
            x = layer(x)
    return x


class GoalSACPolicy(GoalPolicy, SACPolicy):
    """SB3's SAC policy on observation || goal, normalised by one shared running normaliser."""

    first_layer = "actor.latent_pi.0"  # the actor's first Linear, which DMF fuses


__all__ = ["GoalPolicy", "GoalSACPolicy", "GoalTD3Policy"]
