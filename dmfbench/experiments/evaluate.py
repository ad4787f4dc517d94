"""Evaluate a trained run's policy (rl-zoo's "enjoy"): N episodes on its own variant or any
other of its task, deterministic or stochastic, per-episode CSV, optional GIF or MP4.

The policy is rebuilt from the run folder alone (``config.json`` plus the weights): a DMF run's
fusion branches come from its own saved weights, not from the primitive folders it was trained
from, so a moved results folder, a shipped one or a run trained on Ray evaluates the same.
"""

from __future__ import annotations

import csv
import dataclasses
import importlib.util
import io
import json
import os
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import gymnasium as gym
import torch

from dmfbench.envs import get_variant
from dmfbench.experiments.render import RenderUnavailable, camera, choose_gl_backend, release
from dmfbench.experiments.rundir import RunFolder
from dmfbench.experiments.spec import recorded_spec
from dmfbench.rl.algorithms import ALGORITHMS
from dmfbench.rl.fusion import PrimitiveWeights
from dmfbench.rl.mgr import MGRWrapper
from dmfbench.rl.models import load_state
from dmfbench.rl.training import Episode, build_model, rollouts

VIDEO_FPS = 25


@dataclass(frozen=True)
class Evaluation:
    """What ``evaluate_run`` measured."""

    run: str
    task: str
    env: str
    deterministic: bool
    episodes: list[Episode]

    @property
    def success_rate(self) -> float:
        return sum(e.success for e in self.episodes) / max(len(self.episodes), 1)

    def mean(self, field: str) -> float:
        return sum(getattr(e, field) for e in self.episodes) / max(len(self.episodes), 1)

    def to_csv(self) -> str:
        buffer = io.StringIO()
        writer = csv.writer(buffer, lineterminator="\n")
        writer.writerow(["episode", "seed", "success", "sparse_return", "mgr_return", "length"])
        for i, e in enumerate(self.episodes):
            writer.writerow([i, e.seed, f"{e.success:g}", f"{e.sparse_return:.6g}",
                             f"{e.mgr_return:.6g}", e.length])
        return buffer.getvalue()


def _saved_layers(state: dict[str, torch.Tensor], prefixes: tuple[str, ...]
                  ) -> tuple[str, list[tuple[torch.Tensor, torch.Tensor]]]:
    """(prefix, [(weight, bias) of each branch]) of the first of ``prefixes`` in ``state``."""
    prefix = next((p for p in prefixes if f"{p}0.weight" in state), "")
    if not prefix:
        return "", []
    count = len({k[len(prefix):].split(".")[0] for k in state if k.startswith(prefix)})
    return prefix, [(state[f"{prefix}{i}.weight"], state[f"{prefix}{i}.bias"])
                    for i in range(count)]


def _branches(state: dict[str, torch.Tensor], obs_clip: float) -> list[Any]:
    """The fusion's branches as saved in a DMF run's weights (first layers, with
    ``branch_norm=own`` their normalisers, and with a fused critic its Q-networks' branches)."""

    first_layers = dict.fromkeys(a.first_layer for a in ALGORITHMS.values())
    prefix, layers = _saved_layers(state, tuple(
        f"{layer}.{part}" for layer in first_layers for part in ("fusion.branches.", "branches.")))
    norm = prefix.replace("fusion.branches.", "normalizers.")
    critics: list[list[tuple[torch.Tensor, torch.Tensor]]] = []
    while True:
        q = len(critics)
        _, q_layers = _saved_layers(state, (f"critic.qf{q}.0.fusion.branches.",
                                            f"critic.qf{q}.0.branches."))
        if not q_layers:
            break
        critics.append(q_layers)
    out = []
    for i, (weight, bias) in enumerate(layers):
        has_norm = f"{norm}{i}.mean" in state and norm != prefix
        out.append(PrimitiveWeights(
            f"branch{i}", weight, bias,
            state[f"{norm}{i}.mean"] if has_norm else torch.zeros(weight.shape[1]),
            state[f"{norm}{i}.std"] if has_norm else torch.ones(weight.shape[1]), obs_clip,
            critic=tuple(q_layers[i] for q_layers in critics)))
    return out


EVAL_BUFFER = 1000  # transitions: 20 episodes of 50 steps


def load_trained(folder: Path, env_name: str | None = None, render: bool = False,
                 size: tuple[int, int] = (480, 360)) -> tuple[Any, Any, dict[str, Any]]:
    """(model, evaluation env, record) of a complete run folder; the env is the run's variant
    or ``env_name`` of the same task (register user variants first)."""
    run = RunFolder(folder)
    problem = run.problems(need_model=True)
    if problem:
        raise ValueError(f"{folder}: cannot evaluate: {problem}")
    record = run.read_record()
    run_spec = recorded_spec(record)
    config, method = run_spec.config, run_spec.parsed_method
    spec = get_variant(record["task"], env_name or record["env"])
    if (env_name is None or env_name == record["env"]) and isinstance(record.get("variant"), dict):
        changed = _first_difference(record["variant"], json.loads(json.dumps(spec.to_dict())))
        if changed:  # --variants redefined the run's own variant: other physics, same name
            raise ValueError(
                f"{folder}: trained on {record['task']}/{record['env']} as its record defines it; "
                f"the {record['env']} registered now differs ({changed}); give the new "
                "definition another name and evaluate on it with --env NAME")
    kwargs: dict[str, Any] = {}
    if render:
        kwargs = {"render_mode": "rgb_array", "width": size[0], "height": size[1],
                  "default_camera_config": camera(record["task"])}
    env = MGRWrapper(gym.make(spec.gym_id, **kwargs), alpha=config.mgr_alpha, mu=config.mgr_mu,
                     noise_std=0.0)
    state, _ = load_state(folder)

    fused = _branches(state, config.obs_clip) if method.init == "dmf" else None
    # Evaluation never reads the replay buffer: a small one saves building the run's (2 s and
    # ~100 MB for quick's 200k transitions), for the same policy and the same actions.
    small = dataclasses.replace(config, buffer_size=min(config.buffer_size, EVAL_BUFFER))
    model = build_model(method, small, env, 0, (), "cpu", fused=fused)
    model.policy.load_state_dict(state, strict=True)
    return model, env, record


