"""DDPG with the OpenAI HER recipe's extras, on top of SB3's DDPG (same networks, buffer, losses).

Each extra is a named option (see :class:`dmfbench.rl.config.TrainConfig`) so its effect can be
measured and switched off:

* ``random_eps``: share of exploration steps that take a uniformly random action instead of
  policy + Gaussian noise (OpenAI: 0.3);
* ``action_l2``: weight of the penalty on the squared (tanh-scaled) actor output in the actor loss
  (OpenAI: 1.0);
* ``clip_return``: clip critic targets to [-1 / (1 - gamma), 0], the range of returns of rewards in
  [-1, 0] (OpenAI: True);
* ``target_update``: ``"cycle"`` updates the target networks once per training cycle, after all of
  its gradient steps, as OpenAI does; ``"step"`` after every gradient step, as SB3 does.
"""

from __future__ import annotations

from collections.abc import Iterator
from dataclasses import dataclass
from typing import Any, cast

import numpy as np
import torch as th
import torch.nn.functional as F
from gymnasium import spaces
from stable_baselines3 import DDPG
from stable_baselines3.common.noise import ActionNoise
from stable_baselines3.common.type_aliases import DictReplayBufferSamples
from stable_baselines3.common.utils import polyak_update

from dmfbench.rl.buffers import HerBuffer, split_batches
from dmfbench.rl.compiled_update import CompiledUpdate
from dmfbench.rl.config import TARGET_UPDATES
from dmfbench.rl.errors import TrainingDiverged


