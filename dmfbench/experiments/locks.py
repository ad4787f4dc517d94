"""Folder locks: one process trains a folder at a time, and a lock dies with its process."""

from __future__ import annotations

import contextlib
import fcntl
import os
from collections.abc import Iterator
from contextlib import contextmanager
from pathlib import Path
from typing import IO

from dmfbench.experiments.exits import FolderLocked
from dmfbench.safe_io import open_no_follow

LOCK = ".lock"


@contextmanager
def folder_lock(folder: Path) -> Iterator[None]:
    """Hold an exclusive lock on a run folder; :class:`FolderLocked` if another process has it.
    A folder this call created and that holds nothing but the lock afterwards (the run failed
    before writing anything) is removed, so a bad input never leaves an empty run folder."""
    created, handle = _acquire(folder)
    try:
        yield
    finally:
        # Cleaned up while the lock is still held: a process waiting for the folder then finds
        # its lock file gone when it gets the lock, and starts again (``_acquire``).
        try:
            if created and {p.name for p in folder.iterdir()} <= {LOCK}:
                (folder / LOCK).unlink(missing_ok=True)
                with contextlib.suppress(OSError):
                    folder.rmdir()
        finally:
            handle.close()


def _acquire(folder: Path) -> tuple[bool, IO[str]]:
    """Lock ``folder/.lock`` (making the folder if need be): (whether this call made the
    folder, the open lock file). The lock counts only while that file is still the one at the
    path: a holder that made the folder removes both when it ends with nothing written, and a
    process that was waiting for it may lock the removed file in between; it then tries again."""
    while True:
        if folder.is_symlink():
            raise ValueError(f"{folder} is a link; dmfbench never trains through a link inside "
                             "a results folder (remove it, or name the real folder)")
        created = not folder.exists()
        try:
            folder.mkdir(parents=True, exist_ok=True)
        except FileExistsError:
            if os.path.lexists(folder):
                raise  # not a folder (a file in its place): nothing to lock
            continue  # there as mkdir looked, gone as it checked: its holder just removed it
        # Held for the duration of the block; a planted link is refused, never truncated through.
        try:
            handle = os.fdopen(open_no_follow(folder / LOCK, os.O_RDWR | os.O_CREAT), "a+")
        except FileNotFoundError:
            continue  # the folder went between mkdir and open
        try:
            fcntl.flock(handle.fileno(), fcntl.LOCK_EX | fcntl.LOCK_NB)
        except BlockingIOError:
            handle.close()
            raise FolderLocked(f"{folder} is being trained by another process (lock held); "
                               "wait for it or stop it first") from None
        held = os.fstat(handle.fileno())
        try:
            current = os.stat(folder / LOCK, follow_symlinks=False)
        except FileNotFoundError:
            current = None
        if current is None or (current.st_dev, current.st_ino) != (held.st_dev, held.st_ino):
            handle.close()
            continue
        handle.seek(0)
        handle.truncate()
        handle.write(str(os.getpid()))
        handle.flush()
        return created, handle


def is_locked(folder: Path) -> bool:
    """Whether some process holds the folder's lock right now."""
    return lock_held(folder / LOCK)


def lock_held(path: Path) -> bool:
    """Whether some process holds an exclusive ``flock`` on ``path`` right now (a lock dies with
    its process, so a crashed holder never reads as alive, and a reused PID cannot fool it)."""
    if not path.is_file():
        return False
    with open(path) as handle:
        try:
            fcntl.flock(handle.fileno(), fcntl.LOCK_EX | fcntl.LOCK_NB)
        except BlockingIOError:
            return True
        fcntl.flock(handle.fileno(), fcntl.LOCK_UN)
    return False
