"""Resumable training state: everything a run needs to continue from its last checkpoint.

A snapshot is taken at each checkpoint (an episode boundary) into ``state-<label>/``: the policy
(safetensors), the optimisers (``torch.load(weights_only=True)``-safe), the replay buffer (``.npz``
of plain numeric arrays, read with ``allow_pickle=False``), every RNG (numpy global, Python,
torch, the env's, its action space's, MGR's noise, the random-action draw) and the simulator state
(JSON). ``state.json`` is then switched atomically to the new folder, so a crash at any point leaves
the previous snapshot intact. Nothing is unpickled on load.
"""

from __future__ import annotations

import hashlib
import json
import random
import shutil
from pathlib import Path
from typing import Any

import mujoco
import numpy as np
import torch
from safetensors.torch import load_file, save_file

from .models import ModelFileError, atomic_write_text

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


def _rng_state(generator: np.random.Generator) -> dict:
    return dict(generator.bit_generator.state)


def _set_rng(generator: np.random.Generator, state: dict) -> None:
    generator.bit_generator.state = state


def _sha256(path: Path) -> str:
    return hashlib.sha256(path.read_bytes()).hexdigest()


def save_snapshot(model: OffPolicy, run_folder: Path, label: int) -> Path:
    """Write a snapshot of ``model`` (and its env) after checkpoint ``label``."""
    folder = run_folder / f"state-{label}"
    if folder.exists():
        shutil.rmtree(folder)
    folder.mkdir(parents=True)
    policy = {k: v.detach().cpu().clone().contiguous() for k, v in model.policy.state_dict().items()}
    save_file(policy, str(folder / "policy.safetensors"))
    optimisers = {name: getattr(model.policy, name).optimizer.state_dict()
                  for name in ("actor", "critic") if hasattr(model.policy, name)}
    if getattr(model, "ent_coef_optimizer", None) is not None:
        optimisers["ent_coef"] = model.ent_coef_optimizer.state_dict()
        optimisers["log_ent_coef"] = {"value": model.log_ent_coef.detach().clone()}
    torch.save(optimisers, folder / "optimizers.pt")

    buffer = model.replay_buffer
    upto = buffer.buffer_size if buffer.full else buffer.pos
    arrays: dict[str, np.ndarray] = {}
    for key in buffer.observations:
        arrays[f"obs.{key}"] = buffer.observations[key][:upto]
        arrays[f"next_obs.{key}"] = buffer.next_observations[key][:upto]
    for name in ("actions", "rewards", "dones", "timeouts", "ep_start", "ep_length"):
        arrays[name] = getattr(buffer, name)[:upto]
    arrays["current_ep_start"] = buffer._current_ep_start
    if hasattr(buffer.infos, "values"):
        arrays["goal_free"] = buffer.infos.values[:upto]
    for key, value in model._last_obs.items():
        arrays[f"last_obs.{key}"] = value
    arrays["last_episode_starts"] = model._last_episode_starts
    np.savez(folder / "buffer.npz", **arrays)  # type: ignore[arg-type]  # numpy's stub

    env = _unwrap_env(model)
    base = env.unwrapped
    physics = np.zeros(mujoco.mj_stateSize(base.model, mujoco.mjtState.mjSTATE_INTEGRATION))
    mujoco.mj_getState(base.model, base.data, physics, mujoco.mjtState.mjSTATE_INTEGRATION)
    mgr = _find(env, "noise_rng")
    explore = getattr(model, "_explore_rng", None)
    torch.save({"torch": torch.get_rng_state()}, folder / "torch_rng.pt")
    np_state: tuple[Any, ...] = tuple(np.random.get_state(legacy=True))
    state = {
        "label": label,
        "num_timesteps": model.num_timesteps, "episode_num": model._episode_num,
        "n_updates": getattr(model, "_n_updates", 0),
        "buffer_pos": buffer.pos, "buffer_full": buffer.full,
        "numpy_global": [np_state[0], np_state[1].tolist(), *np_state[2:]],
        "python_random": [random.getstate()[0], list(random.getstate()[1]), random.getstate()[2]],
        "env_rng": _rng_state(base.np_random),
        "action_space_rng": _rng_state(env.action_space.np_random),
        "model_action_space_rng": _rng_state(model.action_space.np_random),
        "mgr_rng": _rng_state(mgr.noise_rng) if mgr is not None else None,
        "explore_rng": _rng_state(explore) if explore is not None else None,
        "physics": physics.tolist(), "goal": base.goal.tolist(),
    }
    atomic_write_text(folder / "state.json", json.dumps(state))
    files = {p.name: _sha256(p) for p in sorted(folder.iterdir())}
    previous = read_pointer(run_folder)
    atomic_write_text(run_folder / POINTER, json.dumps({"folder": folder.name, "label": label,
                                                        "sha256": files}))
    if previous and previous["folder"] != folder.name:
        shutil.rmtree(run_folder / previous["folder"], ignore_errors=True)
    return folder


