"""DMF (paper Eqs. 1-2): the fusion layer's algebra, initial weights, freezing, and DMF on
DDPG, TD3 and SAC."""

from __future__ import annotations

import dataclasses
from typing import Any

import gymnasium as gym
import pytest
import torch
from stable_baselines3 import DDPG, SAC, TD3, HerReplayBuffer
from torch import nn

from dmfbench.rl.fusion import (
    DMFPolicy,
    DMFSACPolicy,
    FusionLayer,
    NormalizedFusion,
    PrimitiveWeights,
    fusion_of,
)
from dmfbench.rl.fusion_terms import PAPER_TERMS


def test_fusion_layer_is_eq2() -> None:
    torch.manual_seed(0)
    layers = [nn.Linear(5, 4) for _ in range(3)]
    fusion = FusionLayer(layers, nn.Tanh)
    x = torch.randn(7, 5)
    h = [torch.tanh(layer(x)) for layer in layers]
    expected = torch.cat([h[0] + h[1] + h[2], h[0] * h[1] * h[2],
                          fusion.fc(torch.cat(h, dim=1))], dim=1)
    torch.testing.assert_close(fusion(x), expected)
    assert fusion.out_features == 12 and fusion(x).shape == (7, 12)
    assert fusion.fc.in_features == 12 and fusion.fc.out_features == 4


def test_fusion_layer_rejects_mismatched_layers() -> None:
    with pytest.raises(ValueError, match="at least 2"):
        FusionLayer([nn.Linear(5, 4)])
    with pytest.raises(ValueError, match="share"):
        FusionLayer([nn.Linear(5, 4), nn.Linear(5, 3)])


def _primitives(n: int, d: int = 32, big_d: int = 28) -> list[PrimitiveWeights]:
    gen = torch.Generator().manual_seed(1)
    return [PrimitiveWeights(f"p{i}", torch.randn(d, big_d, generator=gen),
                             torch.randn(d, generator=gen), torch.randn(big_d, generator=gen),
                             torch.rand(big_d, generator=gen) + 0.5) for i in range(n)]


def _model(algo: type, policy: type, prims: list[PrimitiveWeights], **policy_kwargs):
    env = gym.make("dmfbench/Push-env-1-v0")
    return algo(policy, env, replay_buffer_class=HerReplayBuffer, learning_starts=100,
                buffer_size=2000, batch_size=32, seed=0,
                policy_kwargs={"net_arch": [32, 32], "primitives": prims, **policy_kwargs})


def test_branch_weights_start_as_the_primitives_first_layers() -> None:
    prims = _primitives(3)
    model = _model(DDPG, DMFPolicy, prims)
    for actor in (model.policy.actor, model.policy.actor_target):
        fusion = fusion_of(model.policy) if actor is model.policy.actor else next(
            m for m in actor.modules() if isinstance(m, FusionLayer))
        for branch, prim in zip(fusion.branches, prims):
            torch.testing.assert_close(branch.weight.data, prim.weight)
            torch.testing.assert_close(branch.bias.data, prim.bias)
    # Each branch normalises with its own primitive's statistics ("own", the default).
    fused = model.policy.actor.mu[0]
    assert isinstance(fused, NormalizedFusion)
    for norm, prim in zip(fused.normalizers, prims):
        torch.testing.assert_close(norm.mean, prim.obs_mean)
        torch.testing.assert_close(norm.std, prim.obs_std)


@pytest.mark.slow
@pytest.mark.parametrize("freeze", [True, False])
def test_freeze_option_controls_gradients(freeze: bool) -> None:
    prims = _primitives(2)
    model = _model(DDPG, DMFPolicy, prims, freeze_branches=freeze)
    branches: Any = fusion_of(model.policy).branches  # nn.Linear layers, to a reader
    before = [b.weight.detach().clone() for b in branches]
    model.learn(400)
    fusion: Any = fusion_of(model.policy)
    for branch, old in zip(fusion.branches, before):
        assert branch.weight.requires_grad is not freeze
        changed = not torch.equal(branch.weight.detach(), old)
        assert changed is not freeze
    # The fusion FC and the rest of the actor always learn.
    assert fusion.fc.weight.requires_grad


