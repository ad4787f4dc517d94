"""A training cycle of DDPG updates in JAX (``learner=jax``): the cycle's batches, drawn at
once, go through one jitted ``lax.scan`` of :meth:`dmfbench.rl.ddpg.HerDDPG.gradient_step`'s
update (Bellman targets from the target networks, the critic's loss, gradients and Adam step,
then the actor's loss through the updated critic, its gradients and Adam step), so a cycle is
one XLA program and no Python runs between its updates.

The torch modules and optimisers stay the state of record: each cycle reads their parameters,
buffers and Adam moments, and writes the new parameters and moments back into the same
tensors (and advances the optimisers' step counters), so acting, snapshots, resumes and an
eager update after a cycle see what the eager path would hold, up to float rounding
(``tests/test_jax_update.py`` bounds the difference). Only DDPG with its target networks
updated once a cycle (``target_update = "cycle"``) runs this way: then the targets are
constant inside a cycle.

The networks are translated module by module (:class:`_Translation`): ``Linear``, ``ReLU``,
``Tanh`` and ``Sequential`` (every MLP), and DMF's :class:`~dmfbench.rl.fusion.FusionLayer`
(its terms computed from :data:`~dmfbench.rl.fusion_terms.TERMS`, the one definition of them)
and :class:`~dmfbench.rl.fusion.NormalizedFusion`; any other module is refused, naming it.
Parameters that do not require gradients (frozen DMF branches) and buffers (normalisers) are
read as constants.
"""

from __future__ import annotations

import contextlib
import math
import os
from collections.abc import Callable, Sequence
from typing import Any

import numpy as np
import torch
from torch import nn

from dmfbench.rl.adam_state import adam_states, check_plain_adam
from dmfbench.rl.errors import LearnerUnsupported
from dmfbench.rl.fusion import FusionLayer, NormalizedFusion
from dmfbench.rl.fusion_terms import TERMS
from dmfbench.rl.normalize import RunningNormalizer

# XLA's CPU backend runs Eigen's thread pool unless told otherwise; a run owns one core.
_XLA_ONE_THREAD = "--xla_cpu_multi_thread_eigen=false"

# (trainable arrays, constant arrays, input) -> output
Apply = Callable[[Sequence[Any], Sequence[Any], Any], Any]


def import_jax() -> Any:
    """JAX, on one thread when the run has one torch thread (a grid gives each run a core).

    The flag above is not enough: XLA's CPU client sizes its thread pool from the CPUs the
    process may run on when the client starts, and has no setting for it (jax-ml/jax#1539).
    With a pool of two on two cores, each cycle's work is split over both, so a run beside
    another waits for whichever of its threads the other run delays (a cycle took 1.7x as long
    beside a grid's two runs, docs/PERFORMANCE.md). So the client starts while this thread
    may use one CPU, and then every thread of the process gets back the CPUs it had."""
    one_thread = torch.get_num_threads() == 1
    if one_thread:
        os.environ.setdefault("XLA_FLAGS", _XLA_ONE_THREAD)
    allowed = os.sched_getaffinity(0) if hasattr(os, "sched_getaffinity") else set()
    if not one_thread or len(allowed) < 2:
        import jax

        return jax
    os.sched_setaffinity(0, {min(allowed)})
    try:
        import jax

        jax.devices("cpu")  # starts the CPU client, and its pool, now
    finally:
        for task in os.listdir("/proc/self/task"):
            with contextlib.suppress(OSError):  # a thread that has exited since
                os.sched_setaffinity(int(task), allowed)
    return jax


