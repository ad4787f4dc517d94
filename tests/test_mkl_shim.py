"""The oneMKL shim (``dmfbench mkl-shim``): built once with the C compiler, seen by the process
it is preloaded into, named in the record's BLAS, and torch's numbers equal to those without it
up to float rounding (other kernels, the same products)."""

from __future__ import annotations

import json
import os
import shutil
import subprocess
import sys
from pathlib import Path

import pytest
from typer.testing import CliRunner

from dmfbench.cli import app
from dmfbench.experiments.provenance import SHIM_NOTE
from dmfbench.rl.mkl_shim import shim_library, shim_loaded

needs_compiler = pytest.mark.skipif(
    not any(shutil.which(name) for name in ("cc", "gcc")),
    reason="the shim is compiled from C: no C compiler (cc, gcc) on this machine")

# A GEMM, an MLP's forward and backward on fixed inputs, and what the process says of itself.
PROBE = """
import json, torch
from dmfbench.experiments.provenance import blas_version
from dmfbench.rl.mkl_shim import shim_loaded
torch.manual_seed(0)
torch.set_num_threads(1)
a, b = torch.randn(256, 256), torch.randn(256, 256)
net = torch.nn.Sequential(torch.nn.Linear(31, 256), torch.nn.ReLU(), torch.nn.Linear(256, 4))
loss = net(torch.randn(256, 31)).pow(2).mean()
loss.backward()
print(json.dumps({"loaded": shim_loaded(), "blas": blas_version(),
                  "gemm": (a @ b).flatten()[:64].tolist(), "loss": loss.item(),
                  "grad": net[0].weight.grad.flatten()[:64].tolist()}))
"""


def _probe(preload: Path | None) -> dict:
    env = {**os.environ, "LD_PRELOAD": str(preload) if preload else ""}
    done = subprocess.run([sys.executable, "-c", PROBE], capture_output=True, text=True,
                          env=env, timeout=300)
    assert done.returncode == 0, done.stderr[-2000:]
    return json.loads(done.stdout.strip().splitlines()[-1])


@needs_compiler
def test_the_shim_is_built_once_into_the_cache(tmp_path: Path) -> None:
    library = shim_library(tmp_path)
    assert library.parent == tmp_path / "mkl-shim" and library.is_file()
    assert library.name.startswith("libdmfbench_mkl_intel_") and library.suffix == ".so"
    built = library.stat().st_mtime_ns
    assert shim_library(tmp_path) == library and library.stat().st_mtime_ns == built
    assert sorted(p.name for p in library.parent.iterdir()) == [library.name]  # no scratch left


@needs_compiler
@pytest.mark.slow
def test_a_preloaded_shim_is_seen_named_in_the_blas_and_changes_only_rounding(
        tmp_path: Path) -> None:
    assert not shim_loaded()  # the test process runs without it
    plain_run, shimmed = _probe(None), _probe(shim_library(tmp_path))
    assert not plain_run["loaded"] and SHIM_NOTE not in plain_run["blas"]
    assert shimmed["loaded"] and shimmed["blas"].endswith(f"; {SHIM_NOTE}")
    for key in ("gemm", "grad"):
        assert shimmed[key] == pytest.approx(plain_run[key], rel=1e-4, abs=1e-5)
    assert shimmed["loss"] == pytest.approx(plain_run["loss"], rel=1e-5)


@needs_compiler
def test_the_command_prints_the_path_alone_and_names_a_missing_compiler(tmp_path: Path) -> None:
    runner = CliRunner()
    done = runner.invoke(app, ["mkl-shim"], env={"DMFBENCH_CACHE": str(tmp_path / "a")})
    assert done.exit_code == 0, done.output
    assert Path(done.stdout.strip()).is_file()  # stdout: the path, for LD_PRELOAD=$(...)
    # No compiler and nothing built yet: a one-line error that says what to install, exit 2.
    empty = tmp_path / "bin"
    empty.mkdir()
    refused = runner.invoke(app, ["mkl-shim"], env={
        "DMFBENCH_CACHE": str(tmp_path / "b"), "CC": "", "PATH": str(empty)})
    assert refused.exit_code == 2
    assert "no C compiler found" in refused.output and "install one" in refused.output
    assert not (tmp_path / "b" / "mkl-shim").exists() or \
        not any((tmp_path / "b" / "mkl-shim").iterdir())
