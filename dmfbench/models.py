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

WEIGHTS = "model.safetensors"
META = "model.json"


class ModelFileError(ValueError):
    """A model file is missing, truncated, corrupted or not what dmfbench writes."""


def _umask() -> int:
    mask = os.umask(0)
    os.umask(mask)
    return mask


def atomic_write_text(path: Path, text: str) -> None:
    """Write text to ``path`` via a temporary file and rename, so readers never see half a file.
    An ``OSError`` (a full disk, say) names the path it could not write. A path that is a device
    or a pipe (``/dev/stdout``, ``/dev/null``) is written as it is, never replaced by a file; a
    link is replaced, never written through. The file gets the umask's permissions."""
    if path.exists() and not path.is_symlink() and not path.is_file() and not path.is_dir():
        try:
            with open(path, "w") as handle:
                handle.write(text)
            return
        except OSError as exc:
            raise OSError(exc.errno, f"cannot write {path}: {exc.strerror or exc}") from None
    try:
        path.parent.mkdir(parents=True, exist_ok=True)
        fd, tmp = tempfile.mkstemp(dir=path.parent, prefix=f".{path.name}.", suffix=".tmp")
        os.fchmod(fd, 0o666 & ~_umask())  # mkstemp's 0600 would hide results from a group
    except OSError as exc:
        raise OSError(exc.errno, f"cannot write {path}: {exc.strerror or exc}") from None
    try:
        with os.fdopen(fd, "w") as handle:
            handle.write(text)
            handle.flush()
            os.fsync(handle.fileno())
        os.replace(tmp, path)
    except OSError as exc:
        Path(tmp).unlink(missing_ok=True)
        raise OSError(exc.errno, f"cannot write {path}: {exc.strerror or exc}") from None
    except BaseException:
        Path(tmp).unlink(missing_ok=True)
        raise


def open_no_follow(path: Path, flags: int) -> int:
    """``os.open`` that refuses a symbolic link (a results folder may come from anyone: a link
    planted where a lock or a log belongs must not make dmfbench write through it); a link is
    a one-line error naming the path."""
    try:
        return os.open(path, flags | os.O_NOFOLLOW, 0o666)
    except OSError as exc:
        if path.is_symlink():
            raise OSError(exc.errno, f"{path} is a link; the files of a results folder must be "
                                     "plain files (remove the link)") from None
        raise OSError(exc.errno, f"cannot write {path}: {exc.strerror or exc}") from None


def append_text(path: Path, text: str) -> None:
    """Append to a plain file (a log), never through a link."""
    with os.fdopen(open_no_follow(path, os.O_WRONLY | os.O_APPEND | os.O_CREAT), "a") as handle:
        handle.write(text)


def ensure_writable(folder: Path) -> Path:
    """Create ``folder`` if needed and prove a file can be written there; a one-line error if not."""
    try:
        folder.mkdir(parents=True, exist_ok=True)
        with tempfile.NamedTemporaryFile(dir=folder, prefix=".write-test."):
            pass
    except OSError as exc:
        raise ValueError(f"results folder {folder} is not writable: {exc.strerror or exc}") from None
    return folder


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
        meta = json.loads(meta_path.read_text())
    except (json.JSONDecodeError, UnicodeDecodeError) as exc:
        raise ModelFileError(f"{meta_path}: not valid JSON ({exc})") from None
    if not isinstance(meta, dict):
        raise ModelFileError(f"{meta_path}: expected a JSON object")
    return state, meta