class _TorchNames:
    """The torch calls :data:`TERMS` makes (``stack(h).sum(0)``, ``.prod(0)``, ``.amax(0)``,
    ``cat(h, dim=-1)``), in JAX: so the fusion's terms keep one definition."""

    def __init__(self, jnp: Any) -> None:
        self.jnp = jnp

    def stack(self, arrays: Sequence[Any]) -> Any:
        jnp, stacked = self.jnp, self.jnp.stack(list(arrays))

        class Stacked:
            def sum(self, axis: int) -> Any:
                return jnp.sum(stacked, axis)

            def prod(self, axis: int) -> Any:
                return jnp.prod(stacked, axis)

            def amax(self, axis: int) -> Any:
                return jnp.max(stacked, axis)

        return Stacked()

    def cat(self, arrays: Sequence[Any], dim: int) -> Any:
        return self.jnp.concatenate(list(arrays), axis=dim)


class _Translation:
    """A torch module as a JAX function of its trainable parameters (in ``trainable``'s order)
    and its other tensors (``constants``: frozen parameters and buffers). With
    ``train=False`` every tensor is a constant (the target networks)."""

    def __init__(self, jax: Any, module: nn.Module, what: str, train: bool = True) -> None:
        self.jax, self.jnp, self.what = jax, jax.numpy, what
        self.trainable: list[torch.Tensor] = (
            [p for p in module.parameters() if p.requires_grad] if train else [])
        self._index = {id(p): i for i, p in enumerate(self.trainable)}
        self.constants: list[torch.Tensor] = []
        self.apply: Apply = self._module(module)

    def _tensor(self, tensor: torch.Tensor) -> Callable[[Sequence[Any], Sequence[Any]], Any]:
        if id(tensor) in self._index:
            i = self._index[id(tensor)]
            return lambda params, consts: params[i]
        j = len(self.constants)
        self.constants.append(tensor)
        return lambda params, consts: consts[j]

    def _module(self, m: nn.Module) -> Apply:
        jax, jnp = self.jax, self.jnp
        if type(m) is nn.Sequential:
            parts = [self._module(child) for child in m]

            def sequential(params: Sequence[Any], consts: Sequence[Any], x: Any) -> Any:
                for part in parts:
                    x = part(params, consts, x)
                return x
            return sequential
        if type(m) is nn.Linear:
            weight = self._tensor(m.weight)
            if m.bias is None:
                return lambda p, c, x: x @ weight(p, c).T
            bias = self._tensor(m.bias)
            return lambda p, c, x: x @ weight(p, c).T + bias(p, c)
        if type(m) is nn.ReLU:
            return lambda p, c, x: jax.nn.relu(x)
        if type(m) is nn.Tanh:
            return lambda p, c, x: jnp.tanh(x)
        if type(m) is RunningNormalizer:
            if not m.enabled:
                return lambda p, c, x: x
            mean, std, clip = self._tensor(m.mean), self._tensor(m.std), m.clip
            return lambda p, c, x: jnp.clip((x - mean(p, c)) / std(p, c), -clip, clip)
        if type(m) is FusionLayer:
            return self._fusion(m)
        if type(m) is NormalizedFusion:
            norms = [self._module(n) for n in m.normalizers]
            fusion, width = self._fusion(m.fusion, branch_inputs=True), m.normalized

            def normalized(p: Sequence[Any], c: Sequence[Any], x: Any) -> Any:
                if x.shape[-1] == width:
                    return fusion(p, c, [norm(p, c, x) for norm in norms])
                obs, rest = x[..., :width], x[..., width:]
                return fusion(p, c, [jnp.concatenate([norm(p, c, obs), rest], -1)
                                     for norm in norms])
            return normalized
        raise LearnerUnsupported(f"learner=jax cannot run the {self.what}'s "
                                 f"{type(m).__name__}; use learner=compiled or eager")

    def _fusion(self, m: FusionLayer, branch_inputs: bool = False) -> Apply:
        """Eq. 2 as :meth:`FusionLayer.forward` computes it (``branch_inputs``: one input for
        each branch)."""
        jnp, names = self.jnp, _TorchNames(self.jnp)
        branches = [self._module(b) for b in m.branches]
        activation, fc = self._module(m.activation), self._module(m.fc)
        terms, layer_norm = [TERMS[t] for t in m.terms], m.term_norm == "layer"

        def fused(p: Sequence[Any], c: Sequence[Any], x: Any) -> Any:
            inputs = x if branch_inputs else [x] * len(branches)
            h = [activation(p, c, b(p, c, xi)) for b, xi in zip(branches, inputs)]
            blocks = [term(names, h, lambda z: fc(p, c, z)) for term in terms]
            if layer_norm:  # F.layer_norm without weights: eps 1e-5, biased variance
                blocks = [(b - b.mean(-1, keepdims=True))
                          / jnp.sqrt(b.var(-1, keepdims=True) + 1e-5) for b in blocks]
            return jnp.concatenate(blocks, -1)
        return fused


