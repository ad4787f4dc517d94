"""A training cycle of DDPG updates in JAX (``learner=jax``): the cycle's batches, drawn at
once, go through one jitted ``lax.scan`` of :meth:`dmfbench.rl.ddpg.HerDDPG.gradient_step`'s
update (Bellman targets from the target networks, the critic's loss, gradients and Adam step,
then the actor's loss through the updated critic, its gradients and Adam step), so a cycle is
one XLA program and no Python runs between its updates.

The torch modules and optimisers stay the state of record: each cycle reads their parameters
and Adam moments, and writes the new values back into the same tensors (and advances the
optimisers' step counters), so acting, snapshots, resumes and an eager update after a cycle
see what the eager path would hold, up to float rounding (``tests/test_jax_update.py`` bounds
the difference). Only DDPG with its target networks updated once a cycle (``target_update =
"cycle"``) can run this way: then the targets are constant inside a cycle.

The networks must be plain MLPs (``Linear``, ``ReLU`` and a final ``Tanh`` for the actor), as
every method but DMF's builds them; DMF keeps the torch learners.
"""

from __future__ import annotations

import math
import os
from collections.abc import Callable, Sequence
from typing import Any

import numpy as np
import torch
from torch import nn

Layers = list[tuple[Any, Any]]  # an MLP's (weight, bias) pairs, torch's (out, in) layout

# XLA's CPU backend runs Eigen's thread pool unless told otherwise; a run owns one core.
_XLA_ONE_THREAD = "--xla_cpu_multi_thread_eigen=false intra_op_parallelism_threads=1"


def _import_jax() -> Any:
    if torch.get_num_threads() == 1:
        os.environ.setdefault("XLA_FLAGS", _XLA_ONE_THREAD)
    import jax

    jax.config.update("jax_enable_x64", False)
    return jax


def _mlp_layers(module: nn.Module, what: str, last: type[nn.Module] | None) -> list[nn.Linear]:
    """The Linear layers of ``Linear (ReLU Linear)* [last]``, or a ValueError naming ``what``."""
    children = list(module.children()) if isinstance(module, nn.Sequential) else [module]
    if last is not None and children and isinstance(children[-1], last):
        children = children[:-1]
    linears = children[0::2]
    ok = (bool(children) and len(children) % 2 == 1
          and all(isinstance(m, nn.Linear) for m in linears)
          and all(isinstance(m, nn.ReLU) for m in children[1::2]))
    if not ok or any(not p.requires_grad for p in module.parameters()) or \
            any(True for _ in module.buffers()):
        raise ValueError(f"learner=jax runs plain MLPs (Linear, ReLU{', Tanh' if last else ''}); "
                         f"this {what} is {type(module).__name__}: use learner=compiled or eager")
    return [m for m in linears if isinstance(m, nn.Linear)]


