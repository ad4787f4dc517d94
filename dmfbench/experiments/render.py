"""Headless pictures of variants (like the paper's Fig. 4) and rollouts of trained policies.

MuJoCo picks its OpenGL backend when it is first imported, so :func:`choose_gl_backend` runs before
that: it keeps ``MUJOCO_GL`` if set, else uses GLFW when a display exists, else OSMesa or EGL when
their libraries are installed (``apt-get install libosmesa6`` gives OSMesa).
"""

from __future__ import annotations

import contextlib
import ctypes.util
import gc
import os
import sys
from pathlib import Path
from typing import Any

import numpy as np

from dmfbench.envs import get_task, get_variant

# A close view of the workspace, the way Fig. 4 shows the object on the table.
CLOSE_CAMERA = {"distance": 1.1, "azimuth": 150.0, "elevation": -30.0}


MIN_PIXELS, MAX_PIXELS = 16, 4096


class RenderUnavailable(RuntimeError):
    """No OpenGL backend can render here."""


def choose_gl_backend() -> str:
    """Select and export an OpenGL backend for MuJoCo; raise if there is none."""
    chosen = os.environ.get("MUJOCO_GL")
    if chosen:
        library = {"osmesa": "OSMesa", "egl": "EGL"}.get(chosen.lower())
        if library and not ctypes.util.find_library(library):
            raise RenderUnavailable(
                f"MUJOCO_GL={chosen} but lib{library} is not installed"
                + (" (apt-get install libosmesa6)" if library == "OSMesa" else "")
                + "; install it, or unset MUJOCO_GL to let dmfbench pick EGL or OSMesa")
        return chosen
    if "mujoco" in sys.modules:
        return "default"  # too late to choose; MuJoCo uses what it found
    if os.environ.get("DISPLAY"):
        return "glfw"
    for backend, library in (("osmesa", "OSMesa"), ("egl", "EGL")):
        if ctypes.util.find_library(library):
            os.environ["MUJOCO_GL"] = backend
            os.environ.setdefault("PYOPENGL_PLATFORM", backend)
            return backend
    raise RenderUnavailable("no OpenGL backend for headless rendering: install OSMesa "
                            "(apt-get install libosmesa6) or EGL, or set MUJOCO_GL")


def release(env: Any) -> None:
    """Close an env that renders and free its GL context now: left to the interpreter's exit,
    MuJoCo's OSMesa context frees itself after its library is gone and prints a traceback."""

    if env is None:
        return
    renderer = getattr(env.unwrapped, "mujoco_renderer", None)
    with contextlib.suppress(Exception):  # a renderer that never started cannot close
        env.close()
    if renderer is not None:  # drop the viewers, so that their __del__ runs now
        renderer._viewers.clear()
        renderer.viewer = None
    gc.collect()


def camera(task: str) -> dict[str, Any]:
    """The close camera on a task's workspace."""

    spec = get_task(task)
    lookat = np.array([*spec.workspace_centre, spec.table_top + 0.05])
    # Towards the goal region where it is offset from the start (slide's, 40 cm ahead).
    lookat[:2] += 0.625 * np.asarray(spec.target_offset[:2])
    return {**CLOSE_CAMERA, "lookat": lookat}


def render_variant(task: str, name: str, path: Path, width: int = 640, height: int = 480,
                   seed: int = 0) -> Path:
    """Write a PNG of the variant after a seeded reset (goal marked in red)."""
    for option, pixels in (("--width", width), ("--height", height)):
        if not MIN_PIXELS <= pixels <= MAX_PIXELS:  # GLFW aborts the process on -5
            raise ValueError(f"{option} {pixels}: give {MIN_PIXELS} to {MAX_PIXELS} pixels")
    if not 0 <= seed < 2**32:
        raise ValueError(f"--episode-seed {seed}: give 0 to {2**32 - 1:,}")

    variant = get_variant(task, name)  # an unknown name is a one-line error, before any GL
    choose_gl_backend()
    import gymnasium as gym
    from PIL import Image

    env = None
    try:
        env = gym.make(variant.gym_id, render_mode="rgb_array", width=width, height=height,
                       default_camera_config=camera(task))
        env.reset(seed=seed)
        frame = env.render()
    except Exception as exc:  # MuJoCo raises plain errors when the GL context fails
        raise RenderUnavailable(f"rendering failed with MUJOCO_GL={os.environ.get('MUJOCO_GL')}: "
                                f"{str(exc).splitlines()[0] if str(exc) else type(exc).__name__}"
                                ) from None
    finally:
        release(env)
    path.parent.mkdir(parents=True, exist_ok=True)
    Image.fromarray(np.asarray(frame)).save(path)
    return path