def _arrays(tensors: Sequence[torch.Tensor]) -> list[np.ndarray]:
    return [t.detach().numpy() for t in tensors]


def _write(tensors: Sequence[torch.Tensor], arrays: Sequence[Any]) -> None:
    with torch.no_grad():
        for t, a in zip(tensors, arrays):
            t.detach().numpy()[...] = np.asarray(a)


class JaxCycleUpdate:
    """``HerDDPG``'s critic-then-actor updates of one training cycle as one ``lax.scan``."""

    def __init__(self, model: Any) -> None:
        if len(model.critic.q_networks) != 1 or model.target_noise_clip > 0 or \
                model.policy_delay != 1 or model.target_update != "cycle":
            raise ValueError("learner=jax runs DDPG (one critic, no target noise, the actor every "
                             "update) with target_update=cycle; use learner=compiled or eager")
        if model.device.type != "cpu":
            raise ValueError("learner=jax runs on the CPU; use learner=auto on a GPU")
        self.jax = import_jax()
        self.model = model
        self.actor = _Translation(self.jax, model.actor.mu, "actor")
        self.critic = _Translation(self.jax, model.critic.q_networks[0], "critic")
        self.actor_target = _Translation(self.jax, model.actor_target.mu, "actor", train=False)
        self.critic_target = _Translation(self.jax, model.critic_target.q_networks[0],
                                          "critic", train=False)
        self.optimizers = (model.critic.optimizer, model.actor.optimizer)
        check_plain_adam(self.optimizers, "jax")
        self._cycle = self.jax.jit(self._make_cycle(
            float(model.gamma), bool(model.clip_return), float(model.action_l2),
            self._betas(self.optimizers[0]), self._betas(self.optimizers[1])))

    @staticmethod
    def _betas(optimizer: torch.optim.Optimizer) -> tuple[float, float, float]:
        group = optimizer.param_groups[0]
        return float(group["betas"][0]), float(group["betas"][1]), float(group["eps"])

    # -- the torch state ---------------------------------------------------------------------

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

    def __call__(self, features: Any, replay_data: Any, n: int) -> tuple[np.ndarray, np.ndarray]:
        """Run ``n`` updates on ``n`` stacked batches (their features as ``HerDDPG`` computes
        them); returns each update's critic and actor loss."""
        critic_opt, actor_opt = self.optimizers
        c_params, a_params = self.critic.trainable, self.actor.trainable
        c_states = adam_states(critic_opt, c_params)
        a_states = adam_states(actor_opt, a_params)
        schedules = (*self._schedule(critic_opt, c_states, n),
                     *self._schedule(actor_opt, a_states, n))

        def moments(states: list[dict[str, Any]]) -> tuple[list[np.ndarray], list[np.ndarray]]:
            return (_arrays([s["exp_avg"] for s in states]),
                    _arrays([s["exp_avg_sq"] for s in states]))

        def batches(t: torch.Tensor) -> np.ndarray:
            a = t.detach().numpy()
            return a.reshape(n, a.shape[0] // n, *a.shape[1:])

        state = (_arrays(c_params), *moments(c_states), _arrays(a_params), *moments(a_states))
        constants = tuple(_arrays(t.constants) for t in (self.critic, self.actor,
                                                          self.critic_target, self.actor_target))
        xs = (*schedules, *(batches(t) for t in (
            features.critic_obs, features.actor_obs, features.critic_next, features.actor_next,
            replay_data.actions, replay_data.rewards, replay_data.dones)))
        (c_new, c_m, c_v, a_new, a_m, a_v), (c_loss, a_loss) = self._cycle(state, constants, xs)
        _write(c_params, c_new)
        _write(a_params, a_new)
        for states, m, v in ((c_states, c_m, c_v), (a_states, a_m, a_v)):
            _write([s["exp_avg"] for s in states], m)
            _write([s["exp_avg_sq"] for s in states], v)
        return np.asarray(c_loss), np.asarray(a_loss)

    # -- the cycle -------------------------------------------------------------------------------

    def _make_cycle(self, gamma: float, clip_return: bool, action_l2: float,
                    c_betas: tuple[float, float, float], a_betas: tuple[float, float, float]
                    ) -> Callable[..., Any]:
        jax = self.jax
        jnp = jax.numpy
        actor, critic = self.actor.apply, self.critic.apply
        actor_target, critic_target = self.actor_target.apply, self.critic_target.apply

        def adam(params: Any, grads: Any, m: Any, v: Any, step_size: Any, bias2_sqrt: Any,
                 betas: tuple[float, float, float]) -> tuple[Any, Any, Any]:
            # torch.optim.Adam's step (no weight decay, amsgrad or maximize), op for op.
            beta1, beta2, eps = betas
            m = jax.tree.map(lambda m_, g: m_ + (1 - beta1) * (g - m_), m, grads)
            v = jax.tree.map(lambda v_, g: v_ * beta2 + (1 - beta2) * g * g, v, grads)
            params = jax.tree.map(
                lambda p, m_, v_: p - step_size * (m_ / (jnp.sqrt(v_) / bias2_sqrt + eps)),
                params, m, v)
            return params, m, v

        def cycle(state: Any, constants: Any, xs: Any) -> Any:
            c_consts, a_consts, ct_consts, at_consts = constants

            def update(carry: Any, x: Any) -> Any:
                c_params, c_m, c_v, a_params, a_m, a_v = carry
                (c_step, c_b2, a_step, a_b2, critic_obs, actor_obs, critic_next, actor_next,
                 actions, rewards, dones) = x
                next_actions = jnp.clip(actor_target((), at_consts, actor_next), -1, 1)
                next_q = critic_target((), ct_consts,
                                       jnp.concatenate([critic_next, next_actions], 1))
                target_q = rewards + (1 - dones) * gamma * next_q
                if clip_return:
                    target_q = jnp.clip(target_q, -1.0 / (1.0 - gamma), 0.0)
                critic_input = jnp.concatenate([critic_obs, actions], 1)

                def critic_loss(params: Any) -> Any:
                    return jnp.mean((critic(params, c_consts, critic_input) - target_q) ** 2)

                c_loss, c_grads = jax.value_and_grad(critic_loss)(c_params)
                c_params, c_m, c_v = adam(c_params, c_grads, c_m, c_v, c_step, c_b2, c_betas)

                def actor_loss(params: Any) -> Any:
                    pi = actor(params, a_consts, actor_obs)
                    q = critic(c_params, c_consts, jnp.concatenate([critic_obs, pi], 1))
                    loss = -jnp.mean(q)
                    if action_l2 > 0:
                        loss = loss + action_l2 * jnp.mean(pi ** 2)
                    return loss

                a_loss, a_grads = jax.value_and_grad(actor_loss)(a_params)
                a_params, a_m, a_v = adam(a_params, a_grads, a_m, a_v, a_step, a_b2, a_betas)
                return (c_params, c_m, c_v, a_params, a_m, a_v), (c_loss, a_loss)

            return jax.lax.scan(update, state, xs)

        return cycle
