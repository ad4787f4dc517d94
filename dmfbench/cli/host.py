"""``dmfbench mkl-shim``: what this machine can do for speed that dmfbench leaves to the user."""

from __future__ import annotations

import typer

from dmfbench.cli.app import app, err_console
from dmfbench.cli.options import plain, user_errors


@app.command("mkl-shim")
@user_errors
def mkl_shim_command() -> None:
    """Print the path of a one-line library that, preloaded, makes torch's oneMKL take its Intel
    code paths on an AMD CPU (AVX-512 where the core has it): on a Zen 5, 1.4-1.6x the env
    steps/s of plain SB3 and the torch learners (docs/PERFORMANCE.md). Opt in, undocumented by
    Intel; each run's record says it was loaded. Built once with the C compiler.

    Example: LD_PRELOAD=$(dmfbench mkl-shim) dmfbench grid --profile quick -o results
    """
    from dmfbench.experiments.provenance import cpu_identity
    from dmfbench.rl.mkl_shim import shim_library

    library = shim_library()
    if not cpu_identity().startswith("AuthenticAMD"):
        # stderr: stdout stays the path alone, for $(...)
        err_console.print(plain(f"note: this CPU is not AMD's ({cpu_identity() or 'unknown'}): "
                                "oneMKL takes its Intel code paths here already, and the shim "
                                "changes nothing"), highlight=False, soft_wrap=True)
    typer.echo(str(library))