@pytest.mark.parametrize(("algo", "policy"), [(DDPG, DMFPolicy), (TD3, DMFPolicy),
                                              (SAC, DMFSACPolicy)])
def test_dmf_on_other_algorithms(algo: type, policy: type) -> None:
    prims = _primitives(3)
    model = _model(algo, policy, prims)
    fusion = fusion_of(model.policy)
    before = fusion.fc.weight.detach().clone()
    model.learn(300)
    assert not torch.equal(fusion.fc.weight.detach(), before), "the fusion layer trains"
    action, _ = model.predict(model.env.reset(), deterministic=True)
    assert action.shape == (1, 4)


def test_target_normalisation_option() -> None:
    model = _model(DDPG, DMFPolicy, _primitives(2), branch_norm="target")
    assert isinstance(model.policy.actor.mu[0], FusionLayer)
    assert model.policy.actor.features_extractor.normalizer is model.policy.obs_normalizer


def test_fusion_terms_ablation_keeps_the_named_terms() -> None:
    torch.manual_seed(0)
    layers = [nn.Linear(5, 4) for _ in range(2)]
    x = torch.randn(3, 5)
    full = FusionLayer(layers, nn.ReLU)(x)
    only_sum = FusionLayer(layers, nn.ReLU, ("sum",))
    assert only_sum.out_features == 4
    torch.testing.assert_close(only_sum(x), full[:, :4])
    sum_fc = FusionLayer(layers, nn.ReLU, ("fc", "sum"))  # Eq. 2's order, whatever the input's
    assert sum_fc.terms == ("sum", "fc") and sum_fc.out_features == 8
    with pytest.raises(ValueError, match="subset"):
        FusionLayer(layers, nn.ReLU, ("mean",))


def test_dmf_head_from_primitive_starts_as_the_primitive(library) -> None:
    """DMF of two copies of p1 with ``dmf_head=primitive`` acts exactly as p1's actor (TL)."""
    import numpy as np

    from dmfbench.experiments.primitives import primitive_dir
    from dmfbench.experiments.spec import make_spec
    from dmfbench.rl.methods import parse_method
    from dmfbench.rl.training import build_model, make_env

    from .conftest import TINY

    spec = make_spec("dmf2", "push", "env-1", 0, "smoke", [*TINY, "dmf_head=primitive"])
    base = make_spec("ddpg-her", "push", "env-1", 0, "smoke", TINY).config
    p1 = primitive_dir(library, "push", "p1", "smoke", 0, base)
    env = make_env("push", "env-1", spec.config, mgr=False, noise_std=0.0, seed=0)
    dmf = build_model(parse_method("dmf2"), spec.config, env, 0, [p1, p1])
    tl = build_model(parse_method("tl"), spec.config, env, 0, [p1])
    obs, _ = env.reset(seed=3)
    batch = {k: np.stack([v] * 4) for k, v in obs.items()}
    a_dmf, _ = dmf.predict(batch, deterministic=True)
    a_tl, _ = tl.predict(batch, deterministic=True)
    np.testing.assert_allclose(a_dmf, a_tl, atol=1e-5)
    paper = build_model(parse_method("dmf2"), make_spec("dmf2", "push", "env-1", 0, "smoke",
                                                        TINY).config, env, 0, [p1, p1])
    assert not np.allclose(paper.predict(batch, deterministic=True)[0], a_tl, atol=1e-3)


