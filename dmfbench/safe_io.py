"""Reading and writing the files of a results folder that may have come from anyone.

A results folder or a primitive library is something researchers hand each other, so nothing in
one may make dmfbench hang, exhaust memory, or touch anything outside it. The rules, the same
ones archive extractors now keep (Python's ``tarfile`` ``data`` filter, PEP 706):

- **Reads** come only from regular files, at most :data:`MAX_RECORD_BYTES`, opened without
  blocking (a FIFO planted where ``manifest.json`` belongs is refused, not waited on; a device
  such as ``/dev/zero`` is refused, not read until memory runs out), and parsed records are
  nested at most :data:`MAX_DEPTH` deep (a config of 100,000 ``[`` is a one-line error, never a
  ``RecursionError``).
- **Writes** never follow a link: a file is written to a temporary file and renamed over the
  old name (a link there is replaced, not written through); a log or lock is opened with
  ``O_NOFOLLOW``; a folder under a results folder that is a link is refused
  (:func:`refuse_links`). A device or a pipe the user names as an output (``--csv /dev/stdout``)
  is written as it is, never replaced by a file (:func:`write_output`).

Every refusal is a :class:`RecordError` (a ``ValueError``) whose message starts with the path.
"""

from __future__ import annotations

import contextlib
import json
import math
import os
import stat
import sys
import tempfile
from collections.abc import Callable
from pathlib import Path
from typing import Any

import tomllib
import yaml

# The largest record dmfbench writes is a grid's plan (a few MB for thousands of jobs); a variants
# file of 10,000 variants is ~3 MB. Anything beyond this cannot be one of ours.
MAX_RECORD_BYTES = 32 << 20
# dmfbench's own records nest at most 4 levels; variant files 4. The bound leaves room to edit.
MAX_DEPTH = 32


class RecordError(ValueError):
    """A file that cannot be read as a record: not a regular file, too large, not UTF-8 text,
    not parseable, or nested too deep. The message names the path."""


def read_bytes(path: Path, limit: int = MAX_RECORD_BYTES) -> bytes:
    """The bytes of a regular file of at most ``limit`` bytes. ``FileNotFoundError`` when it
    does not exist (callers say what a missing file means); :class:`RecordError` otherwise."""
    try:
        # O_NONBLOCK: opening a FIFO must not wait for a writer that never comes.
        fd = os.open(path, os.O_RDONLY | os.O_NONBLOCK | getattr(os, "O_CLOEXEC", 0))
    except FileNotFoundError:
        raise
    except OSError as exc:
        raise RecordError(f"{path}: cannot be read ({exc.strerror or exc})") from None
    try:
        mode = os.fstat(fd).st_mode
        if not stat.S_ISREG(mode):
            kind = "a folder" if stat.S_ISDIR(mode) else "a device, pipe or socket"
            raise RecordError(f"{path}: is {kind}, not a regular file")
        with os.fdopen(fd, "rb", closefd=False) as handle:
            data = handle.read(limit + 1)
    finally:
        os.close(fd)
    if len(data) > limit:
        raise RecordError(f"{path}: larger than {limit:,} bytes, the most dmfbench reads from "
                          "a file of its kind")
    return data


def read_text(path: Path, limit: int = MAX_RECORD_BYTES) -> str:
    """:func:`read_bytes` decoded as UTF-8."""
    try:
        return read_bytes(path, limit).decode("utf-8")
    except UnicodeDecodeError as exc:
        raise RecordError(f"{path}: not UTF-8 text ({exc.reason} at byte {exc.start})") from None


def check_depth(data: object, path: Path | str, limit: int = MAX_DEPTH) -> None:
    """Refuse a parsed value nested deeper than ``limit`` (walked without recursion)."""
    stack: list[tuple[object, int]] = [(data, 1)]
    while stack:
        value, depth = stack.pop()
        if isinstance(value, dict):
            children: Any = value.values()
        elif isinstance(value, list | tuple):
            children = value
        else:
            continue
        if depth > limit:
            raise RecordError(f"{path}: nested more than {limit} levels deep")
        stack.extend((child, depth + 1) for child in children)


def parse_text(text: str, path: Path | str, parser: Callable[[str], Any], what: str) -> Any:
    """``parser(text)`` with its failures as one-line :class:`RecordError`\\ s naming ``path``:
    malformed input (``what`` names the format), nesting the parser cannot follow, integers
    past Python's digit limit; the result's depth is bounded by :func:`check_depth`."""
    try:
        data = parser(text)
    except RecursionError:
        raise RecordError(f"{path}: nested more than {MAX_DEPTH} levels deep") from None
    except RecordError:
        raise
    except (ValueError, TypeError) as exc:  # JSONDecodeError, TOMLDecodeError, int digit limit
        first = str(exc).splitlines()[0] if str(exc) else type(exc).__name__
        raise RecordError(f"{path}: not valid {what} ({first})") from None
    check_depth(data, path)
    return data


