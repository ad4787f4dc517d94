"""Headless rendering of variants; skipped only where no OpenGL backend exists."""

from __future__ import annotations

import ctypes.util
import os
import subprocess
import sys
from pathlib import Path
from typing import Any

import pytest

HAVE_GL = bool(os.environ.get("MUJOCO_GL") or os.environ.get("DISPLAY")
               or ctypes.util.find_library("OSMesa") or ctypes.util.find_library("EGL"))


@pytest.mark.slow
@pytest.mark.skipif(not HAVE_GL, reason="no OpenGL backend (install libosmesa6 or EGL)")
def test_render_writes_png(tmp_path: Path) -> None:
    out = tmp_path / "bread.png"
    # A fresh process: MuJoCo chooses its GL backend at import time.
    result = subprocess.run([sys.executable, "-m", "dmfbench.cli", "envs", "render", "env-1",
                             "--task", "push", "-o", str(out), "--width", "160",
                             "--height", "120"], capture_output=True, text=True, timeout=120)
    assert result.returncode == 0, result.stderr
    from PIL import Image

    image = Image.open(out)
    assert image.size == (160, 120)
    pixels = list(image.convert("RGB").getdata())
    assert len(set(pixels)) > 50, "a real scene has many colours"


@pytest.mark.slow
@pytest.mark.skipif(not HAVE_GL, reason="no OpenGL backend (install libosmesa6 or EGL)")
def test_rollout_gif_of_a_trained_run(tmp_path: Path, library: Path) -> None:
    from dmfbench.experiments.runs import execute
    from dmfbench.experiments.spec import make_spec

    from .conftest import TINY

    spec = make_spec("dmf2-mgr", "push", "env-1", 0, "smoke", TINY)
    folder, _ = execute(spec, library, log=lambda _: None)
    out = tmp_path / "rollout.gif"
    result = subprocess.run([sys.executable, "-m", "dmfbench.cli", "render", "--run", str(folder),
                             "-o", str(out)], capture_output=True, text=True, timeout=300)
    assert result.returncode == 0, result.stderr
    from PIL import Image

    gif: Any = Image.open(out)  # a GIF's frame count is no ImageFile's
    assert gif.n_frames == 50  # one 50-step episode
    assert gif.info["duration"] == 40  # milliseconds: 25 frames a second, not 0


@pytest.mark.slow
@pytest.mark.skipif(not HAVE_GL, reason="no OpenGL backend (install libosmesa6 or EGL)")
def test_evaluate_writes_an_mp4(tmp_path: Path, library: Path) -> None:
    from dmfbench.experiments.runs import execute
    from dmfbench.experiments.spec import make_spec

    from .conftest import TINY

    folder, _ = execute(make_spec("ddpg-her", "push", "env-1", 0, "smoke", TINY), tmp_path,
                        log=lambda _: None)
    out = tmp_path / "episodes.mp4"
    result = subprocess.run([sys.executable, "-m", "dmfbench.cli", "evaluate", "--run",
                             str(folder), "-n", "1", "--video", str(out)],
                            capture_output=True, text=True, timeout=300)
    assert result.returncode == 0, result.stderr
    assert out.stat().st_size > 10_000 and out.read_bytes()[4:8] == b"ftyp"


def test_missing_osmesa_is_one_line(tmp_path: Path, monkeypatch: pytest.MonkeyPatch) -> None:
    from typer.testing import CliRunner

    from dmfbench.cli import app

    monkeypatch.setenv("MUJOCO_GL", "osmesa")
    monkeypatch.setattr(ctypes.util, "find_library", lambda name: None)
    result = CliRunner().invoke(app, ["envs", "render", "env-1", "-o", str(tmp_path / "x.png")])
    assert result.exit_code == 2
    lines = [ln for ln in result.output.splitlines() if ln.strip()]
    assert len(lines) == 1 and "MUJOCO_GL=osmesa" in lines[0] and "libosmesa6" in lines[0]


@pytest.mark.slow
def test_a_gl_backend_that_cannot_start_is_one_line(tmp_path: Path, library: Path) -> None:
    """A backend MuJoCo cannot start here (GLFW without a display) once raised mujoco.FatalError
    from `render --run`, `evaluate --video` and `envs render`: each is now a one-line error,
    exit 2, with no file written."""
    from dmfbench.experiments.runs import execute
    from dmfbench.experiments.spec import make_spec

    from .conftest import TINY

    folder, _ = execute(make_spec("ddpg-her", "push", "env-1", 0, "smoke", TINY), library,
                        log=lambda _: None)
    env = {k: v for k, v in os.environ.items() if k not in ("DISPLAY", "PYOPENGL_PLATFORM")}
    env["MUJOCO_GL"] = "glfw"
    for args in (["render", "--run", str(folder), "-o", str(tmp_path / "r.gif")],
                 ["evaluate", "--run", str(folder), "-n", "1", "--video", str(tmp_path / "e.gif")],
                 ["envs", "render", "env-1", "-o", str(tmp_path / "v.png")]):
        result = subprocess.run([sys.executable, "-m", "dmfbench.cli", *args], capture_output=True,
                                text=True, timeout=300, env=env)
        if result.returncode == 0:
            pytest.skip("GLFW renders here")
        assert result.returncode == 2, result.stderr
        assert "Traceback" not in result.stderr and "rendering failed" in result.stderr, \
            result.stderr
        errors = [ln for ln in result.stderr.splitlines() if ln.startswith("error:")]
        assert len(errors) == 1, result.stderr
    assert not list(tmp_path.iterdir())
