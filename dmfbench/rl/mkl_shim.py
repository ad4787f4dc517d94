"""oneMKL's Intel code paths on an AMD CPU: a one-line shared library that, preloaded with
``LD_PRELOAD``, answers oneMKL's vendor check with "Intel", so torch's GEMMs take the kernels
oneMKL keeps for Intel CPUs (AVX-512 where the core has it) instead of its generic ones.

Why: oneMKL picks its kernels by vendor as well as by ISA. On an AMD EPYC Zen 5 with AVX-512,
torch's fp32 GEMM at 256 x 256 x 256 ran at ~85 GFLOP/s on one core, and with the shim at
~182; plain SB3 and dmfbench's torch learners trained 1.4-1.6x the env steps per second
(docs/PERFORMANCE.md, "oneMKL's Intel code paths on an AMD CPU"). The function it replaces,
``mkl_serv_intel_cpu_true``, is oneMKL's own and undocumented, so the shim is opt in: dmfbench
never loads it by itself, and every run record says whether it was loaded
(``versions.blas``), since the kernels' float rounding differs.

    LD_PRELOAD=$(dmfbench mkl-shim) dmfbench grid ...
"""

from __future__ import annotations

import ctypes
import hashlib
import os
import shutil
import subprocess
import tempfile
from pathlib import Path

from dmfbench.rl.cache import cache_root

SYMBOL = "mkl_serv_intel_cpu_true"
SOURCE = f"int {SYMBOL}(void) {{ return 1; }}\n"


class ShimError(OSError):
    """The shim cannot be built here (no C compiler, or it failed)."""


def shim_library(cache: Path | None = None) -> Path:
    """The shim's path, compiled on first use with the C compiler (``$CC``, else ``cc`` or
    ``gcc``) into ``mkl-shim/`` of dmfbench's cache (``$DMFBENCH_CACHE``, default
    ``~/.cache/dmfbench``); its name carries the source's digest, so a changed source is a new
    file, and a half-written one is never found (compiled beside it, then renamed)."""
    folder = (cache or cache_root()) / "mkl-shim"
    digest = hashlib.sha256(SOURCE.encode()).hexdigest()[:12]
    library = folder / f"libdmfbench_mkl_intel_{digest}.so"
    if library.is_file():
        return library
    compiler = next((found for name in (os.environ.get("CC"), "cc", "gcc")
                     if name and (found := shutil.which(name))), None)
    if compiler is None:
        raise ShimError("no C compiler found ($CC, cc, gcc): the shim is compiled from one line "
                        "of C; install one (apt-get install gcc)")
    folder.mkdir(parents=True, exist_ok=True)
    with tempfile.TemporaryDirectory(dir=folder) as scratch:
        source, built = Path(scratch) / "shim.c", Path(scratch) / library.name
        source.write_text(SOURCE)
        done = subprocess.run([compiler, "-shared", "-fPIC", "-O2", "-o", str(built),
                               str(source)], capture_output=True, text=True)
        if done.returncode != 0 or not built.is_file():
            detail = (done.stderr.strip().splitlines() or ["no output"])[-1]
            raise ShimError(f"{compiler} could not build the shim: {detail}")
        os.replace(built, library)
    return library


def shim_loaded() -> bool:
    """Whether this process runs with a preloaded library that answers oneMKL's vendor check
    with "Intel": torch keeps oneMKL inside its own library, out of the global symbol scope, so
    the symbol is found there only where ``LD_PRELOAD`` (or another global library) put it."""
    try:
        check = getattr(ctypes.CDLL(None), SYMBOL, None)  # the global scope: main, preloads
    except OSError:  # no dynamic loader to ask (not Linux)
        return False
    if check is None:
        return False
    check.restype = ctypes.c_int
    return bool(check() == 1)


__all__ = ["SOURCE", "SYMBOL", "ShimError", "shim_library", "shim_loaded"]