class HerDDPG(DDPG):
    """SB3 DDPG plus random-action exploration, action penalty, return clipping, cycle updates."""

    def __init__(self, *args: Any, random_eps: float = 0.0, action_l2: float = 0.0,
                 clip_return: bool = False, target_update: str = "step", critic_warmup: int = 0,
                 **kwargs: Any) -> None:
        if target_update not in TARGET_UPDATES:
            raise ValueError(f"target_update {target_update!r}; valid: {', '.join(TARGET_UPDATES)}")
        self.random_eps = float(random_eps)
        self.action_l2 = float(action_l2)
        self.clip_return = bool(clip_return)
        self.target_update = target_update
        self.critic_warmup = int(critic_warmup)
        # Set by use_compiled_update: the same update as one compiled graph (learner=compiled).
        self.compiled_update: Any = None
        # Set by use_jax_update: a cycle's updates as one JAX scan (learner=jax).
        self.jax_update: Any = None
        super().__init__(*args, **kwargs)

    def use_compiled_update(self) -> None:
        """Run every later update as one ``torch.compile`` graph on the same tensors
        (:mod:`dmfbench.rl.compiled_update`); the eager path stays the reference."""

        self.compiled_update = CompiledUpdate(self)

    def use_jax_update(self) -> None:
        """Run every later cycle's updates as one JAX ``lax.scan`` on copies of the same
        tensors, written back after each cycle (:mod:`dmfbench.rl.jax_update`)."""
        from dmfbench.rl.jax_update import JaxCycleUpdate  # jax is an optional extra

        self.jax_update = JaxCycleUpdate(self)

    def _sample_action(self, learning_starts: int, action_noise: ActionNoise | None = None,
                       n_envs: int = 1) -> tuple[np.ndarray, np.ndarray]:
        explored = self._explore(action_noise) if self.num_timesteps >= learning_starts \
            else None
        if explored is None:
            explored = super()._sample_action(learning_starts, action_noise, n_envs)
        action, buffer_action = explored
        if self.random_eps > 0 and self.num_timesteps >= learning_starts:
            # One draw per env decides; the uniform action replaces policy + noise entirely.
            take_random = self._explore_rng.uniform(size=n_envs) < self.random_eps
            if take_random.any():
                uniform = self._explore_rng.uniform(-1.0, 1.0, size=buffer_action.shape)
                buffer_action = np.where(take_random[:, None], uniform, buffer_action)
                action = self.policy.unscale_action(buffer_action)
        return action, buffer_action

    def _explore(self, action_noise: ActionNoise | None) -> tuple[np.ndarray, np.ndarray] | None:
        """SB3's ``_sample_action`` past the warm-up, for a policy with a fast ``actor_output``:
        the actor's output unscaled to the action space (as ``predict`` returns it), scaled
        back, the noise added and clipped, and unscaled again, as SB3 does, by the same numpy
        operations on the same bounds (the same bits: ``tests/test_fast_paths.py``), without
        the calls, checks and copies around them (~0.1 ms an env step). None where SB3's own
        applies (gSDE, a discrete or unsquashed action space, another policy)."""
        space, policy = self.action_space, self.policy
        output = getattr(policy, "actor_output", None)
        if self.use_sde or not isinstance(space, spaces.Box) or not policy.squash_output or \
                output is None:
            return None
        raw = output(self._last_obs)
        if raw is None:
            return None
        actions, vectorized = raw
        low, high = space.low, space.high
        unscaled = low + (0.5 * (actions + 1.0) * (high - low))  # SB3's unscale_action
        if not vectorized:
            unscaled = unscaled.squeeze(axis=0)
        scaled = 2.0 * ((unscaled - low) / (high - low)) - 1.0  # SB3's scale_action
        if action_noise is not None:
            scaled = np.clip(scaled + action_noise(), -1, 1)
        return low + (0.5 * (scaled + 1.0) * (high - low)), scaled

    def _store_transition(self, replay_buffer: Any, buffer_action: np.ndarray,
                          new_obs: Any, reward: np.ndarray, dones: np.ndarray,
                          infos: list[dict[str, Any]]) -> None:
        """SB3's ``_store_transition`` for a dict observation of arrays without a VecNormalize,
        with a copy of each array in place of its ``deepcopy`` of the dict (which walks the
        arrays' attributes: ~0.1 ms an env step); the same values stored
        (``tests/test_fast_paths.py``). Anything else goes to SB3's own."""
        if self._vec_normalize_env is not None or not isinstance(new_obs, dict) or \
                not all(isinstance(v, np.ndarray) for v in new_obs.values()):
            super()._store_transition(replay_buffer, buffer_action, new_obs, reward, dones, infos)
            return
        self._last_original_obs = self._last_obs
        next_obs = {key: value.copy() for key, value in new_obs.items()}
        # As in SB3: the VecEnv has reset a finished env, so its terminal observation is the
        # transition's next one.
        for i, done in enumerate(dones):
            terminal = infos[i].get("terminal_observation") if done else None
            if terminal is not None:
                for key in next_obs:
                    next_obs[key][i] = terminal[key]
        replay_buffer.add(self._last_original_obs, next_obs, buffer_action, reward, dones, infos)
        self._last_obs = new_obs

    def set_random_seed(self, seed: int | None = None) -> None:
        """Seed SB3's generators and the random-action draw."""
        super().set_random_seed(seed)
        self._explore_rng = np.random.default_rng(None if seed is None else seed + 7919)

    def _setup_model(self) -> None:
        if not hasattr(self, "_explore_rng"):
            self._explore_rng = np.random.default_rng(self.seed)
        super()._setup_model()
        # gradient_step reuses each batch's features across the actor, critic and targets, which
        # is only exact when no extractor has trainable parameters: check once, not per update.
        for module in (self.actor, self.actor_target, self.critic, self.critic_target):
            if any(True for _ in module.features_extractor.parameters()):
                raise ValueError("HerDDPG needs parameter-free features extractors")

    def train(self, gradient_steps: int, batch_size: int = 100) -> None:
        """SB3's TD3/DDPG update with the action penalty, return clipping and cycle updates.

        Same computation as SB3's ``TD3.train`` (plus the recipe's extras), organised to do less
        work for identical numbers: each batch's observations go through the (parameter-free)
        features extractors once instead of five times, and the critic's weights are frozen
        during the actor's backward pass, so their gradients are never computed.
        """
        self.policy.set_training_mode(True)
        self._update_learning_rate([self.actor.optimizer, self.critic.optimizer])
        actor_losses, critic_losses = [], []
        if self.jax_update is not None and not self.holds_actor and \
                isinstance(self.replay_buffer, HerBuffer) and self._vec_normalize_env is None:
            self._jax_cycle(gradient_steps, batch_size)
            return
        for replay_data, features in self._cycle_batches(gradient_steps, batch_size):
            self._n_updates += 1
            critic_loss, actor_loss = self.gradient_step(replay_data, features)
            critic_losses.append(critic_loss)
            if actor_loss is not None:
                actor_losses.append(actor_loss)
            if self.target_update == "step" and (actor_loss is not None or self.holds_actor):
                self._update_targets()
        if self.target_update == "cycle":
            self._update_targets()
        self.logger.record("train/n_updates", self._n_updates, exclude="tensorboard")
        if actor_losses:
            self.logger.record("train/actor_loss", np.mean(actor_losses))
        self.logger.record("train/critic_loss", np.mean(critic_losses))

    def _jax_cycle(self, gradient_steps: int, batch_size: int) -> None:
        """The cycle's updates in one JAX scan on the cycle's batches (``learner=jax``; its
        targets update once, after the cycle, as ``target_update=cycle`` asks)."""
        assert isinstance(self.replay_buffer, HerBuffer)
        stacked = self.replay_buffer.sample_batches(batch_size, gradient_steps)
        critic_losses, actor_losses = self.jax_update(
            _BatchFeatures.of(self, stacked), stacked, gradient_steps)
        bad = np.flatnonzero(~np.isfinite(critic_losses))
        if bad.size:
            update = self._n_updates + int(bad[0]) + 1
            raise TrainingDiverged(f"critic loss is {critic_losses[bad[0]]} at env step "
                                   f"{self.num_timesteps} (update {update})")
        self._n_updates += gradient_steps
        self._update_targets()
        self.logger.record("train/n_updates", self._n_updates, exclude="tensorboard")
        self.logger.record("train/actor_loss", float(np.mean(actor_losses)))
        self.logger.record("train/critic_loss", float(np.mean(critic_losses)))

    def _cycle_batches(self, gradient_steps: int, batch_size: int
                       ) -> Iterator[tuple[DictReplayBufferSamples, _BatchFeatures | None]]:
        """The cycle's batches and their features, in update order.

        The updates never touch the buffer or ``np.random``, so the cycle's batches can be drawn
        before its first update: :meth:`HerBuffer.sample_batches` makes the very draws of
        ``gradient_steps`` successive ``sample`` calls and gathers them, and the (row-wise)
        features extractors run once on the stack; each update gets views of its rows. The
        same numbers as sampling before each update (``tests/test_buffers.py``), with one
        gather, one relabelled-reward call and four feature passes a cycle instead of one each
        an update."""
        buffer = self.replay_buffer
        if isinstance(buffer, HerBuffer) and self._vec_normalize_env is None:
            stacked = buffer.sample_batches(batch_size, gradient_steps)
            yield from zip(split_batches(stacked, gradient_steps),
                           _BatchFeatures.of(self, stacked).split(gradient_steps))
            return
        for _ in range(gradient_steps):  # another buffer: SB3's sample before each update
            # Goal-conditioned: the buffer is always a HER (dict) buffer.
            yield cast(DictReplayBufferSamples, buffer.sample(  # type: ignore[union-attr]
                batch_size, env=self._vec_normalize_env)), None

    @property
    def holds_actor(self) -> bool:
        """Whether the critic warm-up holds the actor now (``critic_warmup`` env steps)."""
        return self.num_timesteps < self.critic_warmup

    def gradient_step(self, replay_data: DictReplayBufferSamples,
                      features: _BatchFeatures | None = None) -> tuple[float, float | None]:
        """One critic step and (every ``policy_delay`` updates, after the critic warm-up) one
        actor step on a batch (its features computed here unless given).

        Returns the critic loss and the actor loss (None when the actor did not step).
        """
        if features is None:
            features = _BatchFeatures.of(self, replay_data)
        holds_actor = self.holds_actor
        if self.compiled_update is not None and not holds_actor:  # the warm-up runs eager
            critic_loss_t, actor_loss_t = self.compiled_update(features, replay_data)
            critic_value = critic_loss_t.item()
            if not np.isfinite(critic_value):
                raise TrainingDiverged(f"critic loss is {critic_value} at env step "
                                       f"{self.num_timesteps} (update {self._n_updates})")
            return critic_value, actor_loss_t.item()
        target_q = self._targets(replay_data, features)
        critic_input = th.cat([features.critic_obs, replay_data.actions], dim=1)
        current_q = [q_net(critic_input) for q_net in self.critic.q_networks]
        critic_loss = sum(F.mse_loss(q, target_q) for q in current_q)
        assert isinstance(critic_loss, th.Tensor)
        critic_value = critic_loss.item()
        if not np.isfinite(critic_value):
            raise TrainingDiverged(f"critic loss is {critic_value} at env step "
                                   f"{self.num_timesteps} (update {self._n_updates})")
        self.critic.optimizer.zero_grad()
        critic_loss.backward()
        self.critic.optimizer.step()
        if holds_actor or self._n_updates % self.policy_delay != 0:
            return critic_value, None
        # The actor loss needs gradients w.r.t. the actions only: freezing the critic's weights
        # skips computing their gradients (which SB3 computes and then discards).
        critic_params = [p for p in self.critic.parameters() if p.requires_grad]
        for p in critic_params:
            p.requires_grad_(False)
        pi = self.actor.mu(features.actor_obs)
        actor_loss = -self.critic.q_networks[0](th.cat([features.critic_obs, pi], dim=1)).mean()
        if self.action_l2 > 0:
            actor_loss = actor_loss + self.action_l2 * pi.pow(2).mean()
        self.actor.optimizer.zero_grad()
        actor_loss.backward()
        self.actor.optimizer.step()
        for p in critic_params:
            p.requires_grad_(True)
        return critic_value, actor_loss.item()

    def critic_targets(self, replay_data: DictReplayBufferSamples) -> th.Tensor:
        """Bellman targets r + gamma * Q'(s', pi'(s')), clipped to [-1/(1-gamma), 0] if asked."""
        return self._targets(replay_data, _BatchFeatures.of(self, replay_data))

    @th.no_grad()
    def _targets(self, replay_data: DictReplayBufferSamples, features: _BatchFeatures) -> th.Tensor:
        next_actions = self.actor_target.mu(features.actor_next)
        if self.target_noise_clip > 0:  # TD3's target smoothing; DDPG's clip is 0 (no noise)
            noise = replay_data.actions.clone().data.normal_(0, self.target_policy_noise)
            noise = noise.clamp(-self.target_noise_clip, self.target_noise_clip)
            next_actions = (next_actions + noise).clamp(-1, 1)
        else:
            next_actions = next_actions.clamp(-1, 1)
        target_input = th.cat([features.critic_next, next_actions], dim=1)
        next_q = th.cat([q_net(target_input) for q_net in self.critic_target.q_networks], dim=1)
        next_q, _ = th.min(next_q, dim=1, keepdim=True)
        target_q = replay_data.rewards + (1 - replay_data.dones) * self.gamma * next_q
        if self.clip_return:
            target_q = target_q.clamp(-1.0 / (1.0 - self.gamma), 0.0)
        return target_q

    def _update_targets(self) -> None:
        polyak_update(self.critic.parameters(), self.critic_target.parameters(), self.tau)
        polyak_update(self.actor.parameters(), self.actor_target.parameters(), self.tau)
        polyak_update(self.critic_batch_norm_stats, self.critic_batch_norm_stats_target, 1.0)
        polyak_update(self.actor_batch_norm_stats, self.actor_batch_norm_stats_target, 1.0)


