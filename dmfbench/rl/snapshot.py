"""Resumable training state: everything a run needs to continue from its last checkpoint.

A snapshot is taken at each checkpoint (an episode boundary) into ``state-<label>/``: the policy
and the optimisers' moments (safetensors; their hyperparameters in JSON), the replay buffer (``.npz``
of plain numeric arrays, read with ``allow_pickle=False``), every RNG (numpy global, Python,
torch, the env's, its action space's, MGR's noise, the random-action draw) and the simulator state
(JSON). ``state.json`` is then switched atomically to the new folder, so a crash at any point leaves
the previous snapshot intact. Nothing is unpickled on load. The pointer also holds the digest of
the checkpoint rows the snapshot continues from, so a resume never builds on rows changed since.
"""

from __future__ import annotations

import hashlib
import json
import random
import re
import shutil
from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import mujoco
import numpy as np
import torch
from safetensors import SafetensorError
from safetensors.torch import load_file, save_file

from dmfbench.rl.models import ModelFileError
from dmfbench.safe_io import RecordError, atomic_write_text, load_json_object

POINTER = "state.json"


# SB3's off-policy algorithms (HerDDPG, TD3, SAC) as a snapshot touches them: their replay buffer,
# optimisers and private RNG and episode fields, which no common SB3 type declares.
OffPolicy = Any


def _unwrap_env(model: OffPolicy) -> Any:
    return model.get_env().envs[0]


def _find(env: Any, attribute: str) -> Any:
    while env is not None:
        if hasattr(env, attribute) and attribute in vars(env):
            return env
        env = getattr(env, "env", None)
    return None


def _rng_state(generator: np.random.Generator) -> dict[str, Any]:
    return dict(generator.bit_generator.state)


def _set_rng(generator: np.random.Generator, state: dict[str, Any]) -> None:
    generator.bit_generator.state = state


def _sha256(path: Path) -> str:
    return hashlib.sha256(path.read_bytes()).hexdigest()


@dataclass(frozen=True)
class Part:
    """One piece of training state kept in ``state.json``: how to read it from a model (as
    JSON) and how to put it back. Parts are restored in order, after the env's first reset."""

    name: str
    get: Callable[[OffPolicy], Any]
    set: Callable[[OffPolicy, Any], None]


def _rng_part(name: str, owner: Callable[[OffPolicy], np.random.Generator | None]) -> Part:
    """A numpy Generator's state; an owner that has none (no MGR, no random actions) gives
    None, which is restored as nothing."""
    def get(model: OffPolicy) -> dict[str, Any] | None:
        generator = owner(model)
        return _rng_state(generator) if generator is not None else None

    def set_(model: OffPolicy, state: dict[str, Any] | None) -> None:
        generator = owner(model)
        if generator is not None and state is not None:
            _set_rng(generator, state)

    return Part(name, get, set_)


def _attribute_part(name: str, attribute: str, kind: Callable[[Any], Any] = int) -> Part:
    def set_(model: OffPolicy, value: Any) -> None:
        if hasattr(model, attribute):
            setattr(model, attribute, kind(value))

    return Part(name, lambda model: kind(getattr(model, attribute, 0)), set_)


def _get_numpy_global(_: OffPolicy) -> list[Any]:
    kind, keys, *rest = tuple(np.random.get_state(legacy=True))
    return [kind, np.asarray(keys).tolist(), *rest]


def _set_numpy_global(_: OffPolicy, state: list[Any]) -> None:
    kind, keys, pos, has_gauss, cached_gaussian = state
    np.random.set_state((str(kind), np.asarray(keys, dtype=np.uint32), int(pos), int(has_gauss),
                         float(cached_gaussian)))


def _get_python_random(_: OffPolicy) -> list[Any]:
    version, internal, gauss = random.getstate()
    return [version, list(internal), gauss]


def _set_python_random(_: OffPolicy, state: list[Any]) -> None:
    version, internal, gauss = state
    random.setstate((version, tuple(internal), gauss))


