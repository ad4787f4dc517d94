"""The JAX learner computes the eager updates: after a cycle of updates on stacked batches, every
weight and every Adam moment equals what the eager path holds after the same updates on the same
batches within float rounding, and the optimisers' step counters agree; two runs of one seed
train the same weights; it refuses what it does not implement, before a run starts."""

from __future__ import annotations

from pathlib import Path
from typing import Any

import pytest
import torch

from dmfbench.rl.buffers import split_batches
from dmfbench.rl.config import apply_overrides, get_profile
from dmfbench.rl.ddpg import _BatchFeatures
from dmfbench.rl.errors import LearnerUnsupported
from dmfbench.rl.learners import resolve_learner, use_learner
from dmfbench.rl.methods import parse_method
from dmfbench.rl.normalize import NormalizerCallback
from dmfbench.rl.training import build_model, make_env, untrained_primitives

from .conftest import TINY

pytest.importorskip("jax", reason="learner=jax needs the jax extra (in the README's test line)")

# Max |jax - eager| over every weight after UPDATES updates. Measured 1.5e-8 for 2x64 networks
# (weights up to ~0.3, Adam steps of ~1e-3): rounding, far below one update's change.
TOLERANCE = 2e-6
UPDATES = 6
CONFIG = [*TINY, "net_arch=64,64", "batch_size=64", "target_update=cycle"]


def _model(options: list[str], learn: int = 300, method: str = "ddpg-her-mgr",
           folders: tuple[Path, ...] = ()):
    config = apply_overrides(get_profile("smoke"), [*CONFIG, *options])
    env = make_env("push", "p1", config, mgr=True, noise_std=0.0, seed=0)
    model = build_model(parse_method(method), config, env, 0, list(folders))
    model.learn(learn, callback=NormalizerCallback())
    return model


def _steps(model) -> float:
    return float(next(iter(model.critic.optimizer.state_dict()["state"].values()))["step"])


def _weights(model) -> list[torch.Tensor]:
    return [p.detach().clone() for p in model.policy.parameters()]


# DMF's variants run through the translation of their fused modules: the paper's terms with
# each branch normalised by its primitive (B: the first primitive's critic), frozen branches,
# a fused critic, per-term layer norm with the max term, the run's own normaliser.
DMF = {"dmf3-mgr-B": ("dmf3-mgr", ["dmf_critic_init=primitive"]),
       "dmf2-frozen": ("dmf2-mgr", ["dmf_freeze_branches=true"]),
       "dmf2-fused-critic": ("dmf2-mgr", ["dmf_critic_init=fused"]),
       "dmf2-layer-norm-max": ("dmf2-mgr", ["dmf_term_norm=layer", "dmf_terms=sum,max,fc"]),
       "dmf2-run-norm": ("dmf2-mgr", ["dmf_branch_norm=target"])}
CASES = {"quick-recipe": ("ddpg-her-mgr", []),
         "action-penalty": ("ddpg-her-mgr", ["action_l2=1", "clip_return=false"]), **DMF}


@pytest.fixture(scope="module")
def primitives(tmp_path_factory: pytest.TempPathFactory) -> tuple[Path, ...]:
    config = apply_overrides(get_profile("smoke"), CONFIG)
    return tuple(untrained_primitives(config, tmp_path_factory.mktemp("primitives"), 3))


# The fast tier keeps plain DDPG and B; the other DMF variants run in the full suite.
@pytest.mark.parametrize("case", [
    pytest.param(name, marks=pytest.mark.slow) if name in DMF and name != "dmf3-mgr-B"
    else name for name in CASES])
def test_a_jax_cycle_equals_the_eager_updates_within_rounding(
        case: str, primitives: tuple[Path, ...]) -> None:
    method, options = CASES[case]
    folders = primitives[:parse_method(method).n_primitives]
    eager = _model(options, method=method, folders=folders)
    jax_model = _model(options, method=method, folders=folders)
    start = _weights(eager)
    assert all(torch.equal(a, b) for a, b in zip(start, _weights(jax_model)))  # the same start
    stacked = eager.replay_buffer.sample_batches(64, UPDATES)
    steps_before = _steps(eager)
    eager_losses = []
    for batch, features in zip(split_batches(stacked, UPDATES),
                               _BatchFeatures.of(eager, stacked).split(UPDATES)):
        eager._n_updates += 1
        eager_losses.append(eager.gradient_step(batch, features))
    jax_model.use_jax_update()
    critic_losses, actor_losses = jax_model.jax_update(
        _BatchFeatures.of(jax_model, stacked), stacked, UPDATES)
    assert critic_losses.tolist() == pytest.approx([c for c, _ in eager_losses], rel=1e-4)
    assert actor_losses.tolist() == pytest.approx([a for _, a in eager_losses], rel=1e-4)
    worst = max((a - b).abs().max().item()
                for a, b in zip(eager.policy.parameters(), jax_model.policy.parameters()))
    assert worst <= TOLERANCE
    moved = max((a - b).abs().max().item() for a, b in zip(eager.policy.parameters(), start))
    assert moved > 100 * worst, "the updates changed the weights far beyond the rounding"
    for optimizer in ("actor", "critic"):
        ours = getattr(jax_model, optimizer).optimizer.state_dict()["state"]
        theirs = getattr(eager, optimizer).optimizer.state_dict()["state"]
        assert ours.keys() == theirs.keys()
        for key in ours:
            assert float(ours[key]["step"]) == float(theirs[key]["step"]) == \
                steps_before + UPDATES
            for moment in ("exp_avg", "exp_avg_sq"):
                assert torch.allclose(ours[key][moment], theirs[key][moment], atol=1e-6)
    # An eager update after the cycle continues from the state the cycle wrote back.
    batch = eager.replay_buffer.sample(64)
    eager._n_updates += 1
    jax_model._n_updates += 1
    assert jax_model.jax_update is not None
    jax_model.jax_update = None
    assert jax_model.gradient_step(batch)[0] == pytest.approx(eager.gradient_step(batch)[0],
                                                              rel=1e-4)


