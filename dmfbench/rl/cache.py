"""dmfbench's cache of what a machine builds once and keeps between processes: inductor's
compiled update graphs, the oneMKL shim. Torch-free, so a command that only names a path starts
without loading torch."""

from __future__ import annotations

import os
from pathlib import Path


def cache_root() -> Path:
    """``$DMFBENCH_CACHE``, default ``~/.cache/dmfbench``."""
    return Path(os.environ.get("DMFBENCH_CACHE", Path.home() / ".cache" / "dmfbench"))


__all__ = ["cache_root"]