def _get_physics(model: OffPolicy) -> list[Any]:
    base = _unwrap_env(model).unwrapped
    physics = np.zeros(mujoco.mj_stateSize(base.model, mujoco.mjtState.mjSTATE_INTEGRATION))
    mujoco.mj_getState(base.model, base.data, physics, mujoco.mjtState.mjSTATE_INTEGRATION)
    return physics.tolist()


def _set_physics(model: OffPolicy, physics: list[Any]) -> None:
    base = _unwrap_env(model).unwrapped
    mujoco.mj_setState(base.model, base.data, np.asarray(physics, dtype=np.float64),
                       mujoco.mjtState.mjSTATE_INTEGRATION)
    mujoco.mj_forward(base.model, base.data)


def _set_goal(model: OffPolicy, goal: list[Any]) -> None:
    _unwrap_env(model).unwrapped.goal = np.asarray(goal)


# Everything but the tensors and arrays (policy, optimisers, replay buffer, torch's RNG), which
# have files of their own. The names are state.json's keys.
PARTS: tuple[Part, ...] = (
    _attribute_part("num_timesteps", "num_timesteps"),
    _attribute_part("episode_num", "_episode_num"),
    _attribute_part("n_updates", "_n_updates"),
    Part("buffer_pos", lambda m: int(m.replay_buffer.pos),
         lambda m, pos: setattr(m.replay_buffer, "pos", int(pos))),
    Part("buffer_full", lambda m: bool(m.replay_buffer.full),
         lambda m, full: setattr(m.replay_buffer, "full", bool(full))),
    Part("numpy_global", _get_numpy_global, _set_numpy_global),
    Part("python_random", _get_python_random, _set_python_random),
    Part("physics", _get_physics, _set_physics),
    Part("goal", lambda m: _unwrap_env(m).unwrapped.goal.tolist(), _set_goal),
    _rng_part("env_rng", lambda m: _unwrap_env(m).unwrapped.np_random),
    _rng_part("action_space_rng", lambda m: _unwrap_env(m).action_space.np_random),
    _rng_part("model_action_space_rng", lambda m: m.action_space.np_random),
    _rng_part("mgr_rng", lambda m: getattr(_find(_unwrap_env(m), "noise_rng"), "noise_rng", None)),
    _rng_part("explore_rng", lambda m: getattr(m, "_explore_rng", None)),
)
BUFFER_FIELDS = ("actions", "rewards", "dones", "timeouts", "ep_start", "ep_length")


def _optimisers(model: OffPolicy) -> dict[str, Any]:
    """The optimisers whose state a snapshot keeps, by name (SAC adds its entropy's)."""
    out = {name: getattr(model.policy, name).optimizer for name in ("actor", "critic")
           if hasattr(model.policy, name)}
    if getattr(model, "ent_coef_optimizer", None) is not None:
        out["ent_coef"] = model.ent_coef_optimizer
    return out


def _optimiser_parts(model: OffPolicy) -> tuple[dict[str, torch.Tensor], dict[str, Any]]:
    """The optimisers' state as safetensors (each moment as ``<optimiser>.<param>.<name>``) and
    JSON (their parameter groups and any plain numbers): no pickle, as for the weights."""
    tensors: dict[str, torch.Tensor] = {}
    meta: dict[str, Any] = {}
    for name, optimiser in _optimisers(model).items():
        state = optimiser.state_dict()
        plain: dict[str, dict[str, Any]] = {}
        for index, values in state["state"].items():
            plain[str(index)] = {}
            for key, value in values.items():
                if isinstance(value, torch.Tensor):
                    tensors[f"{name}.{index}.{key}"] = value.detach().cpu().clone().contiguous()
                else:
                    plain[str(index)][key] = value
        meta[name] = {"param_groups": state["param_groups"], "plain": plain}
    if getattr(model, "ent_coef_optimizer", None) is not None:
        tensors["log_ent_coef"] = model.log_ent_coef.detach().cpu().clone()
    return tensors, meta