def test_dmf_head_exact_starts_as_the_first_primitive_of_different_ones(library) -> None:
    """DMF-3 of p1, p2, p3 with ``dmf_head=exact`` acts as p1's actor at step 0 (p1 as TL
    loads it), though its branches differ; the weights held at zero still get gradients."""
    import numpy as np

    from dmfbench.experiments.primitives import primitive_dir
    from dmfbench.experiments.spec import make_spec
    from dmfbench.rl.fusion import fusion_of
    from dmfbench.rl.methods import parse_method
    from dmfbench.rl.training import build_model, make_env

    from .conftest import TINY

    spec = make_spec("dmf3", "push", "env-1", 0, "smoke", [*TINY, "dmf_head=exact"])
    base = make_spec("ddpg-her", "push", "env-1", 0, "smoke", TINY).config
    prims = [primitive_dir(library, "push", p, "smoke", 0, base) for p in ("p1", "p2", "p3")]
    env = make_env("push", "env-1", spec.config, mgr=False, noise_std=0.0, seed=0)
    dmf = build_model(parse_method("dmf3"), spec.config, env, 0, prims)
    tl = build_model(parse_method("tl"), spec.config, env, 0, prims[:1])
    batch = {k: np.stack([env.reset(seed=s)[0][k] for s in range(6)]) for k in env.reset()[0]}
    a_dmf, a_tl = (m.predict(batch, deterministic=True)[0] for m in (dmf, tl))
    np.testing.assert_allclose(a_dmf, a_tl, atol=1e-5)
    head = make_spec("dmf3", "push", "env-1", 0, "smoke", [*TINY, "dmf_head=primitive"]).config
    mean = build_model(parse_method("dmf3"), head, env, 0, prims)  # reads the branches' mean
    assert not np.allclose(mean.predict(batch, deterministic=True)[0], a_tl, atol=1e-3)
    fusion = fusion_of(dmf.policy)
    obs = dmf.policy.obs_to_tensor(batch)[0]
    actor: Any = dmf.policy.actor
    actor(obs).sum().backward()
    d = fusion.branch_features
    assert fusion.fc.weight.grad is not None and fusion.fc.weight.grad[:, d:].abs().sum() > 0
    second = next(m for m in actor.mu if isinstance(m, nn.Linear))
    assert second.weight.grad is not None and second.weight.grad[:, :d].abs().sum() > 0
    with pytest.raises(ValueError, match="keep fc"):
        make_spec("dmf3", "push", "env-1", 0, "smoke", [*TINY, "dmf_head=exact",
                                                         "dmf_terms=sum,product"])


def test_term_norm_scales_each_block_per_sample() -> None:
    """``dmf_term_norm=layer``: every kept term's block has zero mean and unit variance per
    sample, whatever the product's scale; ``none`` is Eq. 2 as written."""
    gen = torch.Generator().manual_seed(0)
    layers = [nn.Linear(8, 16) for _ in range(3)]
    for layer in layers:
        nn.init.normal_(layer.weight, std=3.0, generator=gen)
    x = torch.randn(5, 8, generator=gen)
    raw = FusionLayer(layers, nn.ReLU, PAPER_TERMS)(x)
    fused = FusionLayer(layers, nn.ReLU, PAPER_TERMS, term_norm="layer")
    out = fused(x).view(5, 3, 16)
    torch.testing.assert_close(out.mean(-1), torch.zeros(5, 3), atol=1e-5, rtol=0)
    torch.testing.assert_close(out.var(-1, unbiased=False), torch.ones(5, 3), atol=1e-3, rtol=0)
    assert raw.view(5, 3, 16)[:, 1].abs().max() > 10  # the product term's scale, unnormalised
    with pytest.raises(ValueError, match="term_norm"):
        FusionLayer(layers, nn.ReLU, PAPER_TERMS, term_norm="batch")


def _with_critics(prims: list[PrimitiveWeights], n_q: int, d: int = 32) -> list[PrimitiveWeights]:
    gen = torch.Generator().manual_seed(2)
    big_d = prims[0].weight.shape[1] + 4  # observation || goal || action
    return [dataclasses.replace(p, critic=tuple((torch.randn(d, big_d, generator=gen),
                                                 torch.randn(d, generator=gen))
                                                for _ in range(n_q))) for p in prims]


