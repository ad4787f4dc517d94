"""Deep Model Fusion (DMF), paper Eqs. 1-2, as policies for SB3's DDPG, TD3 and SAC.

The first layer of each of n primitive actors encodes low-level features of the (shared)
observation space. DMF keeps those layers as branches and fuses their activations h_i:

    h_f = (h_1 + ... + h_n) || (h_1 * ... * h_n) || FC(h_1 || ... || h_n)

``FC`` maps n*d features to d, so h_f has 3d features; h_f feeds the rest of the actor, whose
layers start from scratch. Choices the paper leaves open are options (see docs/USAGE.md):

* ``freeze_branches``: keep the primitives' first layers fixed (True) or fine-tune them (False);
* ``branch_norm``: each branch normalises the input with its own primitive's statistics
  (``"own"``) or with the target run's running statistics (``"target"``);
* ``fuse_critic``: the critic starts from scratch (the paper; ``False``) or is fused from the
  primitives' critics the way the actor is (``True``): each Q-network's first layer becomes a
  fusion of the primitives' critic first layers, which read observation || goal || action.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass
from typing import Any

import numpy as np
import torch
from gymnasium import spaces
from stable_baselines3.common.policies import BasePolicy
from torch import nn
from torch.nn import functional as F

from dmfbench.rl import acting
from dmfbench.rl.config import BRANCH_NORMS, TERM_NORMS
from dmfbench.rl.fusion_terms import PAPER_TERMS, TERMS, check_terms
from dmfbench.rl.normalize import (
    GoalObsExtractor,
    RunningNormalizer,
)
from dmfbench.rl.policies import GoalPolicy, GoalSACPolicy, GoalTD3Policy


class FusionLayer(nn.Module):
    """Eq. 2 over the first layers of n primitive actors.

    ``first_layers[i]`` is an ``nn.Linear(D, d)``; ``activation`` is applied to each branch's output
    (h_i = activation(first_layers[i](x_i))). ``forward`` takes one input for every branch or a list
    of n inputs (one per branch, e.g. each normalised with its own primitive's statistics).
    """

    def __init__(self, first_layers: Sequence[nn.Linear],
                 activation: type[nn.Module] | nn.Module = nn.ReLU,
                 terms: Sequence[str] = PAPER_TERMS, term_norm: str = "none") -> None:
        super().__init__()
        self.terms = check_terms(terms)
        if term_norm not in TERM_NORMS:
            raise ValueError(f"term_norm {term_norm!r}; valid: {', '.join(TERM_NORMS)}")
        self.term_norm = term_norm
        if len(first_layers) < 2:
            raise ValueError(f"DMF fuses at least 2 first layers, got {len(first_layers)}")
        shapes = {(layer.in_features, layer.out_features) for layer in first_layers}
        if len(shapes) != 1:
            raise ValueError(f"first layers must share (input, output) sizes, got {sorted(shapes)}")
        self.branches = nn.ModuleList(first_layers)
        self.activation = activation() if isinstance(activation, type) else activation
        self.in_features, self.branch_features = shapes.pop()
        n = len(first_layers)
        self.fc = nn.Linear(n * self.branch_features, self.branch_features)
        self.out_features = len(self.terms) * self.branch_features

    def branch_outputs(self, x: torch.Tensor | Sequence[torch.Tensor]) -> list[torch.Tensor]:
        """h_1..h_n, each of shape (batch, d)."""
        inputs = [x] * len(self.branches) if isinstance(x, torch.Tensor) else list(x)
        return [self.activation(layer(xi)) for layer, xi in zip(self.branches, inputs)]

    def forward(self, x: torch.Tensor | Sequence[torch.Tensor]) -> torch.Tensor:
        """h_f = sum || product || FC(concatenation), shape (batch, 3d) (the kept terms only)."""
        h = self.branch_outputs(x)
        blocks = [TERMS[t](torch, h, self.fc) for t in self.terms]
        if self.term_norm == "layer":  # each block to zero mean, unit variance per sample
            blocks = [F.layer_norm(b, b.shape[-1:]) for b in blocks]
        return torch.cat(blocks, dim=-1)


class NormalizedFusion(nn.Module):
    """A :class:`FusionLayer` whose branch i first normalises the raw input with normaliser i.

    Columns beyond the normalisers' width (a critic's action) pass through unnormalised."""

    fusion: FusionLayer

    def __init__(self, fusion: FusionLayer, normalizers: Sequence[RunningNormalizer]) -> None:
        super().__init__()
        self.fusion = fusion
        self.normalizers = nn.ModuleList(normalizers)
        self.out_features = fusion.out_features
        self.normalized = int(normalizers[0].mean.numel())

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        """Normalise per branch, then fuse."""
        if x.shape[-1] == self.normalized:
            return self.fusion([norm(x) for norm in self.normalizers])
        obs, rest = x[..., :self.normalized], x[..., self.normalized:]
        return self.fusion([torch.cat([norm(obs), rest], dim=-1) for norm in self.normalizers])


@acting.runs(FusionLayer)
def _fusion_on_arrays(m: FusionLayer, x: Any) -> np.ndarray:
    """:meth:`FusionLayer.forward` for acting (:mod:`dmfbench.rl.acting`): the same steps."""
    inputs = list(x) if isinstance(x, list) else [x] * len(m.branches)
    h = [acting.run(m.activation, acting.run(layer, xi)) for layer, xi in zip(m.branches, inputs)]
    names = acting.FoldedNames()
    blocks = [TERMS[t](names, h, lambda z: acting.run(m.fc, z)) for t in m.terms]
    if m.term_norm == "layer":
        blocks = [acting.layer_norm(b) for b in blocks]
    return np.concatenate(blocks, axis=-1)


@acting.runs(NormalizedFusion)
def _normalized_fusion_on_arrays(m: NormalizedFusion, x: np.ndarray) -> np.ndarray:
    """:meth:`NormalizedFusion.forward` for acting: the same steps."""
    norms = m.normalizers
    if x.shape[-1] == m.normalized:
        return acting.run(m.fusion, [acting.run(norm, x) for norm in norms])
    obs, rest = x[..., :m.normalized], x[..., m.normalized:]
    return acting.run(m.fusion, [np.concatenate([acting.run(norm, obs), rest], axis=-1)
                                 for norm in norms])


@dataclass
class PrimitiveWeights:
    """What DMF takes from one primitive: its actor's first layer and its input statistics."""

    name: str
    weight: torch.Tensor  # (d, D)
    bias: torch.Tensor  # (d,)
    obs_mean: torch.Tensor  # (D,)
    obs_std: torch.Tensor  # (D,)
    obs_clip: float = 5.0
    # The first layer (weight, bias) of each of the primitive's Q-networks, for a fused critic.
    critic: tuple[tuple[torch.Tensor, torch.Tensor], ...] = ()

    @classmethod
    def from_state_dict(cls, state: dict[str, torch.Tensor], name: str,
                        first_layer: str = "actor.mu.0", obs_clip: float = 5.0) -> PrimitiveWeights:
        """From a Goal*Policy's state dict (a saved primitive's ``model.safetensors``):
        ``first_layer`` names the actor's first layer (``actor.latent_pi.0`` for SAC)."""
        critic: list[tuple[torch.Tensor, torch.Tensor]] = []
        while f"critic.qf{len(critic)}.0.weight" in state:
            q = len(critic)
            critic.append((state[f"critic.qf{q}.0.weight"], state[f"critic.qf{q}.0.bias"]))
        return cls(name=name, weight=state[f"{first_layer}.weight"],
                   bias=state[f"{first_layer}.bias"], obs_mean=state["obs_normalizer.mean"],
                   obs_std=state["obs_normalizer.std"], obs_clip=obs_clip, critic=tuple(critic))

    @classmethod
    def from_policy(cls, policy: BasePolicy, name: str) -> PrimitiveWeights:
        """From a trained policy, e.g. one a user trained with plain SB3 on their own task
        (``DDPG(GoalTD3Policy, env, ...)`` learning with ``normalize.NormalizerCallback``).
        Typed as SB3's ``BasePolicy`` because that is what ``model.policy`` is to a type
        checker; only a ``GoalTD3Policy`` or ``GoalSACPolicy`` has the normaliser and the
        first layer DMF takes, and another policy is refused by name."""
        if not isinstance(policy, GoalPolicy):
            raise TypeError(f"PrimitiveWeights.from_policy({name!r}): a GoalTD3Policy or "
                            f"GoalSACPolicy is needed (DDPG(GoalTD3Policy, env, ...)), not "
                            f"{type(policy).__name__}, which has no input normaliser")
        state = {k: v.detach().clone() for k, v in policy.state_dict().items()}
        return cls.from_state_dict(state, name, policy.first_layer, policy.obs_normalizer.clip)

    def first_layer(self) -> nn.Linear:
        """A fresh ``nn.Linear`` holding a copy of the primitive's first layer."""
        return _linear(self.weight, self.bias)

    def critic_first_layer(self, q_index: int) -> nn.Linear:
        """A fresh ``nn.Linear`` holding a copy of the first layer of Q-network ``q_index``."""
        if q_index >= len(self.critic):
            raise ValueError(f"primitive {self.name}: no first layer of Q-network {q_index} "
                             f"(it has {len(self.critic)}); a fused critic needs the primitives' "
                             f"critics, with as many Q-networks as the run's algorithm")
        return _linear(*self.critic[q_index])

    def normalizer(self) -> RunningNormalizer:
        """A normaliser fixed at the primitive's statistics (never updated by the target run)."""
        norm = RunningNormalizer(self.obs_mean.numel(), clip=self.obs_clip)
        norm.mean.copy_(self.obs_mean)
        norm.std.copy_(self.obs_std)
        norm.count.fill_(1.0)
        return norm