class JaxCycleUpdate:
    """``HerDDPG``'s critic-then-actor updates of one training cycle as one ``lax.scan``."""

    def __init__(self, model: Any) -> None:
        if len(model.critic.q_networks) != 1 or model.target_noise_clip > 0 or \
                model.policy_delay != 1 or model.target_update != "cycle":
            raise ValueError("learner=jax runs DDPG (one critic, no target noise, the actor every "
                             "update) with target_update=cycle; use learner=compiled or eager")
        self.jax = _import_jax()
        self.model = model
        self.actor = _mlp_layers(model.actor.mu, "actor", nn.Tanh)
        self.critic = _mlp_layers(model.critic.q_networks[0], "critic", None)
        self.actor_target = _mlp_layers(model.actor_target.mu, "actor", nn.Tanh)
        self.critic_target = _mlp_layers(model.critic_target.q_networks[0], "critic", None)
        self.optimizers = (model.critic.optimizer, model.actor.optimizer)
        for optimizer in self.optimizers:
            group = optimizer.param_groups[0]
            if group.get("weight_decay", 0) or group.get("amsgrad") or group.get("maximize") or \
                    len(optimizer.param_groups) != 1:
                raise ValueError("learner=jax implements plain Adam; use learner=eager")
        self._cycle = self.jax.jit(self._make_cycle(
            float(model.gamma), bool(model.clip_return), float(model.action_l2),
            self._betas(self.optimizers[0]), self._betas(self.optimizers[1])))

    @staticmethod
    def _betas(optimizer: torch.optim.Optimizer) -> tuple[float, float, float]:
        group = optimizer.param_groups[0]
        return float(group["betas"][0]), float(group["betas"][1]), float(group["eps"])

    # -- torch <-> JAX ---------------------------------------------------------------------------

    @staticmethod
    def _params(layers: Sequence[nn.Linear]) -> list[torch.Tensor]:
        return [t for layer in layers for t in (layer.weight, layer.bias)]

    def _adam_state(self, optimizer: torch.optim.Optimizer, params: list[torch.Tensor]
                    ) -> list[dict[str, Any]]:
        """The optimiser's state of ``params``, created as torch's Adam creates it on its first
        step when it does not exist yet."""
        states = []
        for p in params:
            state = optimizer.state[p]
            if not state:
                state["step"] = torch.tensor(0.0)
                state["exp_avg"] = torch.zeros_like(p, memory_format=torch.preserve_format)
                state["exp_avg_sq"] = torch.zeros_like(p, memory_format=torch.preserve_format)
            states.append(state)
        return states

    @staticmethod
    def _schedule(optimizer: torch.optim.Optimizer, states: list[dict[str, Any]], n: int
                  ) -> tuple[np.ndarray, np.ndarray]:
        """The next ``n`` steps' Adam scalars (step size, sqrt of the second bias correction),
        computed in double as torch's Adam does; the step counters advance by ``n``."""
        group = optimizer.param_groups[0]
        beta1, beta2 = group["betas"]
        first = float(states[0]["step"]) + 1
        steps = [first + i for i in range(n)]
        step_size = np.array([group["lr"] / (1 - beta1 ** s) for s in steps], dtype=np.float32)
        bias2_sqrt = np.array([math.sqrt(1 - beta2 ** s) for s in steps], dtype=np.float32)
        for state in states:
            state["step"].add_(n)
        return step_size, bias2_sqrt

    @staticmethod
    def _pairs(tensors: Sequence[torch.Tensor]) -> Layers:
        arrays = [t.detach().numpy() for t in tensors]
        return list(zip(arrays[0::2], arrays[1::2]))

    @staticmethod
    def _write(tensors: Sequence[torch.Tensor], layers: Layers) -> None:
        flat = [a for pair in layers for a in pair]
        with torch.no_grad():
            for t, a in zip(tensors, flat):
                t.detach().numpy()[...] = np.asarray(a)

    def __call__(self, features: Any, replay_data: Any, n: int) -> tuple[np.ndarray, np.ndarray]:
        """Run ``n`` updates on ``n`` stacked batches (their features as ``HerDDPG`` computes
        them); returns each update's critic and actor loss."""
        (critic_opt, actor_opt) = self.optimizers
        c_params, a_params = self._params(self.critic), self._params(self.actor)
        c_states = self._adam_state(critic_opt, c_params)
        a_states = self._adam_state(actor_opt, a_params)
        c_sched = self._schedule(critic_opt, c_states, n)
        a_sched = self._schedule(actor_opt, a_states, n)

        def moments(states: list[dict[str, Any]]) -> tuple[Layers, Layers]:
            return (self._pairs([s["exp_avg"] for s in states]),
                    self._pairs([s["exp_avg_sq"] for s in states]))

        def batches(t: torch.Tensor) -> np.ndarray:
            a = t.detach().numpy()
            return a.reshape(n, a.shape[0] // n, *a.shape[1:])

        c_m, c_v = moments(c_states)
        a_m, a_v = moments(a_states)
        state = (self._pairs(c_params), c_m, c_v, self._pairs(a_params), a_m, a_v)
        xs = (*c_sched, *a_sched, *(batches(t) for t in (
            features.critic_obs, features.actor_obs, features.critic_next, features.actor_next,
            replay_data.actions, replay_data.rewards, replay_data.dones)))
        targets = (self._pairs(self._params(self.actor_target)),
                   self._pairs(self._params(self.critic_target)))
        (c_new, c_m, c_v, a_new, a_m, a_v), (c_loss, a_loss) = self._cycle(state, targets, xs)
        self._write(c_params, c_new)
        self._write(a_params, a_new)
        self._write([s["exp_avg"] for s in c_states], c_m)
        self._write([s["exp_avg_sq"] for s in c_states], c_v)
        self._write([s["exp_avg"] for s in a_states], a_m)
        self._write([s["exp_avg_sq"] for s in a_states], a_v)
        return np.asarray(c_loss), np.asarray(a_loss)

    # -- the cycle -------------------------------------------------------------------------------

    def _make_cycle(self, gamma: float, clip_return: bool, action_l2: float,
                    c_betas: tuple[float, float, float], a_betas: tuple[float, float, float]
                    ) -> Callable[..., Any]:
        jax = self.jax
        jnp = jax.numpy

        def mlp(layers: Layers, x: Any, tanh: bool) -> Any:
            for i, (w, b) in enumerate(layers):
                x = x @ w.T + b
                if i < len(layers) - 1:
                    x = jax.nn.relu(x)
            return jnp.tanh(x) if tanh else x

        def adam(params: Layers, grads: Layers, m: Layers, v: Layers, step_size: Any,
                 bias2_sqrt: Any, betas: tuple[float, float, float]) -> tuple[Any, Any, Any]:
            # torch.optim.Adam's step (no weight decay, amsgrad or maximize), op for op.
            beta1, beta2, eps = betas
            m = jax.tree.map(lambda m_, g: m_ + (1 - beta1) * (g - m_), m, grads)
            v = jax.tree.map(lambda v_, g: v_ * beta2 + (1 - beta2) * g * g, v, grads)
            params = jax.tree.map(
                lambda p, m_, v_: p - step_size * (m_ / (jnp.sqrt(v_) / bias2_sqrt + eps)),
                params, m, v)
            return params, m, v

        def cycle(state: Any, targets: Any, xs: Any) -> Any:
            a_target, c_target = targets

            def update(carry: Any, x: Any) -> Any:
                critic, c_m, c_v, actor, a_m, a_v = carry
                (c_step, c_b2, a_step, a_b2, critic_obs, actor_obs, critic_next, actor_next,
                 actions, rewards, dones) = x
                next_actions = jnp.clip(mlp(a_target, actor_next, True), -1, 1)
                next_q = mlp(c_target, jnp.concatenate([critic_next, next_actions], 1), False)
                target_q = rewards + (1 - dones) * gamma * next_q
                if clip_return:
                    target_q = jnp.clip(target_q, -1.0 / (1.0 - gamma), 0.0)
                critic_input = jnp.concatenate([critic_obs, actions], 1)

                def critic_loss(params: Layers) -> Any:
                    return jnp.mean((mlp(params, critic_input, False) - target_q) ** 2)

                c_loss, c_grads = jax.value_and_grad(critic_loss)(critic)
                critic, c_m, c_v = adam(critic, c_grads, c_m, c_v, c_step, c_b2, c_betas)

                def actor_loss(params: Layers) -> Any:
                    pi = mlp(params, actor_obs, True)
                    q = mlp(critic, jnp.concatenate([critic_obs, pi], 1), False)
                    loss = -jnp.mean(q)
                    if action_l2 > 0:
                        loss = loss + action_l2 * jnp.mean(pi ** 2)
                    return loss

                a_loss, a_grads = jax.value_and_grad(actor_loss)(actor)
                actor, a_m, a_v = adam(actor, a_grads, a_m, a_v, a_step, a_b2, a_betas)
                return (critic, c_m, c_v, actor, a_m, a_v), (c_loss, a_loss)

            return jax.lax.scan(update, state, xs)

        return cycle