@dataclass(frozen=True)
class _BatchFeatures:
    """The features of one batch for the actor, critic and their targets, each computed once.

    The features extractors hold no trainable parameters (normalisation and concatenation), so
    their outputs do not change during an update; extractors that compute the same function (the
    same class and normaliser) share one result.
    """

    critic_obs: th.Tensor
    actor_obs: th.Tensor
    critic_next: th.Tensor
    actor_next: th.Tensor

    @classmethod
    def of(cls, model: HerDDPG, replay_data: DictReplayBufferSamples) -> _BatchFeatures:
        """The features of ``replay_data`` as ``model``'s four networks see them."""
        cache: dict[Any, th.Tensor] = {}

        def features(module: Any, obs: Any) -> th.Tensor:
            extractor = module.features_extractor
            key = (type(extractor), id(getattr(extractor, "normalizer", extractor)), id(obs))
            if key not in cache:
                with th.no_grad():
                    cache[key] = module.extract_features(obs, extractor)
            return cache[key]

        return cls(features(model.critic, replay_data.observations),
                   features(model.actor, replay_data.observations),
                   features(model.critic_target, replay_data.next_observations),
                   features(model.actor_target, replay_data.next_observations))

    def split(self, n: int) -> list[_BatchFeatures]:
        """The features of ``n`` equal stacked batches, each as views of its rows (the
        extractors are row-wise: a row's features do not depend on the rows beside it)."""
        parts = [th.chunk(t, n) for t in (self.critic_obs, self.actor_obs, self.critic_next,
                                          self.actor_next)]
        return [_BatchFeatures(*row) for row in zip(*parts)]
