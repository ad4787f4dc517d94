"""The DDPG-HER recipe's elements, each on its own: normaliser, random actions, return clipping,
update schedule."""

from __future__ import annotations

from typing import Any

import numpy as np
import pytest
import torch
from stable_baselines3.common.type_aliases import DictReplayBufferSamples

from dmfbench.rl.buffers import HerBuffer
from dmfbench.rl.config import apply_overrides, get_profile
from dmfbench.rl.ddpg import HerDDPG
from dmfbench.rl.methods import parse_method
from dmfbench.rl.normalize import RunningNormalizer
from dmfbench.rl.training import build_model, make_env


def test_normaliser_statistics_and_clipping() -> None:
    rng = np.random.default_rng(0)
    data = rng.normal(3.0, 2.0, size=(5000, 4))
    norm = RunningNormalizer(4, clip=5.0)
    for chunk in np.array_split(data, 7):
        norm.update(chunk)
    np.testing.assert_allclose(norm.mean.numpy(), data.mean(0), rtol=1e-5)
    np.testing.assert_allclose(norm.std.numpy(), data.std(0), rtol=1e-4)
    out = norm(torch.tensor([[3.0, 3.0, 1000.0, -1000.0]]))
    assert out[0, 0].abs() < 0.05
    assert out[0, 2] == 5.0 and out[0, 3] == -5.0
    constant = RunningNormalizer(1)
    constant.update(np.ones((10, 1)))
    assert constant.std.item() == pytest.approx(0.01)  # eps keeps constants finite
    nines = torch.ones(1, 2) * 9
    assert torch.equal(RunningNormalizer(2, enabled=False)(nines), nines)


def _model(*overrides: str) -> HerDDPG:
    config = apply_overrides(get_profile("smoke"), ["net_arch=16", "batch_size=16",
                                                    "learning_starts=0", *overrides])
    env = make_env("push", "p1", config, mgr=False, noise_std=0.0)
    model = build_model(parse_method("ddpg-her"), config, env, seed=0)
    assert isinstance(model, HerDDPG)
    return model


def _buffer(model: HerDDPG) -> HerBuffer:
    assert isinstance(model.replay_buffer, HerBuffer)  # every method's buffer
    return model.replay_buffer


@pytest.mark.parametrize("eps", [0.0, 0.3, 1.0])
def test_random_action_share(eps: float) -> None:
    model = _model(f"random_eps={eps}", "noise_std=0.0")
    model.learn(1)  # sets up the model's last observation
    assert model._last_obs is not None
    policy_action = model.policy.scale_action(model.predict(model._last_obs, deterministic=True)[0])
    draws = 2000
    differs = 0
    for _ in range(draws):
        _, buffer_action = model._sample_action(0, None, 1)
        differs += not np.allclose(buffer_action, policy_action)
    assert differs / draws == pytest.approx(eps, abs=0.04)


@pytest.mark.parametrize("clip", [True, False])
def test_return_clipping_bounds(clip: bool) -> None:
    model = _model(f"clip_return={clip}", "gamma=0.9")
    model.learn(200)
    batch = _buffer(model).sample(64)
    for sign in (1.0, -1.0):
        # A target critic that predicts huge values of either sign.
        with torch.no_grad():
            for p in model.critic_target.parameters():
                p.fill_(sign * 100.0)
        targets = model.critic_targets(batch)
        bound = -1.0 / (1.0 - 0.9)
        if clip:
            assert targets.max() <= 0.0 and targets.min() >= bound - 1e-6
        else:
            assert targets.max() > 0.0 if sign > 0 else targets.min() < bound


def test_updates_per_cycle_and_target_schedule() -> None:
    # 400 env steps in cycles of 2 episodes (100 steps), 8 updates each, no warm-up.
    model = _model("updates_per_cycle=8", "episodes_per_cycle=2", "target_update=cycle")
    calls: list[int] = []
    original = model._update_targets

    def counted() -> None:
        calls.append(model._n_updates)
        original()

    monkeypatched: Any = model  # a method replaced on the instance, as a test may
    monkeypatched._update_targets = counted
    model.learn(400)
    assert model._n_updates == 4 * 8
    assert calls == [8, 16, 24, 32], "targets move once per cycle, after its updates"
    per_step = _model("updates_per_cycle=8", "target_update=step")
    calls.clear()
    original_step = per_step._update_targets

    def counted_step() -> None:
        calls.append(1)
        original_step()

    monkeypatched = per_step
    monkeypatched._update_targets = counted_step
    per_step.learn(200)
    assert len(calls) == per_step._n_updates == 16


