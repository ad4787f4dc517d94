"""What produced a record: the code version, the CPU and its vector ISA, the BLAS.

Float results depend on all of them, so every run, primitive and matrix records them.
"""

from __future__ import annotations

import contextlib
import functools
import hashlib
import platform
import re
import subprocess
from pathlib import Path

from dmfbench import __version__


def isa_flags() -> list[str]:
    """The vector instruction sets of this CPU that change float results and speed (AVX2,
    AVX-512, AMX), as /proc/cpuinfo names them; empty where the system does not say."""
    wanted = ("avx2", "fma", "avx512f", "avx512_bf16", "avx512_fp16", "amx_tile", "amx_bf16")
    with contextlib.suppress(OSError):
        for line in Path("/proc/cpuinfo").read_text().splitlines():
            if line.startswith("flags"):
                flags = set(line.split(":", 1)[1].split())
                return [f for f in wanted if f in flags]
    return []


@functools.cache
def blas_version() -> str:
    """The BLAS torch's CPU GEMMs run on, as its build names it (MKL's version line, or the
    BLAS_INFO build setting): a float result depends on it as much as on the CPU."""
    import torch  # here, not at the top: ``status`` reads the code version without torch

    config = torch.__config__.show()
    for line in config.splitlines():
        if "Math Kernel Library" in line or "OpenBLAS" in line:
            return line.strip(" -")
    found = re.search(r"BLAS_INFO=([^,\s]+)", config)
    return found.group(1) if found else "unknown"


@functools.cache
def code_version() -> str:
    """Package version plus the git commit of the source tree when there is one.

    Read once per process (the first run it trains calls it), so a long run records the code it
    loaded, not a commit made while it was training."""
    return source_version(Path(__file__).resolve().parent.parent)  # the dmfbench package


@functools.cache
def code_digest() -> str:
    """A hash of the dmfbench package's files as this process found them (read once, like
    :func:`code_version`): equal in two processes exactly when they import the same code,
    whatever commit either checkout's HEAD names (a commit of docs moves HEAD, not the code)."""
    package = Path(__file__).resolve().parent.parent
    digest = hashlib.sha256()
    for path in sorted(package.rglob("*")):
        if path.is_file() and "__pycache__" not in path.parts:
            digest.update(f"{path.relative_to(package).as_posix()}\0".encode())
            digest.update(hashlib.sha256(path.read_bytes()).digest())
    return digest.hexdigest()[:12]


@functools.cache
def cpu_model() -> str:
    """The CPU's model name (``platform.processor()`` is empty on Linux), so a run's wall time
    can be read against the machine that spent it; '' when the system does not say."""
    with contextlib.suppress(OSError):
        for line in Path("/proc/cpuinfo").read_text().splitlines():
            if line.startswith("model name"):
                return " ".join(line.split(":", 1)[1].split())
    return platform.processor()


def source_version(package_dir: Path) -> str:
    """``<version>+g<commit>`` for the git checkout holding ``package_dir``, ``.dirty`` appended
    when files under ``package_dir`` have uncommitted changes; the bare version outside git.

    Only the package's own files count: the learning harness rewrites tracked CSVs under
    ``docs/``, which must not mark the runs that follow as trained by modified code."""
    def git(*args: str) -> str:
        return subprocess.run(["git", *args], capture_output=True, text=True, timeout=5,
                              cwd=package_dir).stdout.strip()

    try:
        commit = git("rev-parse", "--short", "HEAD")
        dirty = git("status", "--porcelain", "--untracked-files=no", "--", ".")
    except (OSError, subprocess.SubprocessError):
        commit, dirty = "", ""
    if not commit:
        return __version__
    return f"{__version__}+g{commit}{'.dirty' if dirty else ''}"