def _linear(weight: torch.Tensor, bias: torch.Tensor) -> nn.Linear:
    layer = nn.Linear(weight.shape[1], weight.shape[0])
    with torch.no_grad():
        layer.weight.copy_(weight)
        layer.bias.copy_(bias)
    return layer


def fuse_mlp(mlp: nn.Sequential, fusion: nn.Module, fusion_out: int) -> nn.Sequential:
    """Replace an MLP's first Linear and its activation by ``fusion``; the next Linear is rebuilt
    (fresh weights) to take the fused features."""
    layers = list(mlp)
    if len(layers) < 3 or not isinstance(layers[0], nn.Linear) or not isinstance(layers[2], nn.Linear):
        raise ValueError("DMF needs an actor with at least two linear layers (net_arch of >= 1 "
                         "hidden layer for DDPG/TD3, >= 2 for SAC)")
    following = layers[2]
    return nn.Sequential(fusion, nn.Linear(fusion_out, following.out_features), *layers[3:])


class _DMFMixin:
    """Builds the actor of a Goal*Policy, then swaps its first layer for the fusion of primitives."""

    _dmf_primitives: list[PrimitiveWeights]
    _dmf_freeze: bool
    _dmf_branch_norm: str
    _fused_mlp: str
    observation_space: spaces.Space[Any]

    _dmf_terms: tuple[str, ...]
    _dmf_fuse_critic: bool
    _dmf_term_norm: str

    def __init__(self, observation_space: spaces.Dict, action_space: spaces.Box, lr_schedule: Any,
                 *args: Any, primitives: Sequence[PrimitiveWeights] = (),
                 freeze_branches: bool = False, branch_norm: str = "own",
                 terms: Sequence[str] = PAPER_TERMS, fuse_critic: bool = False,
                 term_norm: str = "none", **kwargs: Any) -> None:
        # The DMF options are set before the Goal*Policy's constructor, which builds the actor
        # and critic through make_actor/make_critic below.
        self._set_dmf(primitives, freeze_branches, branch_norm, terms, fuse_critic, term_norm)
        super().__init__(observation_space, action_space, lr_schedule, *args,  # type: ignore[call-arg]
                         **kwargs)

    def _set_dmf(self, primitives: Sequence[PrimitiveWeights], freeze_branches: bool,
                 branch_norm: str, terms: Sequence[str] = PAPER_TERMS,
                 fuse_critic: bool = False, term_norm: str = "none") -> None:
        if len(primitives) < 2:
            raise ValueError(f"DMF needs at least 2 primitives, got {len(primitives)}")
        if branch_norm not in BRANCH_NORMS:
            raise ValueError(f"branch_norm {branch_norm!r}; valid: {', '.join(BRANCH_NORMS)}")
        self._dmf_primitives = list(primitives)
        self._dmf_freeze = freeze_branches
        self._dmf_branch_norm = branch_norm
        self._dmf_terms = tuple(terms)
        self._dmf_fuse_critic = fuse_critic
        self._dmf_term_norm = term_norm

    def _fusion(self, q_index: int | None = None) -> tuple[nn.Module, int]:
        """The actor's fusion layer, or (``q_index``) that of the critic's Q-network."""
        layers = [p.first_layer() if q_index is None else p.critic_first_layer(q_index)
                  for p in self._dmf_primitives]
        if self._dmf_freeze:
            for layer in layers:
                layer.requires_grad_(False)
        fusion = FusionLayer(layers, nn.ReLU, self._dmf_terms, self._dmf_term_norm)
        if self._dmf_branch_norm == "own":
            return NormalizedFusion(fusion, [p.normalizer() for p in self._dmf_primitives]), \
                fusion.out_features
        return fusion, fusion.out_features

    def make_actor(self, features_extractor: Any = None) -> Any:
        """SB3's actor with its MLP's first layer replaced by the fusion layer."""
        actor = super().make_actor(features_extractor)  # type: ignore[misc]
        if self._dmf_branch_norm == "own":
            # Branches normalise with their primitives' statistics, so the actor sees raw input.
            assert isinstance(self.observation_space, spaces.Dict)
            actor.features_extractor = GoalObsExtractor(self.observation_space, None)
        fusion, out = self._fusion()
        setattr(actor, self._fused_mlp, fuse_mlp(getattr(actor, self._fused_mlp), fusion, out))
        return actor

    def make_critic(self, features_extractor: Any = None) -> Any:
        """SB3's critic; with ``fuse_critic``, each Q-network's first layer is a fusion."""
        critic = super().make_critic(features_extractor)  # type: ignore[misc]
        if not self._dmf_fuse_critic:
            return critic
        if self._dmf_branch_norm == "own":
            assert isinstance(self.observation_space, spaces.Dict)
            critic.features_extractor = GoalObsExtractor(self.observation_space, None)
        for i, q_net in enumerate(critic.q_networks):
            fusion, out = self._fusion(q_index=i)
            fused = fuse_mlp(q_net, fusion, out)
            critic.q_networks[i] = fused
            critic.add_module(f"qf{i}", fused)  # SB3 registers each Q-network as qf{i}
        return critic


