"""The compiled learner computes the eager update: on a fixed batch, after several updates,
every weight and every Adam moment equals the eager path's within float rounding (inductor's
fused loops round differently), for plain DDPG and for DMF's fused actor; it refuses what it does
not implement; and ``learner=auto`` compiles only runs long enough to repay it."""

from __future__ import annotations

from pathlib import Path

import pytest
import torch

from dmfbench.rl.config import apply_overrides, get_profile
from dmfbench.rl.learners import COMPILE_FROM_ENV_STEPS, resolve_learner
from dmfbench.rl.methods import parse_method
from dmfbench.rl.normalize import NormalizerCallback
from dmfbench.rl.training import build_model, make_env, untrained_primitives

from .conftest import TINY

# Max |compiled - eager| over every weight after UPDATES updates on one batch. Measured 4.3e-7
# for quick's 2x256 DDPG (weights up to ~0.2, Adam steps of ~1e-3): rounding, ~100x below one
# update's change.
TOLERANCE = 2e-6
UPDATES = 5


def _pair(method: str, tmp_path: Path):
    """Two identical models of ``method`` (smoke networks, a filled buffer) and one batch."""
    config = apply_overrides(get_profile("smoke"), [*TINY, "net_arch=64,64", "batch_size=64"])
    parsed = parse_method(method)
    folders = untrained_primitives(config, tmp_path, parsed.n_primitives)

    def make():
        env = make_env("push", "p1", config, mgr=parsed.uses_mgr, noise_std=0.0, seed=0)
        model = build_model(parsed, config, env, 0, folders)
        model.learn(300, callback=NormalizerCallback())
        return model

    eager, compiled = make(), make()
    return eager, compiled, eager.replay_buffer.sample(config.batch_size)


@pytest.mark.slow
@pytest.mark.parametrize("method", ["ddpg-her", "dmf2-mgr"])
def test_compiled_update_equals_eager_within_rounding(method: str, tmp_path: Path) -> None:
    eager, compiled, batch = _pair(method, tmp_path)
    for a, b in zip(eager.policy.parameters(), compiled.policy.parameters()):
        assert torch.equal(a, b)  # the same start
    compiled.use_compiled_update()
    for _ in range(UPDATES):
        eager._n_updates += 1
        eager_losses = eager.gradient_step(batch)
        compiled_losses = compiled.gradient_step(batch)
        assert compiled_losses[0] == pytest.approx(eager_losses[0], rel=1e-4, abs=1e-6)
    worst = max((a - b).abs().max().item()
                for a, b in zip(eager.policy.parameters(), compiled.policy.parameters()))
    assert worst <= TOLERANCE
    moved = max((a - b).abs().max().item()
                for a, b in zip(eager.policy.parameters(), _pair(method, tmp_path)[0].policy
                                .parameters()))
    assert moved > 100 * worst, "the updates changed the weights far beyond the rounding"
    for optimizer in ("actor", "critic"):
        ours = getattr(compiled, optimizer).optimizer.state_dict()["state"]
        theirs = getattr(eager, optimizer).optimizer.state_dict()["state"]
        assert ours.keys() == theirs.keys()
        for key in ours:
            assert float(ours[key]["step"]) == float(theirs[key]["step"])
            for moment in ("exp_avg", "exp_avg_sq"):
                assert torch.allclose(ours[key][moment], theirs[key][moment], atol=1e-6)


def test_the_compiled_learner_refuses_what_it_does_not_implement(tmp_path: Path) -> None:
    config = apply_overrides(get_profile("smoke"), [*TINY, "algo=td3"])
    with pytest.raises(ValueError, match="learner=compiled runs DDPG"):
        resolve_learner(apply_overrides(config, ["learner=compiled"]), "cpu")
    assert resolve_learner(apply_overrides(config, ["learner=auto"]), "cpu") == "eager"


def test_auto_compiles_only_runs_long_enough_to_repay_it() -> None:
    """``auto``: JAX where the extra is installed, else the compiled learner where a C compiler
    is, for a DDPG run on the CPU long enough to repay the compile; eager otherwise."""
    import shutil

    from dmfbench.rl.learners import jax_available

    smoke, quick = get_profile("smoke"), get_profile("quick")
    assert smoke.checkpoint_steps()[-1] < COMPILE_FROM_ENV_STEPS <= quick.checkpoint_steps()[-1]
    assert resolve_learner(smoke, "cpu") == "eager"
    assert resolve_learner(apply_overrides(quick, ["learner=eager"]), "cpu") == "eager"
    compiler = bool(shutil.which("g++") or shutil.which("c++") or shutil.which("clang++"))
    compiled_or_eager = "compiled" if compiler else "eager"
    assert resolve_learner(quick, "cpu") == ("jax" if jax_available() else compiled_or_eager)
    # What JAX cannot run (targets updated every step, or TD3) goes to the next one that can.
    step = apply_overrides(quick, ["target_update=step"])
    assert resolve_learner(step, "cpu") == compiled_or_eager
    assert resolve_learner(apply_overrides(quick, ["algo=td3"]), "cpu") == "eager"
    assert resolve_learner(quick, "cuda") == "eager"


def test_a_runs_learner_never_rekeys_its_primitives() -> None:
    from dmfbench.experiments.primitives import primitive_key

    quick = get_profile("quick")
    keys = {primitive_key("push", "p1", "quick", 0, apply_overrides(quick, [f"learner={name}"]))
            for name in ("auto", "eager", "compiled")}
    assert keys == {primitive_key("push", "p1", "quick", 0, quick)}