def load_json(path: Path, limit: int = MAX_RECORD_BYTES) -> Any:
    """A JSON record read by the rules above."""
    return parse_text(read_text(path, limit), path, json.loads, "JSON")


def load_json_object(path: Path, limit: int = MAX_RECORD_BYTES) -> dict[str, Any]:
    """:func:`load_json` that must give an object."""
    data = load_json(path, limit)
    if not isinstance(data, dict):
        raise RecordError(f"{path}: expected a JSON object, got {type(data).__name__}")
    return data


def typed(value: Any, kind: type) -> Any:
    """``value`` when it is a finite ``kind`` (an int is a float too; a bool is neither), else
    None: a record's fields are read as data, never trusted to have their types."""
    if isinstance(value, bool) or not isinstance(value, (int, float) if kind is float else kind):
        return None
    if (isinstance(value, int) and abs(value) >= 2 ** 63) or \
            (isinstance(value, float) and not math.isfinite(value)):
        return None
    return float(value) if kind is float else value  # type: ignore[arg-type]  # a number here


def _yaml(text: str, path: Path | str) -> Any:
    """``yaml.safe_load`` that refuses anchors and aliases (no alias bombs) and a key given
    twice in one mapping (YAML would keep the last silently)."""
    class StrictLoader(yaml.SafeLoader):
        def compose_node(self, parent: Any, index: Any) -> Any:
            if self.check_event(yaml.events.AliasEvent) or getattr(
                    self.peek_event(), "anchor", None):
                raise RecordError(f"{path}: YAML anchors and aliases (&name, *name) are not "
                                  "allowed; write each value out")
            return super().compose_node(parent, index)

        def construct_mapping(self, node: Any, deep: bool = False) -> Any:
            seen: set[Any] = set()
            for key_node, _ in node.value:
                key = self.construct_object(key_node, deep=deep)
                if key in seen:
                    raise RecordError(f"{path}: key {str(key)[:60]!r} appears twice in one "
                                      f"table (line {key_node.start_mark.line + 1})")
                seen.add(key)
            return super().construct_mapping(node, deep=deep)

    try:
        return yaml.load(text, Loader=StrictLoader)  # a SafeLoader: no Python objects
    except yaml.YAMLError as exc:
        raise ValueError(str(exc).splitlines()[0]) from None


def load_table(path: Path, limit: int = MAX_RECORD_BYTES) -> dict[str, Any]:
    """A TOML (or, by its suffix, YAML) file of tables, read by the rules above (TOML itself
    refuses a key given twice; the YAML reader here does too)."""
    text = read_text(path, limit)
    if path.suffix.lower() in (".yaml", ".yml"):
        data = parse_text(text, path, lambda t: _yaml(t, path), "YAML") if text.strip() else {}
    else:
        data = parse_text(text, path, tomllib.loads, "TOML")
    if not isinstance(data, dict):
        raise RecordError(f"{path}: expected tables of key = value pairs at the top level")
    return data


# ------------------------------------------------------------------------------------ writing


def _umask() -> int:
    mask = os.umask(0)
    os.umask(mask)
    return mask


def _write_error(path: Path, exc: OSError) -> OSError:
    return OSError(exc.errno, f"cannot write {path}: {exc.strerror or exc}")


def write_output(path: Path, text: str) -> None:
    """Write a file the user named (``--csv FILE``): ``-`` is standard output; a device or a
    pipe (``/dev/stdout``, ``/dev/null``, a shell's ``>(...)``) is written as it is, never
    replaced by a file; anything else as :func:`atomic_write_text`."""
    if str(path) == "-":
        sys.stdout.write(text)
        sys.stdout.flush()
        return
    if path.exists() and not path.is_file() and not path.is_dir():
        try:
            with open(path, "w") as handle:
                handle.write(text)
            return
        except OSError as exc:
            raise _write_error(path, exc) from None
    atomic_write_text(path, text)


def atomic_write_text(path: Path, text: str) -> None:
    """Write a record: text to ``path`` via a temporary file and rename, so readers never see
    half a file. Whatever was at ``path`` (a link, a pipe planted where a record belongs) is
    replaced, never written through. An ``OSError`` (a full disk, say) names the path it could
    not write. The file gets the umask's permissions."""
    atomic_write_bytes(path, text.encode())


def atomic_write_bytes(path: Path, data: bytes) -> None:
    """:func:`atomic_write_text` for bytes."""
    try:
        path.parent.mkdir(parents=True, exist_ok=True)
        fd, tmp = tempfile.mkstemp(dir=path.parent, prefix=f".{path.name}.", suffix=".tmp")
        os.fchmod(fd, 0o666 & ~_umask())  # mkstemp's 0600 would hide results from a group
    except OSError as exc:
        raise _write_error(path, exc) from None
    try:
        with os.fdopen(fd, "wb") as handle:
            handle.write(data)
            handle.flush()
            os.fsync(handle.fileno())
        os.replace(tmp, path)
    except OSError as exc:
        Path(tmp).unlink(missing_ok=True)
        raise _write_error(path, exc) from None
    except BaseException:
        Path(tmp).unlink(missing_ok=True)
        raise