def _restore_optimisers(model: OffPolicy, tensors: dict[str, torch.Tensor],
                        meta: dict[str, Any]) -> None:
    for name, optimiser in _optimisers(model).items():
        state: dict[int, dict[str, Any]] = {}
        for key, tensor in tensors.items():
            owner, index, field = [*key.split(".", 2), "", ""][:3]
            if owner == name:
                state.setdefault(int(index), {})[field] = tensor
        for index, values in meta[name]["plain"].items():
            state.setdefault(int(index), {}).update(values)
        optimiser.load_state_dict({"state": state, "param_groups": meta[name]["param_groups"]})
    if "log_ent_coef" in tensors:
        with torch.no_grad():
            model.log_ent_coef.copy_(tensors["log_ent_coef"])


def save_snapshot(model: OffPolicy, run_folder: Path, label: int, rows_sha256: str) -> Path:
    """Write a snapshot of ``model`` (and its env) after checkpoint ``label``; ``rows_sha256``
    is the digest of the checkpoint rows up to it (``rundir.rows_digest``). A write that fails
    (a full disk) is an ``OSError`` naming the snapshot's folder."""
    try:
        return _save_snapshot(model, run_folder, label, rows_sha256)
    except SafetensorError as exc:
        raise OSError(None, f"cannot write a snapshot into {run_folder}: {exc}") from None
    except OSError as exc:
        if str(run_folder) in str(exc):
            raise
        raise OSError(exc.errno, f"cannot write a snapshot into {run_folder}: "
                                 f"{exc.strerror or exc}") from None


def _save_snapshot(model: OffPolicy, run_folder: Path, label: int, rows_sha256: str) -> Path:
    folder = run_folder / f"state-{label}"
    if folder.is_symlink() or folder.is_file():
        folder.unlink()  # a link is removed, never followed: nothing outside the run is written
    elif folder.exists():
        shutil.rmtree(folder)
    folder.mkdir(parents=True)
    policy = {k: v.detach().cpu().clone().contiguous() for k, v in model.policy.state_dict().items()}
    save_file(policy, str(folder / "policy.safetensors"))
    tensors, optimisers = _optimiser_parts(model)
    tensors["torch_rng"] = torch.get_rng_state()
    save_file(tensors, str(folder / "optimizers.safetensors"))

    buffer = model.replay_buffer
    upto = buffer.buffer_size if buffer.full else buffer.pos
    arrays: dict[str, np.ndarray] = {}
    for key in buffer.observations:
        arrays[f"obs.{key}"] = buffer.observations[key][:upto]
        arrays[f"next_obs.{key}"] = buffer.next_observations[key][:upto]
    for name in BUFFER_FIELDS:
        arrays[name] = getattr(buffer, name)[:upto]
    arrays["current_ep_start"] = buffer._current_ep_start
    if hasattr(buffer.infos, "values"):
        arrays["goal_free"] = buffer.infos.values[:upto]
    for key, value in model._last_obs.items():
        arrays[f"last_obs.{key}"] = value
    arrays["last_episode_starts"] = model._last_episode_starts
    np.savez(folder / "buffer.npz", **arrays)  # type: ignore[arg-type]  # numpy's stub

    state = {"label": label, "optimisers": optimisers,
             **{part.name: part.get(model) for part in PARTS}}
    atomic_write_text(folder / "state.json", json.dumps(state))
    files = {p.name: _sha256(p) for p in sorted(folder.iterdir())}
    previous = read_pointer(run_folder)  # a valid pointer names a folder inside the run
    atomic_write_text(run_folder / POINTER, json.dumps({"folder": folder.name, "label": label,
                                                        "sha256": files,
                                                        "rows_sha256": rows_sha256}))
    if previous and previous["folder"] != folder.name:
        shutil.rmtree(run_folder / previous["folder"], ignore_errors=True)
    return folder