@pytest.mark.slow
@pytest.mark.parametrize(("algo", "policy", "n_q"), [(DDPG, DMFPolicy, 1), (TD3, DMFPolicy, 2),
                                                     (SAC, DMFSACPolicy, 2)])
def test_fused_critic_starts_from_the_primitives_critics_and_trains(algo, policy, n_q) -> None:
    prims = _with_critics(_primitives(3), n_q)
    model = _model(algo, policy, prims, fuse_critic=True)
    for critic in (model.policy.critic, model.policy.critic_target):
        assert critic.features_extractor.normalizer is None  # branches normalise ("own")
        for q, q_net in enumerate(critic.q_networks):
            assert q_net is getattr(critic, f"qf{q}")
            fused = q_net[0]
            assert isinstance(fused, NormalizedFusion)
            for branch, prim in zip(fused.fusion.branches, prims):
                torch.testing.assert_close(branch.weight.data, prim.critic[q][0])
            for norm, prim in zip(fused.normalizers, prims):
                torch.testing.assert_close(norm.std, prim.obs_std)
    # The branches normalise the observation and pass the action through: Q equals the MLP on
    # (own-normalised observation || action) computed by hand.
    critic = model.policy.critic
    obs, action = torch.randn(5, 28), torch.rand(5, 4) * 2 - 1
    fused = critic.q_networks[0][0]
    h = [torch.relu(b(torch.cat([n(obs), action], 1)))
         for b, n in zip(fused.fusion.branches, fused.normalizers)]
    expected = torch.cat([h[0] + h[1] + h[2], h[0] * h[1] * h[2],
                          fused.fusion.fc(torch.cat(h, 1))], 1)
    torch.testing.assert_close(fused(torch.cat([obs, action], 1)), expected)
    optimised = {id(p) for group in critic.optimizer.param_groups for p in group["params"]}
    assert all(id(p) in optimised for p in critic.parameters())
    before = fused.fusion.fc.weight.detach().clone()
    model.learn(300)
    assert not torch.equal(fused.fusion.fc.weight.detach(), before), "the critic's fusion trains"


def test_fused_critic_needs_the_primitives_critics() -> None:
    with pytest.raises(ValueError, match="no first layer of Q-network 0"):
        _model(DDPG, DMFPolicy, _primitives(2), fuse_critic=True)


def test_a_fusion_term_is_one_table_entry(tmp_path) -> None:
    """``max`` (not in the paper) lives only in ``fusion_terms.TERMS``: the layer computes it,
    the config accepts it, and a DMF run trains with it."""
    from dmfbench.rl.config import apply_overrides, get_profile
    from dmfbench.rl.methods import parse_method
    from dmfbench.rl.training import build_model, make_env, untrained_primitives

    from .conftest import TINY

    torch.manual_seed(0)
    layers = [nn.Linear(5, 4) for _ in range(3)]
    x = torch.randn(6, 5)
    h = [torch.relu(layer(x)) for layer in layers]
    fused = FusionLayer(layers, nn.ReLU, ("max", "sum"))
    assert fused.terms == ("sum", "max") and fused.out_features == 8
    torch.testing.assert_close(fused(x), torch.cat([h[0] + h[1] + h[2],
                                                    torch.maximum(torch.maximum(h[0], h[1]), h[2])],
                                                   dim=1))
    config = apply_overrides(get_profile("smoke"), [*TINY, "dmf_terms=max"])
    assert config.dmf_terms == ("max",)
    folders = untrained_primitives(config, tmp_path, 2)
    model = build_model(parse_method("dmf2-mgr"), config,
                        make_env("push", "env-1", config, mgr=True, noise_std=0.0, seed=0), 0,
                        folders)
    assert fusion_of(model.policy).terms == ("max",)
    model.learn(150)
    assert all(torch.isfinite(p).all() for p in model.policy.parameters())
    with pytest.raises(ValueError, match="dmf_terms=mean: a subset of sum, product, fc, max"):
        apply_overrides(get_profile("smoke"), ["dmf_terms=mean"])
