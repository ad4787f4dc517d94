"""Acting on the CPU in numpy (``acting=numpy``): the actor's forward pass without torch.

At every env step the actor maps one observation to one action. Through its modules that is
~25 torch calls for DMF-3's actor (three normalisers, three branches, Eq. 2's terms, the MLP
above them), each costing more in dispatch than in arithmetic on 28-768 floats; with MuJoCo's
step between two calls the dispatch code also leaves the core's caches (on a Zen 2 EPYC, ~1 ms
an env step in a training loop). Here the same forward pass runs on numpy views of the same
tensors, in float32. Its matrix products are OpenBLAS's, which sum in another order than
torch's: the actions equal the modules' up to float rounding (``tests/test_acting.py``), so a
run acting this way learns differently in the last bits, as ``learner=jax`` does; ``acting=
torch`` (the default) keeps SB3's bits.

Each module runs by the function registered for its exact type (:func:`runs`; the fusion's
live beside its modules in :mod:`dmfbench.rl.fusion`), looked up at every call, as are its
tensors (each tensor's numpy view is kept on it and made again where its memory moves): an
optimiser step, a loaded snapshot, a learner that writes the weights back or a module swapped
for another is always what acts. A module without one raises :class:`NoArrayForward`, and the
policy acts through its modules.
"""

from __future__ import annotations

import functools
from collections.abc import Callable, Sequence
from typing import Any, TypeVar

import numpy as np
import torch
from torch import nn

from dmfbench.rl.normalize import RunningNormalizer

Forward = Callable[[Any, Any], Any]  # (module, float32 array or list of them) -> array
M = TypeVar("M", bound=nn.Module)

_FORWARDS: dict[type[nn.Module], Forward] = {}


class NoArrayForward(TypeError):
    """A module of a type without a forward pass on arrays (the caller uses the module's)."""


def runs(kind: type[M]) -> Callable[[Callable[[M, Any], Any]], Callable[[M, Any], Any]]:
    """Register the forward pass on arrays of a module of exactly ``kind`` (a subclass may
    compute something else, so it registers its own)."""
    def register(forward: Callable[[M, Any], Any]) -> Callable[[M, Any], Any]:
        _FORWARDS[kind] = forward
        return forward
    return register


def run(module: nn.Module, x: Any) -> Any:
    """``module(x)`` on float32 arrays; :class:`NoArrayForward` for a module in it that has no
    forward pass on arrays."""
    forward = _FORWARDS.get(type(module))
    if forward is None:
        raise NoArrayForward(f"no forward pass on arrays for {type(module).__name__}")
    return forward(module, x)


def array(tensor: torch.Tensor | None) -> np.ndarray:
    """A CPU tensor's values as an array that shares its memory: made once and kept on the
    tensor (``detach().numpy()`` costs ~3 us, a dozen times an env step), made again where
    the tensor's memory is no longer the view's (``.to()`` or a copy of the module)."""
    assert tensor is not None
    kept = tensor.__dict__.get("_numpy_view")
    if kept is None or kept[0] != tensor.data_ptr() or kept[1].shape != tensor.shape:
        kept = tensor.__dict__["_numpy_view"] = (tensor.data_ptr(), tensor.detach().numpy())
    return kept[1]


def layer_norm(x: np.ndarray, eps: float = 1e-5) -> np.ndarray:
    """``F.layer_norm`` over the last axis without weights: biased variance, ``eps`` 1e-5."""
    centred = x - x.mean(axis=-1, keepdims=True)
    return centred / np.sqrt((centred * centred).mean(axis=-1, keepdims=True) + np.float32(eps))


class FoldedNames:
    """The torch calls :data:`~dmfbench.rl.fusion_terms.TERMS` makes, on a few (batch, d)
    arrays: ``stack(h).sum(0)`` as ``h_1 + h_2 + ...``, likewise ``prod`` and ``amax``; ~1 us
    each where ``np.stack(h).sum(0)`` is ~14."""

    def __init__(self, arrays: Sequence[np.ndarray] = ()) -> None:
        self.arrays = list(arrays)

    def stack(self, arrays: Sequence[np.ndarray]) -> FoldedNames:
        return FoldedNames(arrays)

    def sum(self, axis: int) -> np.ndarray:
        assert axis == 0
        return functools.reduce(np.add, self.arrays)

    def prod(self, axis: int) -> np.ndarray:
        assert axis == 0
        return functools.reduce(np.multiply, self.arrays)

    def amax(self, axis: int) -> np.ndarray:
        assert axis == 0
        return functools.reduce(np.maximum, self.arrays)

    def cat(self, arrays: Sequence[np.ndarray], dim: int) -> np.ndarray:
        return np.concatenate(list(arrays), axis=dim)


@runs(nn.Sequential)
def _sequential(m: nn.Sequential, x: Any) -> Any:
    for child in m._modules.values():
        assert child is not None
        x = run(child, x)
    return x


@runs(nn.Linear)
def _linear(m: nn.Linear, x: np.ndarray) -> np.ndarray:
    weights = m._parameters  # read without ``nn.Module.__getattr__`` (~1 us a read)
    out = x @ array(weights["weight"]).T
    bias = weights["bias"]
    return out if bias is None else out + array(bias)


@runs(nn.ReLU)
def _relu(m: nn.ReLU, x: np.ndarray) -> np.ndarray:
    return np.maximum(x, np.float32(0))


@runs(nn.Tanh)
def _tanh(m: nn.Tanh, x: np.ndarray) -> np.ndarray:
    return np.tanh(x)


@runs(RunningNormalizer)
def _normalizer(m: RunningNormalizer, x: np.ndarray) -> np.ndarray:
    if not m.enabled:
        return x
    buffers, clip = m._buffers, m.clip
    # torch.clamp's min(max(x, low), high), without np.clip's Python wrapper (~4 us a call)
    return np.minimum(np.maximum((x - array(buffers["mean"])) / array(buffers["std"]), -clip),
                      clip)
