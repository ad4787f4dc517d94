"""Saving and loading policies without pickle: safetensors weights plus JSON metadata.

``model.safetensors`` holds the policy's ``state_dict`` (normaliser statistics included) and
``model.json`` what is needed to rebuild it. Loading never unpickles: a file that is not valid
safetensors (a pickle put in its place, say) is refused with an error naming it.
"""

from __future__ import annotations

import json
import os
import tempfile
from pathlib import Path
from typing import Any

import torch
from safetensors import SafetensorError
from safetensors.torch import load_file, save_file

from dmfbench.rl.policy_files import META, WEIGHTS
from dmfbench.safe_io import RecordError, atomic_write_text, load_json_object


class ModelFileError(ValueError):
    """A model file is missing, truncated, corrupted or not what dmfbench writes."""


def save_policy(policy: torch.nn.Module, folder: Path, meta: dict[str, Any]) -> None:
    """Write ``folder/model.safetensors`` and ``folder/model.json`` atomically."""
    folder.mkdir(parents=True, exist_ok=True)
    # Clone: the policy shares one normaliser between actor and critic, and safetensors refuses
    # tensors that share memory.
    state = {k: v.detach().cpu().clone().contiguous() for k, v in policy.state_dict().items()}
    fd, tmp = tempfile.mkstemp(dir=folder, prefix=".weights.", suffix=".tmp")
    os.close(fd)
    try:
        save_file(state, tmp, metadata={"format": "dmfbench-policy-v1"})
        os.replace(tmp, folder / WEIGHTS)
    except BaseException:
        Path(tmp).unlink(missing_ok=True)
        raise
    atomic_write_text(folder / META, json.dumps(meta, indent=2, sort_keys=True))


def load_state(folder: Path) -> tuple[dict[str, torch.Tensor], dict[str, Any]]:
    """Read a saved policy's tensors and metadata; never unpickles anything."""
    weights, meta_path = folder / WEIGHTS, folder / META
    for path in (weights, meta_path):
        if not path.is_file():
            raise ModelFileError(f"{path}: missing")
    try:
        state = load_file(str(weights))
    except (SafetensorError, OSError, ValueError, RuntimeError) as exc:
        raise ModelFileError(f"{weights}: not a valid safetensors file ({exc}); "
                             "dmfbench never unpickles weights") from None
    try:
        meta = load_json_object(meta_path)
    except (RecordError, OSError) as exc:
        raise ModelFileError(str(exc)) from None
    return state, meta
