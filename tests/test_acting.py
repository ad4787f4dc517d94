"""``acting=numpy`` (``dmfbench.rl.acting``): the actor's forward pass on numpy views of its
tensors gives the modules' actions up to float rounding for DMF's options, follows weights
changed in place, leaves an actor it cannot compute to its modules, and trains deterministically."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest
import torch
from torch import nn

from dmfbench.rl.config import apply_overrides, get_profile
from dmfbench.rl.methods import parse_method
from dmfbench.rl.normalize import NormalizerCallback
from dmfbench.rl.training import build_model, make_env, untrained_primitives

from .conftest import TINY


def _model(method: str, options: list[str], folder: Path, seed: int = 0):
    config = apply_overrides(get_profile("smoke"), [*TINY, "acting=numpy", *options])
    parsed = parse_method(method)
    folders = untrained_primitives(config, folder, parsed.n_primitives)
    return build_model(parsed, config, make_env("push", "env-1", config, mgr=True,
                                                noise_std=0.0, seed=seed), seed, folders)


@pytest.mark.parametrize("method, options", [
    ("ddpg-her", []),
    ("dmf3-mgr", []),
    ("dmf3-mgr", ["dmf_terms=sum,product,fc,max", "dmf_term_norm=layer"]),
    ("dmf2-mgr", ["dmf_branch_norm=target", "dmf_freeze_branches=true", "dmf_terms=sum,fc"]),
])
def test_numpy_acting_gives_the_modules_actions(method: str, options: list[str],
                                                tmp_path: Path) -> None:
    """With weights and statistics far from their initial values, on inputs the normalisers
    clip: the actions of the modules up to float rounding (and not their bits: the products
    are OpenBLAS's), also after a weight changed in place; an actor with a module that has no
    forward pass on arrays acts through its modules, bit for bit."""
    model = _model(method, options, tmp_path)
    policy, generator = model.policy, torch.Generator().manual_seed(0)
    assert policy.acting == "numpy"
    with torch.no_grad():
        for tensor in policy.actor.parameters():
            tensor.add_(torch.randn(tensor.shape, generator=generator) * 0.05)
        for name, tensor in policy.actor.named_buffers():
            noise = torch.randn(tensor.shape, generator=generator)
            if name.endswith(".mean"):
                tensor.add_(noise)
            elif name.endswith(".std"):
                tensor.mul_(torch.exp(0.3 * noise))
    rng = np.random.default_rng(0)
    batch = {k: rng.normal(scale=3.0, size=(512, *v.shape[1:])).astype(np.float32)
             for k, v in model.env.reset().items()}

    def modules() -> np.ndarray:
        with torch.no_grad():
            return policy.actor(policy.obs_to_tensor(batch)[0]).numpy()

    last = [layer for layer in policy.actor.mu if isinstance(layer, nn.Linear)][-1]
    for _ in range(2):
        output = policy.actor_output(batch)
        assert output is not None and policy._no_array_forward == ()  # numpy acted
        actions, expected = output[0], modules()
        assert actions.dtype == np.float32 and actions.shape == expected.shape
        np.testing.assert_allclose(actions, expected, rtol=1e-5, atol=2e-6)
        assert actions.std() > 0.01  # actions that differ, not tanh's saturation
        with torch.no_grad():  # as an optimiser step does: in place
            last.weight.mul_(-1.0)
    policy.actor.mu[-1] = nn.Hardtanh()  # no forward pass on arrays: the modules act
    output = policy.actor_output(batch)
    assert output is not None and policy._no_array_forward == (policy.actor.mu,)
    assert np.array_equal(output[0], modules())


def test_numpy_acting_trains_deterministically_and_differs_from_torch_in_rounding(
        tmp_path: Path) -> None:
    """Two runs of one seed with ``acting=numpy`` train the same weights bit for bit; the
    default ``acting=torch`` trains other bits (the actions differ in their last bits), and
    ``acting`` at its default leaves a run's identity as it was."""

    def trained(options: list[str]) -> list[torch.Tensor]:
        model = _model("dmf2-mgr", options, tmp_path)
        model.learn(260, callback=NormalizerCallback())
        return [p.detach().clone() for p in model.policy.parameters()]

    first, second, torch_acting = trained([]), trained([]), trained(["acting=torch"])
    assert all(torch.equal(a, b) for a, b in zip(first, second))
    assert not all(torch.equal(a, b) for a, b in zip(first, torch_acting))
    assert max(float((a - b).abs().max()) for a, b in zip(first, torch_acting)) < 0.05
    default = apply_overrides(get_profile("smoke"), ["acting=torch"])
    assert "acting" not in default.identity_dict()
    assert apply_overrides(get_profile("smoke"), ["acting=numpy"]).digest() != default.digest()