def _first_difference(a: Any, b: Any, where: str = "") -> str:
    """The first field where two JSON values differ, as ``object.mass 0.4 -> 0.8``; '' if none."""
    if isinstance(a, dict) and isinstance(b, dict):
        for key in sorted(set(a) | set(b)):
            found = _first_difference(a.get(key), b.get(key), f"{where}.{key}" if where else key)
            if found:
                return found
        return ""
    if isinstance(a, list) and isinstance(b, list) and len(a) == len(b):
        for i, (x, y) in enumerate(zip(a, b)):
            found = _first_difference(x, y, f"{where}[{i}]")
            if found:
                return found
        return ""
    return "" if a == b else f"{where} {a} -> {b}"


# More episodes than this in one evaluation is a typo (10,000 episodes: an hour of one core).
MAX_EPISODES = 10_000
MAX_EPISODE_SEED = 2**32 - 1


def evaluate_run(folder: Path, env_name: str | None = None, episodes: int = 20,
                 deterministic: bool = True, seed: int = 10_000,
                 video: Path | None = None) -> Evaluation:
    """Run the trained policy for ``episodes`` episodes; with ``video``, record them (GIF or
    MP4, by suffix; needs the render extra and an OpenGL backend)."""
    if not 1 <= episodes <= MAX_EPISODES:
        raise ValueError(f"--episodes {episodes}: give 1 to {MAX_EPISODES:,}")
    if not 0 <= seed <= MAX_EPISODE_SEED - episodes:  # episode i resets with seed + i
        raise ValueError(f"--episode-seed {seed}: give 0 to {MAX_EPISODE_SEED - episodes:,} "
                         "(gymnasium's seeds are 32-bit and unsigned)")
    if video is not None and video.suffix.lower() not in (".gif", ".mp4"):
        raise ValueError(f"--video {video}: give a .gif or .mp4 file")
    if video is not None:  # every part the video needs, before any episode runs

        check_video_writer(video)
        choose_gl_backend()
    model, env, record = load_trained(folder, env_name, render=video is not None)
    frames: list[Any] = []

    def frame() -> None:
        try:
            frames.append(env.render())
        except Exception as exc:  # MuJoCo raises plain errors when the GL context fails

            raise RenderUnavailable(f"--video {video}: rendering failed with MUJOCO_GL="
                                    f"{os.environ.get('MUJOCO_GL')}: {exc}") from None

    try:
        results = rollouts(model, env, episodes, seed_base=seed, deterministic=deterministic,
                           on_frame=frame if video else None)
    finally:

        release(env)
    if video is not None:
        write_video(video, frames)
    return Evaluation(folder.name, record["task"], env_name or record["env"], deterministic,
                      results)


def check_video_writer(path: Path) -> None:
    """A one-line error, before any episode runs, when the writer ``path``'s suffix needs is
    missing: imageio (the render extra) for both, imageio-ffmpeg too for MP4."""

    needed = ["imageio", *(["imageio_ffmpeg"] if path.suffix.lower() == ".mp4" else [])]
    missing = [name for name in needed if importlib.util.find_spec(name) is None]
    if missing:
        package = ", ".join(m.replace("_", "-") for m in missing)
        raise ValueError(f"--video {path}: needs {package} (pip install -e \".[render]\"); a "
                         ".gif needs imageio alone")


def write_video(path: Path, frames: list[Any], fps: int = VIDEO_FPS) -> Path:
    """GIF (frame delay in milliseconds, as imageio's pillow writer reads it) or MP4."""
    import imageio.v2 as imageio

    path.parent.mkdir(parents=True, exist_ok=True)
    if path.suffix.lower() == ".mp4":
        try:
            imageio.mimsave(path, frames, fps=fps, macro_block_size=1)
        except (ImportError, ValueError, RuntimeError) as exc:
            raise ValueError(f"{path}: MP4 needs imageio-ffmpeg (pip install imageio-ffmpeg, in "
                             f"the render extra): {str(exc).splitlines()[0]}") from None
    else:
        imageio.mimsave(path, frames, duration=1000 / fps, loop=0)
    return path


def render_rollout(run_folder: Path, path: Path, episodes: int = 1, seed: int = 10_000,
                   width: int = 480, height: int = 360) -> Path:
    """A GIF or MP4 of a trained run's deterministic policy in its variant (``evaluate`` does
    the rollouts; the run folder alone is enough, wherever it was trained)."""

    evaluate_run(run_folder, episodes=episodes, seed=seed, video=path)
    return path