def read_pointer(run_folder: Path) -> dict | None:
    """The current snapshot's pointer record, or None when there is no (readable) one."""
    try:
        pointer = json.loads((run_folder / POINTER).read_text())
    except (OSError, json.JSONDecodeError):
        return None
    return pointer if isinstance(pointer, dict) and "folder" in pointer else None


def load_snapshot(model: OffPolicy, run_folder: Path) -> int:
    """Restore ``model`` (built afresh with the run's config) from the run's snapshot; return the
    checkpoint label it was taken at. Every file's hash is checked first."""
    pointer = read_pointer(run_folder)
    if pointer is None:
        raise ModelFileError(f"{run_folder / POINTER}: no snapshot to resume from")
    folder = run_folder / pointer["folder"]
    for name, digest in pointer["sha256"].items():
        path = folder / name
        if not path.is_file() or _sha256(path) != digest:
            raise ModelFileError(f"{path}: snapshot file missing or corrupted")
    state = json.loads((folder / "state.json").read_text())
    model.policy.load_state_dict(load_file(str(folder / "policy.safetensors")), strict=True)
    optimisers = torch.load(folder / "optimizers.pt", weights_only=True)
    for name in ("actor", "critic"):
        if name in optimisers:
            getattr(model.policy, name).optimizer.load_state_dict(optimisers[name])
    if "ent_coef" in optimisers:
        with torch.no_grad():
            model.log_ent_coef.copy_(optimisers["log_ent_coef"]["value"])
        model.ent_coef_optimizer.load_state_dict(optimisers["ent_coef"])

    buffer = model.replay_buffer
    with np.load(folder / "buffer.npz", allow_pickle=False) as arrays:
        upto = len(arrays["actions"])
        for key in buffer.observations:
            buffer.observations[key][:upto] = arrays[f"obs.{key}"]
            buffer.next_observations[key][:upto] = arrays[f"next_obs.{key}"]
        for name in ("actions", "rewards", "dones", "timeouts", "ep_start", "ep_length"):
            getattr(buffer, name)[:upto] = arrays[name]
        buffer._current_ep_start[:] = arrays["current_ep_start"]
        if "goal_free" in arrays.files:
            buffer.infos.values[:upto] = arrays["goal_free"]
        last_obs = {key[len("last_obs."):]: arrays[key].copy() for key in arrays.files
                    if key.startswith("last_obs.")}
        last_starts = arrays["last_episode_starts"].copy()
    buffer.pos, buffer.full = int(state["buffer_pos"]), bool(state["buffer_full"])

    # The env must have been reset once (gymnasium's order checks); then its state is replaced.
    vec_env = model.get_env()
    vec_env.reset()
    env = _unwrap_env(model)
    base = env.unwrapped
    physics = np.asarray(state["physics"], dtype=np.float64)
    mujoco.mj_setState(base.model, base.data, physics, mujoco.mjtState.mjSTATE_INTEGRATION)
    mujoco.mj_forward(base.model, base.data)
    base.goal = np.asarray(state["goal"])
    _set_rng(base.np_random, state["env_rng"])
    _set_rng(env.action_space.np_random, state["action_space_rng"])
    _set_rng(model.action_space.np_random, state["model_action_space_rng"])
    mgr = _find(env, "noise_rng")
    if mgr is not None and state["mgr_rng"] is not None:
        _set_rng(mgr.noise_rng, state["mgr_rng"])
    if getattr(model, "_explore_rng", None) is not None and state["explore_rng"] is not None:
        _set_rng(model._explore_rng, state["explore_rng"])
    kind, keys, *rest = state["numpy_global"]
    np.random.set_state((kind, np.asarray(keys, dtype=np.uint32), *rest))
    version, internal, gauss = state["python_random"]
    random.setstate((version, tuple(internal), gauss))
    torch.set_rng_state(torch.load(folder / "torch_rng.pt", weights_only=True)["torch"])

    model._last_obs = last_obs
    model._last_episode_starts = last_starts
    model.num_timesteps = int(state["num_timesteps"])
    model._episode_num = int(state["episode_num"])
    if hasattr(model, "_n_updates"):
        model._n_updates = int(state["n_updates"])
    return int(state["label"])