def test_her_relabelling_fraction() -> None:
    model = _model("n_sampled_goal=4")
    assert _buffer(model).her_ratio == pytest.approx(0.8)


def _reference_step(model: HerDDPG, batch: DictReplayBufferSamples) -> None:
    """SB3's TD3/DDPG update through the modules' forward (features recomputed at each call), with
    the critic's weights frozen during the actor's backward as HerDDPG does (which changes float
    rounding of the actor's gradient, not its value)."""
    with torch.no_grad():
        next_actions = model.actor_target(batch.next_observations).clamp(-1, 1)
        next_q = torch.cat(model.critic_target(batch.next_observations, next_actions), dim=1)
        next_q, _ = torch.min(next_q, dim=1, keepdim=True)
        target = batch.rewards + (1 - batch.dones) * model.gamma * next_q
        target = target.clamp(-1.0 / (1.0 - model.gamma), 0.0)
    current = model.critic(batch.observations, batch.actions)
    loss = sum(torch.nn.functional.mse_loss(q, target) for q in current)
    assert isinstance(loss, torch.Tensor)
    model.critic.optimizer.zero_grad()
    loss.backward()
    model.critic.optimizer.step()
    model.critic.requires_grad_(False)
    pi = model.actor(batch.observations)
    observations: Any = batch.observations  # a dict, which SB3 types as one Tensor
    actor_loss = -model.critic.q1_forward(observations, pi).mean() + \
        model.action_l2 * pi.pow(2).mean()
    model.actor.optimizer.zero_grad()
    actor_loss.backward()
    model.actor.optimizer.step()
    model.critic.requires_grad_(True)


@pytest.mark.parametrize("penalty", ["action_l2=1", "action_l2=0"])
def test_gradient_step_equals_sb3_update(penalty: str) -> None:
    """The lighter update (features computed once per batch) gives bit-identical weights, with
    OpenAI's action penalty and without it (the recipe's default)."""
    # Each model seeds the global RNGs HER sampling uses: build and fill them one after the other.
    fast = _model(penalty)
    fast.learn(300)
    reference = _model(penalty)
    reference.learn(300)
    for _ in range(5):
        batch = _buffer(fast).sample(16)
        fast._n_updates += 1
        fast.gradient_step(batch)
        _reference_step(reference, batch)
    for (name, a), (_, b) in zip(fast.policy.state_dict().items(),
                                 reference.policy.state_dict().items()):
        assert torch.equal(a, b), name
    assert any(not torch.equal(a, b) for a, b in zip(
        fast.policy.state_dict().values(), _model().policy.state_dict().values()))


@pytest.mark.parametrize("target_update", ["cycle", "step"])
def test_critic_warmup_holds_the_actor_then_releases_it(target_update: str) -> None:
    """``critic_warmup``: the updates within the first K env steps train the critic and leave
    the actor (and its target) as they were; later updates train both. The critic's target
    keeps moving during the warm-up under either target schedule."""
    model = _model("critic_warmup=300", "learner=eager", f"target_update={target_update}",
                   "episodes_per_cycle=1", "updates_per_cycle=5")

    def snapshot(module: torch.nn.Module) -> list[torch.Tensor]:
        return [p.detach().clone() for p in module.parameters()]

    actor, actor_target = snapshot(model.actor), snapshot(model.actor_target)
    critic, critic_target = snapshot(model.critic), snapshot(model.critic_target)
    model.learn(250)  # five cycles of updates, all within the warm-up
    assert all(torch.equal(a, b) for a, b in zip(actor, snapshot(model.actor)))
    assert all(torch.allclose(a, b, atol=1e-6) for a, b in zip(actor_target,
                                                               snapshot(model.actor_target)))
    assert not all(torch.equal(a, b) for a, b in zip(critic, snapshot(model.critic)))
    assert not all(torch.equal(a, b) for a, b in zip(critic_target, snapshot(model.critic_target)))
    model.learn(150, reset_num_timesteps=False)  # past 300 env steps: the actor trains
    assert not all(torch.equal(a, b) for a, b in zip(actor, snapshot(model.actor)))
    with pytest.raises(ValueError, match="critic_warmup"):
        _model("critic_warmup=-1")