class DMFPolicy(_DMFMixin, GoalTD3Policy):
    """DMF actor (fusion of primitives' first layers) for SB3's DDPG and TD3; critic from scratch
    or fused (``fuse_critic``).

    The first layer of the actor's ``mu`` MLP becomes the fusion layer."""

    _fused_mlp = "mu"


class DMFSACPolicy(_DMFMixin, GoalSACPolicy):
    """DMF actor for SB3's SAC: the first layer of ``latent_pi`` becomes the fusion layer."""

    _fused_mlp = "latent_pi"


def transfer_parts(policy: nn.Module, primitive_state: dict[str, torch.Tensor],
                   parts: Sequence[str]) -> None:
    """Start the named parts of a policy (``actor``, ``critic``), each with its target network,
    as one primitive's; the others keep their fresh weights. The input normaliser is shared by
    actor and critic, so it takes the primitive's statistics with either part: those weights
    read inputs as the primitive saw them."""
    unknown = set(parts) - {"actor", "critic"}
    if unknown or not parts:
        raise ValueError(f"parts {tuple(parts)}: a subset of actor, critic")
    prefixes = tuple(f"{part}{suffix}." for part in parts for suffix in ("", "_target"))
    policy.load_state_dict({k: v for k, v in primitive_state.items() if k.startswith(prefixes)},
                           strict=False)