@pytest.mark.slow
def test_one_seed_trains_the_same_weights_twice() -> None:
    def trained():
        model = _model([], learn=0)
        model.use_jax_update()
        model.learn(600, callback=NormalizerCallback())
        assert model._n_updates > 0
        return _weights(model)

    a, b = trained(), trained()
    assert all(torch.equal(x, y) for x, y in zip(a, b))


def test_learner_jax_refuses_what_it_does_not_implement(tmp_path: Path) -> None:
    from dmfbench.experiments.spec import make_spec

    smoke = get_profile("smoke")
    with pytest.raises(ValueError, match="learner=jax runs DDPG"):
        resolve_learner(apply_overrides(smoke, ["learner=jax", "algo=td3"]), "cpu")
    with pytest.raises(ValueError, match="target_update=cycle"):
        resolve_learner(apply_overrides(smoke, ["learner=jax", "target_update=step"]), "cpu")
    assert resolve_learner(apply_overrides(smoke, ["learner=jax"]), "cpu") == "jax"
    for method in ("tl-mgr", "dmf3-mgr"):
        spec = make_spec(method, "push", "env-1", 0, "smoke", ["learner=jax"])
        assert spec.config.learner == "jax"


@pytest.mark.parametrize("learner", ["auto", "jax"])
def test_auto_takes_the_next_learner_where_jax_cannot_run_a_module(learner: str) -> None:
    # A user's own method whose actor holds a module JAX has no translation of (LeakyReLU),
    # in a run long enough for auto to take JAX.
    config = apply_overrides(get_profile("smoke"), [*CONFIG, "checkpoints=25000",
                                                    f"learner={learner}"])
    assert resolve_learner(config, "cpu") == "jax"
    env = make_env("push", "p1", config, mgr=True, noise_std=0.0, seed=0)
    model: Any = build_model(parse_method("ddpg-her-mgr"), config, env, 0, [])
    model.actor.mu[1] = torch.nn.LeakyReLU()
    said: list[str] = []
    if learner == "jax":  # asked for by name: the run fails with the reason
        with pytest.raises(LearnerUnsupported, match="cannot run the actor's LeakyReLU"):
            use_learner(model, config, "cpu", said.append)
        return
    taken = use_learner(model, config, "cpu", said.append)
    assert taken == resolve_learner(config, "cpu", refused=["jax"]) != "jax"
    assert model.jax_update is None
    assert len(said) == 1 and "LeakyReLU" in said[0] and "next learner" in said[0]


# Starts JAX as a run does (one torch thread), runs a cycle-sized jitted loop, and prints the
# names of XLA's Eigen pool threads and whether every thread may still use the process's CPUs.
_THREADS = """
import os, torch
torch.set_num_threads(1)
before = os.sched_getaffinity(0)
from dmfbench.rl.jax_update import import_jax
jax = import_jax()
jnp = jax.numpy
a = jnp.full((256, 256), 0.01)
jax.jit(lambda a: jax.lax.fori_loop(0, 40, lambda i, x: jnp.tanh(x @ a), a))(a).block_until_ready()
tasks = os.listdir("/proc/self/task")
names = [open(f"/proc/self/task/{t}/comm").read().strip() for t in tasks]
print(sum(n.startswith("tf_XLAEigen") for n in names),
      all(os.sched_getaffinity(int(t)) == before for t in tasks))
"""


@pytest.mark.skipif(not hasattr(__import__("os"), "sched_getaffinity"),
                    reason="CPU affinity is Linux's")
def test_a_one_thread_run_gets_one_xla_thread_and_keeps_its_cpus() -> None:
    # XLA sizes its pool from the CPUs the process may use: on a machine of several CPUs
    # a pool of one each is what keeps two runs on two cores from delaying each other.
    import subprocess
    import sys

    out = subprocess.run([sys.executable, "-c", _THREADS], capture_output=True, text=True,
                         check=True, timeout=120).stdout.split()
    assert int(out[0]) <= 1 and out[1] == "True", out
