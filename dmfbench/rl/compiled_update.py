"""The DDPG update of :meth:`dmfbench.rl.ddpg.HerDDPG.gradient_step` as one function of tensors,
compiled whole with ``torch.compile``: the critic's step (Bellman targets, loss, gradients, Adam)
and then the actor's (through the updated critic), in one graph, so that the elementwise work
(ReLU and its gradient, the loss, Adam) fuses into a few loops around the GEMMs and no Python
runs between them.

It computes what the eager update computes, in the same order, on the same tensors: the
modules' parameters and the optimisers' Adam state (``exp_avg``, ``exp_avg_sq``, ``step``) are
updated in place, so a snapshot, a resume or a later eager update sees exactly the state the
eager path would hold, up to float rounding (inductor's fused loops may round differently;
``tests/test_compiled_update.py`` bounds the difference).
"""

from __future__ import annotations

import math
from collections.abc import Callable
from typing import Any

import torch
import torch.nn.functional as F
from torch import nn
from torch.func import functional_call, grad_and_value

from dmfbench.rl.adam_state import adam_states, check_plain_adam


def _adam_(params: dict[str, torch.Tensor], grads: dict[str, torch.Tensor],
           exp_avg: dict[str, torch.Tensor], exp_avg_sq: dict[str, torch.Tensor],
           step_size: torch.Tensor, bias2_sqrt: torch.Tensor, beta1: float, beta2: float,
           eps: float) -> None:
    """torch.optim.Adam's single-tensor step (no weight decay, amsgrad or maximize), in place."""
    for name, p in params.items():
        g = grads[name]
        exp_avg[name].lerp_(g, 1 - beta1)
        exp_avg_sq[name].mul_(beta2).addcmul_(g, g, value=1 - beta2)
        denom = (exp_avg_sq[name].sqrt() / bias2_sqrt).add_(eps)
        p.addcmul_(exp_avg[name] / denom, step_size, value=-1)