def open_no_follow(path: Path, flags: int) -> int:
    """``os.open`` that refuses a symbolic link (a link planted where a lock or a log belongs
    must not make dmfbench write through it); a link is a one-line error naming the path."""
    try:
        return os.open(path, flags | os.O_NOFOLLOW, 0o666 & ~_umask())
    except OSError as exc:
        if path.is_symlink():
            raise OSError(exc.errno, f"{path} is a link; the files of a results folder must be "
                                     "plain files (remove the link)") from None
        raise _write_error(path, exc) from None


def append_text(path: Path, text: str) -> None:
    """Append to a plain file (a log), never through a link."""
    with os.fdopen(open_no_follow(path, os.O_WRONLY | os.O_APPEND | os.O_CREAT), "a") as handle:
        handle.write(text)


# Weights of the largest network a profile builds are a few MB; a snapshot's buffer is larger but
# never copied.
MAX_COPY_BYTES = 1 << 30


def copy_file(source: Path, destination: Path, limit: int = MAX_COPY_BYTES) -> None:
    """Copy a regular file (never a pipe, device or folder: :class:`RecordError`) to
    ``destination`` through a temporary file and a rename, so a link at the destination is
    replaced, never written through; the copy keeps the source's modification time."""
    try:
        fd = os.open(source, os.O_RDONLY | os.O_NONBLOCK)
    except OSError as exc:
        raise RecordError(f"{source}: cannot be read ({exc.strerror or exc})") from None
    try:
        info = os.fstat(fd)
        if not stat.S_ISREG(info.st_mode):
            raise RecordError(f"{source}: not a regular file")
        if info.st_size > limit:
            raise RecordError(f"{source}: larger than {limit:,} bytes")
        destination.parent.mkdir(parents=True, exist_ok=True)
        out, tmp = tempfile.mkstemp(dir=destination.parent, prefix=f".{destination.name}.",
                                    suffix=".tmp")
        try:
            os.fchmod(out, 0o666 & ~_umask())
            while block := os.read(fd, 1 << 20):
                os.write(out, block)
            os.fsync(out)
            os.close(out)
            os.utime(tmp, ns=(info.st_atime_ns, info.st_mtime_ns))
            os.replace(tmp, destination)
        except BaseException:
            with contextlib.suppress(OSError):
                os.close(out)
            Path(tmp).unlink(missing_ok=True)
            raise
    finally:
        os.close(fd)


def results_folder(path: Path, error: type[ValueError] = ValueError) -> Path:
    """``path`` when it is a folder, else a one-line ``error``: a mistyped ``-r`` would
    otherwise read as a folder with no runs and no primitives."""
    if not path.is_dir():
        what = "is a file, not a folder" if path.exists() else "does not exist"
        raise error(f"results folder {path} {what}")
    return path


def os_error_reason(exc: OSError) -> str:
    """What an OS error says is wrong, in words a user acts on."""
    if isinstance(exc, FileExistsError):
        return "a file is there, where a folder is needed"
    if isinstance(exc, NotADirectoryError):
        return "a part of this path is a file, not a folder"
    if isinstance(exc, PermissionError):
        return "permission denied"
    return exc.strerror or str(exc)


def ensure_writable(folder: Path) -> Path:
    """Create ``folder`` if needed and prove a file can be written there; a one-line error if not."""
    try:
        folder.mkdir(parents=True, exist_ok=True)
        with tempfile.NamedTemporaryFile(dir=folder, prefix=".write-test."):
            pass
    except OSError as exc:
        raise ValueError(f"results folder {folder} is not writable: {os_error_reason(exc)}") \
            from None
    return folder


def refuse_links(path: Path, root: Path) -> Path:
    """Refuse to write under ``path`` when it, or any folder between ``root`` and it, is a link
    (a ``report`` or run folder planted as a link would receive what dmfbench writes). ``root``
    itself is the user's choice and may be a link. A one-line :class:`RecordError` naming the
    link; returns ``path``."""
    try:
        inside = path.absolute().relative_to(root.absolute())
    except ValueError:
        return path  # not under root: the user named it themselves
    current = root
    for part in inside.parts:
        current = current / part
        if current.is_symlink():
            raise RecordError(f"{current} is a link; dmfbench never writes through a link "
                              "inside a results folder (remove it, or name the real folder)")
    return path


def make_dir(path: Path, root: Path) -> Path:
    """``mkdir -p`` of a folder under ``root``, refusing links on the way (:func:`refuse_links`)."""
    refuse_links(path, root)
    path.mkdir(parents=True, exist_ok=True)
    refuse_links(path, root)  # a link swapped in while the folders were made
    return path