# The only folder a pointer may name: this run's own snapshot folder of a checkpoint label.
_SNAPSHOT_NAME = re.compile(r"state-[0-9]{1,9}")
# The files a snapshot holds: plain names, no path.
_SNAPSHOT_FILE = re.compile(r"[A-Za-z0-9_.-]{1,64}")


def read_pointer(run_folder: Path) -> dict[str, Any] | None:
    """The current snapshot's pointer record, or None when there is no readable, valid one. A
    results folder can come from anyone: a pointer is valid only when it names this run's own
    ``state-<label>`` folder (a real folder inside it, not a link) and plain file names, so
    that resuming never reads, and replacing a snapshot never deletes, outside the run."""
    try:
        pointer = load_json_object(run_folder / POINTER)
    except (OSError, RecordError):
        return None
    name, files = pointer.get("folder"), pointer.get("sha256", {})
    if not isinstance(pointer.get("label"), int) or not isinstance(pointer.get("rows_sha256"), str):
        return None
    if not isinstance(name, str) or not _SNAPSHOT_NAME.fullmatch(name) or \
            not isinstance(files, dict) or \
            not all(isinstance(f, str) and _SNAPSHOT_FILE.fullmatch(f) and f not in (".", "..")
                    for f in files):
        return None
    folder = run_folder / name
    if folder.is_symlink() or (folder.exists() and not folder.is_dir()):
        return None
    return pointer


def load_snapshot(model: OffPolicy, run_folder: Path) -> int:
    """Restore ``model`` (built afresh with the run's config) from the run's snapshot; return the
    checkpoint label it was taken at. Every file's hash is checked first."""
    pointer = read_pointer(run_folder)
    if pointer is None:
        raise ModelFileError(f"{run_folder / POINTER}: no valid snapshot pointer to resume from "
                             "(it must name this run's own state-<label> folder); run again "
                             "with --restart")
    folder = run_folder / pointer["folder"]
    for name, digest in pointer["sha256"].items():
        path = folder / name
        if not path.is_file() or _sha256(path) != digest:
            raise ModelFileError(f"{path}: snapshot file missing or corrupted")
    try:
        return _restore(model, folder)
    except (KeyError, IndexError, TypeError, ValueError, RuntimeError, OSError,
            SafetensorError) as exc:
        raise ModelFileError(f"{folder}: the snapshot cannot be restored ({type(exc).__name__}: "
                             f"{str(exc)[:200]}); run again with --restart") from None


def _restore(model: OffPolicy, folder: Path) -> int:
    state = load_json_object(folder / "state.json")
    model.policy.load_state_dict(load_file(str(folder / "policy.safetensors")), strict=True)
    tensors = load_file(str(folder / "optimizers.safetensors"))
    _restore_optimisers(model, tensors, state["optimisers"])

    buffer = model.replay_buffer
    with np.load(folder / "buffer.npz", allow_pickle=False) as arrays:
        upto = len(arrays["actions"])
        for key in buffer.observations:
            buffer.observations[key][:upto] = arrays[f"obs.{key}"]
            buffer.next_observations[key][:upto] = arrays[f"next_obs.{key}"]
        for name in BUFFER_FIELDS:
            getattr(buffer, name)[:upto] = arrays[name]
        buffer._current_ep_start[:] = arrays["current_ep_start"]
        if "goal_free" in arrays.files:
            buffer.infos.values[:upto] = arrays["goal_free"]
        model._last_obs = {key[len("last_obs."):]: arrays[key].copy() for key in arrays.files
                           if key.startswith("last_obs.")}
        model._last_episode_starts = arrays["last_episode_starts"].copy()

    # The env must have been reset once (gymnasium's order checks); then its state is replaced.
    model.get_env().reset()
    for part in PARTS:
        part.set(model, state[part.name])
    torch.set_rng_state(tensors["torch_rng"])
    return int(state["label"])
