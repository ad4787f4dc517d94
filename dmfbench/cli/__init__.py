"""The ``dmfbench`` command line: parses arguments and delegates to the library's wings.

One module per command group (``envs``, ``primitives``, ``runs``, ``results``, ``host``) registers its
commands on :data:`app` (``app.py``); shared option types and the one-line error wrapper are in
``options.py``. Each command imports its wing when it runs, so that ``dmfbench --help`` and
``status`` start without loading torch.
"""

from __future__ import annotations

# Importing the command modules registers their commands, in the order ``--help`` lists them.
from dmfbench.cli import runs  # noqa: F401

# isort: split
from dmfbench.cli import results  # noqa: F401

# isort: split
from dmfbench.cli import envs, primitives  # noqa: F401

# isort: split
from dmfbench.cli import host  # noqa: F401
from dmfbench.cli.app import app


def main() -> None:
    """Entry point of the ``dmfbench`` script."""
    app()


__all__ = ["app", "main"]
