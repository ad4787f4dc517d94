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
from typing import Any

from dmfbench import __version__
from dmfbench.rl.mkl_shim import shim_loaded


@functools.cache
def _cpuinfo() -> str:
    """``/proc/cpuinfo``'s text, read once a process: '' where the system has none."""
    with contextlib.suppress(OSError):
        return Path("/proc/cpuinfo").read_text()
    return ""


def isa_flags() -> list[str]:
    """The vector instruction sets of this CPU that change float results and speed (AVX2,
    AVX-512, AMX), as /proc/cpuinfo names them; empty where the system does not say."""
    wanted = ("avx2", "fma", "avx512f", "avx512_bf16", "avx512_fp16", "amx_tile", "amx_bf16")
    for line in _cpuinfo().splitlines():
        if line.startswith("flags"):
            flags = set(line.split(":", 1)[1].split())
            return [f for f in wanted if f in flags]
    return []


# How a record's BLAS says the oneMKL shim was loaded (dmfbench/rl/mkl_shim.py).
SHIM_NOTE = "Intel code paths forced (mkl_serv_intel_cpu_true preloaded: dmfbench mkl-shim)"


@functools.cache
def blas_version() -> str:
    """The BLAS torch's CPU GEMMs run on, as its build names it (MKL's version line, or the
    BLAS_INFO build setting): a float result depends on it as much as on the CPU."""
    import torch  # here, not at the top: ``status`` reads the code version without torch

    config = torch.__config__.show()
    blas = next((line.strip(" -") for line in config.splitlines()
                 if "Math Kernel Library" in line or "OpenBLAS" in line), None)
    if blas is None:
        found = re.search(r"BLAS_INFO=([^,\s]+)", config)
        blas = found.group(1) if found else "unknown"
    # Other kernels, other float rounding: a run with the shim says so (mkl_shim.py).
    return f"{blas}; {SHIM_NOTE}" if shim_loaded() else blas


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
    for line in _cpuinfo().splitlines():
        if line.startswith("model name"):
            return " ".join(line.split(":", 1)[1].split())
    return platform.processor()


# The cores of the CPUs these results were measured on, and their neighbours, by vendor, family
# and model as /proc/cpuinfo numbers them: a VM's model name alone may not tell them apart
# ("AMD EPYC" was a Zen 2 on one machine and a Zen 3 on the next), and speed and float results
# follow the core. For reading only: a record stores the numbers, so a core named here later
# names older records too; one not listed shows its numbers alone.
CORES = {
    ("AuthenticAMD", 23, 1): "Zen", ("AuthenticAMD", 23, 8): "Zen+",
    ("AuthenticAMD", 23, 49): "Zen 2", ("AuthenticAMD", 23, 113): "Zen 2",
    ("AuthenticAMD", 25, 1): "Zen 3", ("AuthenticAMD", 25, 33): "Zen 3",
    ("AuthenticAMD", 25, 17): "Zen 4", ("AuthenticAMD", 25, 160): "Zen 4c",
    ("AuthenticAMD", 26, 2): "Zen 5",
    ("GenuineIntel", 6, 85): "Skylake-SP or Cascade Lake", ("GenuineIntel", 6, 106): "Ice Lake-SP",
    ("GenuineIntel", 6, 143): "Sapphire Rapids", ("GenuineIntel", 6, 207): "Emerald Rapids",
    ("GenuineIntel", 6, 173): "Granite Rapids",
}
_CPU_ID = re.compile(r"([A-Za-z]{1,16}) family ([0-9]{1,3}) model ([0-9]{1,3})")


def cpu_identity_of(cpuinfo: str) -> str:
    """``AuthenticAMD family 23 model 49``: the vendor, family and model of the first processor
    that ``/proc/cpuinfo``'s text lists; '' where it does not say them (another architecture)."""
    fields: dict[str, str] = {}
    for line in cpuinfo.splitlines():
        if not line.strip() and fields:
            break  # the end of the first processor's block
        key, _, value = line.partition(":")
        fields.setdefault(key.strip(), value.strip())
    vendor, family, model = (fields.get(k, "") for k in ("vendor_id", "cpu family", "model"))
    text = f"{vendor} family {family} model {model}"
    return text if _CPU_ID.fullmatch(text) else ""


def cpu_identity() -> str:
    """This machine's :func:`cpu_identity_of`."""
    return cpu_identity_of(_cpuinfo())


def host_cpu() -> dict[str, Any]:
    """The CPU fields of a record's ``host``: the model name, the core's numbers, the ISA."""
    return {"cpu": cpu_model(), "cpu_id": cpu_identity(), "isa": isa_flags()}


def cpu_label(host: object) -> str:
    """How the CPU a record's ``host`` names is shown and compared: ``AMD EPYC (family 23 model
    49: Zen 2)``, the model name alone for records made before they carried the core's numbers,
    '' where it names none. A record is data: a field that is not what dmfbench writes is left
    out."""
    if not isinstance(host, dict):
        return ""
    said_name = host.get("cpu")
    name = said_name if isinstance(said_name, str) else ""
    found = _core_of(host)
    if found is None:
        return name
    vendor, family, model = found.group(1), int(found.group(2)), int(found.group(3))
    core = CORES.get((vendor, family, model))
    numbers = f"family {family} model {model}" + (f": {core}" if core else "")
    return f"{name} ({numbers})" if name else f"{vendor} {numbers}"


def names_core(host: object) -> bool:
    """Whether a record's ``host`` names the CPU's core (vendor, family and model), as records
    have since 2026-12-25; before, the model name alone, which one name shares across cores."""
    return _core_of(host) is not None


def _core_of(host: object) -> re.Match[str] | None:
    """The vendor, family and model a record's ``host`` gives as ``cpu_id``, None where it gives
    none or something dmfbench does not write."""
    said = host.get("cpu_id") if isinstance(host, dict) else None
    return _CPU_ID.fullmatch(said) if isinstance(said, str) else None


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