class CompiledUpdate:
    """``HerDDPG``'s critic-then-actor update for DDPG (one Q-network, no target smoothing, the
    actor every update), run as one compiled graph on the model's own tensors."""

    def __init__(self, model: Any, compile: bool = True) -> None:
        if len(model.critic.q_networks) != 1 or model.target_noise_clip > 0 or \
                model.policy_delay != 1:
            raise ValueError("learner=compiled runs DDPG (one critic, no target noise, the actor "
                             "every update); use learner=eager for TD3 and SAC")
        self.model = model
        self.actor, self.critic = model.actor.mu, model.critic.q_networks[0]
        self.actor_target = model.actor_target.mu
        self.critic_target = model.critic_target.q_networks[0]
        self.optimizers = (model.critic.optimizer, model.actor.optimizer)
        check_plain_adam(self.optimizers, "compiled")
        self.step_fn: Callable[..., tuple[torch.Tensor, torch.Tensor]] = (
            torch.compile(self._update, dynamic=False, fullgraph=True) if compile else self._update)

    # -- the state the graph reads and writes, as dicts of detached views -----------------------

    @staticmethod
    def _trainable(module: nn.Module) -> dict[str, torch.Tensor]:
        return {n: p.detach() for n, p in module.named_parameters() if p.requires_grad}

    @staticmethod
    def _fixed(module: nn.Module) -> dict[str, torch.Tensor]:
        """Buffers and frozen parameters: read, never written."""
        fixed = {n: b for n, b in module.named_buffers()}
        fixed.update({n: p.detach() for n, p in module.named_parameters() if not p.requires_grad})
        return fixed

    def _adam_state(self, optimizer: torch.optim.Optimizer, module: nn.Module
                    ) -> tuple[dict[str, torch.Tensor], dict[str, torch.Tensor], list[Any]]:
        """The optimiser's state of ``module``'s trainable parameters, by name."""
        named = [(n, p) for n, p in module.named_parameters() if p.requires_grad]
        states = adam_states(optimizer, [p for _, p in named])
        exp_avg = {n: s["exp_avg"] for (n, _), s in zip(named, states)}
        exp_avg_sq = {n: s["exp_avg_sq"] for (n, _), s in zip(named, states)}
        return exp_avg, exp_avg_sq, states

    @staticmethod
    def _scalars(optimizer: torch.optim.Optimizer, states: list[Any]
                 ) -> tuple[torch.Tensor, torch.Tensor, float, float, float]:
        """Advance the step counters and give this step's Adam scalars, computed in double as
        torch's Adam does (a tensor each, so the graph is not recompiled as they change)."""
        group = optimizer.param_groups[0]
        beta1, beta2 = group["betas"]
        # One kernel launch for every counter (adding 1.0 to each, as torch's Adam does).
        torch._foreach_add_([state["step"] for state in states], 1)
        step = float(states[0]["step"])
        step_size = group["lr"] / (1 - beta1 ** step)
        bias2_sqrt = math.sqrt(1 - beta2 ** step)
        return (torch.tensor(step_size, dtype=torch.float32),
                torch.tensor(bias2_sqrt, dtype=torch.float32), beta1, beta2, group["eps"])

    # -- the update ----------------------------------------------------------------------------

    def _views(self) -> tuple[Any, ...]:
        """The graph's tensor arguments. Built once and reused: parameters are views that a
        ``load_state_dict`` fills in place; only the optimisers' state tensors are replaced by a
        resume, which :meth:`__call__` notices."""
        critic_opt, actor_opt = self.optimizers
        c_avg, c_avg_sq, c_states = self._adam_state(critic_opt, self.critic)
        a_avg, a_avg_sq, a_states = self._adam_state(actor_opt, self.actor)
        return (self._trainable(self.critic), self._fixed(self.critic),
                self._trainable(self.actor), self._fixed(self.actor),
                {**self._trainable(self.actor_target), **self._fixed(self.actor_target)},
                {**self._trainable(self.critic_target), **self._fixed(self.critic_target)},
                c_avg, c_avg_sq, a_avg, a_avg_sq), (c_states, a_states)

    def _current_views(self) -> tuple[Any, ...]:
        cached = getattr(self, "_cache", None)
        if cached is not None:
            (_, states), first = cached
            # A resume loads new state tensors into the optimisers: then build anew.
            if all(opt.state.get(p, {}).get("exp_avg") is s[0]["exp_avg"]
                   for opt, p, s in zip(self.optimizers, first, states)):
                return cached[0]
        views = self._views()
        firsts = tuple(next(p for p in module.parameters() if p.requires_grad)
                       for module in (self.critic, self.actor))
        self._cache = (views, firsts)
        return views

    def __call__(self, features: Any, replay_data: Any) -> tuple[torch.Tensor, torch.Tensor]:
        """One update on a batch (its features as ``HerDDPG`` computes them); returns the critic
        and the actor loss as 0-d tensors."""
        m = self.model
        critic_opt, actor_opt = self.optimizers
        tensors, (c_states, a_states) = self._current_views()
        c_scalars = self._scalars(critic_opt, c_states)
        a_scalars = self._scalars(actor_opt, a_states)
        return self.step_fn(
            *tensors, c_scalars[:2], a_scalars[:2],
            features.critic_obs, features.actor_obs, features.critic_next, features.actor_next,
            replay_data.actions, replay_data.rewards, replay_data.dones,
            float(m.gamma), bool(m.clip_return), float(m.action_l2), c_scalars[2:], a_scalars[2:])

    def _update(self, c_params: dict[str, torch.Tensor], c_fixed: dict[str, torch.Tensor],
                a_params: dict[str, torch.Tensor], a_fixed: dict[str, torch.Tensor],
                a_target: dict[str, torch.Tensor], c_target: dict[str, torch.Tensor],
                c_avg: dict[str, torch.Tensor], c_avg_sq: dict[str, torch.Tensor],
                a_avg: dict[str, torch.Tensor], a_avg_sq: dict[str, torch.Tensor],
                c_adam: tuple[torch.Tensor, torch.Tensor], a_adam: tuple[torch.Tensor, torch.Tensor],
                critic_obs: torch.Tensor, actor_obs: torch.Tensor, critic_next: torch.Tensor,
                actor_next: torch.Tensor, actions: torch.Tensor, rewards: torch.Tensor,
                dones: torch.Tensor, gamma: float, clip_return: bool, action_l2: float,
                c_betas: tuple[float, float, float], a_betas: tuple[float, float, float]
                ) -> tuple[torch.Tensor, torch.Tensor]:
        # Bellman targets from the target networks (no gradients flow here).
        next_actions = functional_call(self.actor_target, a_target, (actor_next,)).clamp(-1, 1)
        next_q = functional_call(self.critic_target, c_target,
                                 (torch.cat([critic_next, next_actions], dim=1),))
        target_q = rewards + (1 - dones) * gamma * next_q
        if clip_return:
            target_q = target_q.clamp(-1.0 / (1.0 - gamma), 0.0)
        target_q = target_q.detach()
        critic_input = torch.cat([critic_obs, actions], dim=1)

        def critic_loss(params: dict[str, torch.Tensor]) -> torch.Tensor:
            q = functional_call(self.critic, {**params, **c_fixed}, (critic_input,))
            return F.mse_loss(q, target_q)

        c_grads, c_loss = grad_and_value(critic_loss)(c_params)
        _adam_(c_params, c_grads, c_avg, c_avg_sq, *c_adam, *c_betas)

        def actor_loss(params: dict[str, torch.Tensor]) -> torch.Tensor:
            pi = functional_call(self.actor, {**params, **a_fixed}, (actor_obs,))
            q = functional_call(self.critic, {**c_params, **c_fixed},
                                (torch.cat([critic_obs, pi], dim=1),))
            loss = -q.mean()
            if action_l2 > 0:
                loss = loss + action_l2 * pi.pow(2).mean()
            return loss

        a_grads, a_loss = grad_and_value(actor_loss)(a_params)
        _adam_(a_params, a_grads, a_avg, a_avg_sq, *a_adam, *a_betas)
        return c_loss, a_loss
