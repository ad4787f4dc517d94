"""Exit statuses: one table from exceptions to the codes every command and worker uses.

The CLI, a grid's worker processes (``python -m dmfbench.experiments.worker``) and its Ray
tasks all classify an exception with :func:`exit_code`, so a grid reads a worker's status the
same way on every backend. Errors a user can fix (bad input, a file that is not what it should
be, a full disk) print one line; anything else is a bug and keeps its traceback.
"""

from __future__ import annotations

from enum import IntEnum

from dmfbench.experiments.render import RenderUnavailable
from dmfbench.rl.errors import TrainingDiverged


class ExitCode(IntEnum):
    """What a ``dmfbench`` process's exit status means."""

    OK = 0
    FAILED = 1  # a run, job or grid failed; its folder's errors.log has the traceback
    USAGE = 2  # bad input or an unusable file: a one-line error names it, nothing was changed
    SKIPPED = 3  # done, but some folders could not be read and were skipped (each named)
    LOCKED = 75  # EX_TEMPFAIL: another process is training that folder; try again later
    COMPLETE = 76  # the folder was completed by another process: nothing left to do


class FolderLocked(RuntimeError):
    """Another process is training into this folder."""


class AlreadyComplete(RuntimeError):
    """The folder was completed (by another process) before this one got its lock."""


def _table() -> tuple[tuple[type[BaseException], ExitCode], ...]:

    # First match wins: subclasses before their bases.
    return ((FolderLocked, ExitCode.LOCKED), (AlreadyComplete, ExitCode.COMPLETE),
            (TrainingDiverged, ExitCode.FAILED), (RenderUnavailable, ExitCode.USAGE),
            (ValueError, ExitCode.USAGE), (OSError, ExitCode.USAGE))


def exit_code(exc: BaseException) -> ExitCode | None:
    """The exit status for ``exc``, or None for an unexpected exception (a bug: keep its
    traceback)."""
    for kind, code in _table():
        if isinstance(exc, kind):
            return code
    return None
