"""Generic file helpers: atomic writes, ``.npz`` in and out, writable folders.

Every file casroll writes goes through :func:`atomic_write`: the data goes to a temporary
file in the destination folder, is flushed to disk, and then takes its final name with
``os.replace``, so a reader never sees a half-written file and a failed write (disk full,
Ctrl-C) leaves nothing behind. :func:`load_npz` is the one reader of ``.npz`` files given
by a user: a missing, truncated or foreign file raises :class:`InputError` with a one-line
message that names the file, never a ``BadZipFile`` or ``EOFError``.

No physics here, and no casroll imports: every module may use this one.
"""

from __future__ import annotations

import json
import os
import tempfile
import zipfile
from collections.abc import Callable, Iterable
from pathlib import Path

import numpy as np

__all__ = [
    "InputError",
    "UnwritableFolderError",
    "atomic_write",
    "load_npz",
    "save_npz",
    "writable_dir",
    "write_json",
    "write_text",
]


class InputError(ValueError):
    """An input the user gave (a file, a folder, a plan for another model) cannot be used.

    The message is one line that says what is wrong and how to fix it; the CLI exits
    with status 2 on it.
    """


class UnwritableFolderError(InputError, PermissionError):
    """A folder cannot be created or written to."""


def atomic_write(path: Path, write: Callable[[str], object]) -> None:
    """Call ``write(tmp_path)`` then move the file into place (never a half-written file).

    The temporary file lives in the destination folder (same file system, so the final
    ``os.replace`` is atomic), is ``fsync``-ed before it takes the final name and gets
    the usual permissions (``0666 & ~umask``). On any error or interruption it is
    removed and the exception propagates; an existing file at ``path`` is untouched.
    """
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    fd, tmp = tempfile.mkstemp(dir=path.parent, prefix=f".{path.name}.", suffix=path.suffix)
    os.close(fd)
    try:
        write(tmp)
        with open(tmp, "rb+") as fh:  # on disk before it takes the final name
            os.fsync(fh.fileno())
        umask = os.umask(0)
        os.umask(umask)
        os.chmod(tmp, 0o666 & ~umask)  # mkstemp makes 0600; give the usual permissions
        os.replace(tmp, path)
    except BaseException:
        if os.path.exists(tmp):
            os.unlink(tmp)
        raise


def save_npz(path, arrays: dict[str, np.ndarray]) -> Path:
    """``numpy.savez_compressed`` of ``arrays`` to ``path``, atomically; returns the path."""

    def write(tmp):
        with open(tmp, "wb") as fh:
            np.savez_compressed(fh, **arrays)

    atomic_write(Path(path), write)
    return Path(path)


def write_text(path, text: str) -> Path:
    """Write ``text`` (UTF-8) to ``path`` atomically; returns the path."""

    def write(tmp):
        Path(tmp).write_text(text, encoding="utf-8")

    atomic_write(Path(path), write)
    return Path(path)


def write_json(path, data) -> Path:
    """Write ``data`` as indented, key-sorted JSON, atomically; returns the path."""
    return write_text(path, json.dumps(data, indent=2, sort_keys=True) + "\n")


def load_npz(
    path, required: Iterable[str] = (), what: str = "data file", hint: str = ""
) -> dict[str, np.ndarray]:
    """All arrays of the ``.npz`` file ``path`` (read eagerly, no pickles).

    ``required`` names arrays the file must have; ``what`` names the kind of file in the
    messages ("plan file") and ``hint`` says how to get a good one.

    Raises
    ------
    InputError
        The file does not exist, is a folder, cannot be read, is not an ``.npz`` archive
        (truncated, garbage, another format), holds pickled objects, or lacks a required
        array.
    """
    p = Path(path)
    tail = f" {hint}" if hint else ""
    if not p.exists():
        raise InputError(f"{what} {p} does not exist.{tail}")
    if p.is_dir():
        raise InputError(f"{what} {p} is a folder, not a file.{tail}")
    try:
        with open(p, "rb") as fh:
            head = fh.read(6)
    except OSError as err:
        raise InputError(f"cannot read {what} {p}: {err.strerror or err}.{tail}") from None
    if not head:
        raise InputError(f"{what} {p} is empty.{tail}")
    if head == b"\x93NUMPY":
        raise InputError(f"{p} is a single .npy array, not a {what} (.npz archive).{tail}")
    if head[:2] != b"PK":
        raise InputError(f"{p} is not a {what}: not an .npz (zip) archive.{tail}")
    try:
        with np.load(p, allow_pickle=False) as d:
            arrays = {k: d[k] for k in d.files}
    except ValueError as err:
        if "pickle" not in str(err):
            raise InputError(f"{p} is not a readable {what} (damaged: {err}).{tail}") from None
        raise InputError(
            f"{p} holds pickled Python objects, which casroll never writes: not a {what}.{tail}"
        ) from None
    except (zipfile.BadZipFile, EOFError) as err:
        raise InputError(
            f"{p} is not a readable {what} (truncated or damaged: {err}).{tail}"
        ) from None
    except OSError as err:
        raise InputError(f"cannot read {what} {p}: {err.strerror or err}.{tail}") from None
    except Exception as err:  # anything else a damaged member raises (zlib, header parsing)
        raise InputError(
            f"{p} is not a readable {what} (damaged: {type(err).__name__}: {err}).{tail}"
        ) from None
    missing = [k for k in required if k not in arrays]
    if missing:
        raise InputError(
            f"{p} is not a {what}: it lacks {', '.join(missing)}"
            f" (it holds {', '.join(sorted(arrays)) or 'nothing'}).{tail}"
        )
    return arrays


def writable_dir(path, hint: str = "") -> Path:
    """Create ``path`` (with parents) if needed and check that files can be written in it.

    Raises
    ------
    UnwritableFolderError
        With the operating system's reason and ``hint`` (how to choose another folder).
    """
    p = Path(path)
    try:
        p.mkdir(parents=True, exist_ok=True)
        with tempfile.NamedTemporaryFile(dir=p, prefix=".write-test-"):
            pass
    except OSError as err:
        tail = f" {hint}" if hint else ""
        raise UnwritableFolderError(f"cannot write to {p}: {err.strerror or err}.{tail}") from None
    return p