def critic_from_primitive(policy: nn.Module, primitive_state: dict[str, torch.Tensor]) -> None:
    """Start a DMF policy's critic (and its target) as one primitive's (``dmf_critic_init=
    primitive``), with the primitive's input statistics (:func:`transfer_parts`)."""
    transfer_parts(policy, primitive_state, ("critic",))


def head_from_primitive(fused_mlp: nn.Sequential, primitive_state: dict[str, torch.Tensor],
                        prefix: str, n_branches: int, exact: bool = False) -> None:
    """Initialise the layers above a fusion from one primitive's actor (``dmf_head=primitive``,
    or ``exact``).

    The primitive's MLP is ``Linear, act, Linear, act, ..., Linear``; the fused one is
    ``fusion, Linear(out, d2), act, ...``. Its second Linear reads the fusion's ``sum`` term
    divided by the number of branches (the branches' mean, each branch being a primitive's first
    layer), with zero weight on the other terms, so the fused actor starts as the primitive's
    actor applied to the mean of the primitives' first-layer features; every later layer is the
    primitive's. With ``exact`` it reads the ``fc`` term instead, whose FC starts passing the
    first branch through (identity on it, zero on the others): the fused actor then starts
    acting as the first primitive (the branch of ``primitive_state``'s actor), up to float
    rounding; the weights held at zero (the other terms, the other branches) still learn."""
    fusion = fused_mlp[0]
    inner = fusion.fusion if isinstance(fusion, NormalizedFusion) else fusion
    option = "dmf_head=exact" if exact else "dmf_head=primitive"
    if not isinstance(inner, FusionLayer):
        raise ValueError(f"{option}: this MLP does not start with a fusion layer")
    read = "fc" if exact else "sum"
    if read not in inner.terms:
        raise ValueError(f"{option} needs the fusion's {read} term (dmf_terms)")
    if exact and inner.term_norm != "none":
        raise ValueError("dmf_head=exact passes a branch through unscaled: dmf_term_norm=none")
    d = inner.branch_features
    linears = sorted({int(k[len(prefix):].split(".")[0]) for k in primitive_state
                      if k.startswith(prefix) and k.endswith(".weight")})
    fused_linears = [i for i, m in enumerate(fused_mlp) if isinstance(m, nn.Linear)]
    if len(linears) != len(fused_linears) + 1:
        raise ValueError(f"{option}: the primitive's actor has another depth")
    offset = inner.terms.index(read) * d
    with torch.no_grad():
        if exact:  # FC(h_1 || ... || h_n) = h_1
            inner.fc.weight.zero_()
            inner.fc.weight[:, :d].copy_(torch.eye(d))
            inner.fc.bias.zero_()
        for source, target in zip(linears[1:], fused_linears):
            weight = primitive_state[f"{prefix}{source}.weight"]
            layer = fused_mlp[target]
            assert isinstance(layer, nn.Linear)
            if target == fused_linears[0]:
                layer.weight.zero_()
                layer.weight[:, offset:offset + d].copy_(weight if exact else weight / n_branches)
            else:
                layer.weight.copy_(weight)
            layer.bias.copy_(primitive_state[f"{prefix}{source}.bias"])


def fusion_of(policy: nn.Module) -> FusionLayer:
    """The :class:`FusionLayer` inside a DMF policy's actor."""
    for module in policy.actor.modules():  # type: ignore[union-attr]
        if isinstance(module, FusionLayer):
            return module
    raise ValueError("this policy has no fusion layer")


# The goal policies live in ``policies``; they are named here too because the Python API's
# examples imported them from this module before the split.
__all__ = ["DMFPolicy", "DMFSACPolicy", "FusionLayer", "GoalSACPolicy", "GoalTD3Policy",
           "NormalizedFusion", "PrimitiveWeights", "critic_from_primitive", "fuse_mlp",
           "fusion_of", "head_from_primitive", "transfer_parts"]
