"""Results folders of the CLI's runs: unique, claimed atomically, marked until complete.

Rules (also in ``docs/bad_input_cli.md`` and ``casroll --help``):

* Without ``--out`` a run gets a new folder ``<tmp>/casroll-runs/<command>-<date>-<time>-
  <random>``, created atomically (``mkdtemp``): two runs started in the same second get
  two folders.
* ``--out DIR`` must be a new or an empty folder. A folder that already holds files is
  refused (exit status 2) -- two runs' files are never mixed -- and so is one that
  another run is writing to at the same moment (the claim is an exclusive create of the
  marker file, so exactly one of two racing runs wins).
* While a run works, its folder holds the marker file ``INCOMPLETE``. ``summary.json`` is
  written last, and only then is the marker removed: a folder is complete exactly when
  it has ``summary.json`` and no ``INCOMPLETE``.
* A run that fails on bad input (exit 2), is interrupted (Ctrl-C: 130; SIGTERM: 143) or
  cannot write (disk full, exit 1) removes everything it wrote (and the folder, if it
  made it). A computation that fails (exit 1) keeps what was finished, and the marker
  then says why the run stopped. A run killed outright (SIGKILL, power loss) leaves
  its marker behind.
"""

from __future__ import annotations

import os
import shutil
import tempfile
import time
from dataclasses import dataclass
from pathlib import Path

from casroll.base.files import InputError, UnwritableFolderError, write_json

__all__ = ["MARKER", "SUMMARY", "ResultsFolder", "check_out_path", "default_base"]

#: The file that marks a results folder as not finished (removed when its job completes).
MARKER = "INCOMPLETE"
#: A results folder's summary, written last by :meth:`ResultsFolder.finish`.
SUMMARY = "summary.json"


def default_base() -> Path:
    """``<tmp>/casroll-runs`` (``tmp`` from ``TMPDIR`` or the system default)."""
    return Path(tempfile.gettempdir()) / "casroll-runs"


def _ensure_base(base: Path) -> None:
    """Create the shared base folder like ``/tmp``: world-writable with the sticky bit, so
    that every user of the machine can make run folders in it."""
    if base.is_dir():
        return
    try:
        base.mkdir(parents=True)
        os.chmod(base, 0o1777)
    except FileExistsError:
        pass  # made by a concurrent run
    except OSError as err:
        raise UnwritableFolderError(
            f"cannot create the results folder {base}: {err.strerror or err}. "
            f"Choose a folder with --out DIR."
        ) from None


def _marker_text(command: str) -> str:
    return (
        "This casroll run has not finished: the results in this folder are incomplete.\n"
        f"command: {command}\n"
        f"started: {time.strftime('%Y-%m-%d %H:%M:%S')} (process {os.getpid()})\n"
    )


def check_out_path(path, error: type = InputError) -> tuple[Path, Path]:
    """``--out`` as a path that names a folder or can become one: not empty, not a file,
    and not under a file; raises ``error`` (one line) otherwise. Returns the path and its
    top-most ancestor that does not exist yet (the path itself when its parent exists)."""
    if not str(path).strip():
        raise error("--out needs a folder name (it was empty).")
    path = Path(path)
    if path.exists() and not path.is_dir():
        raise error(f"--out {path} is a file, not a folder. Choose a folder.")
    top = path
    while not top.parent.exists() and top.parent != top:
        top = top.parent
    if not top.parent.is_dir():
        raise error(
            f"cannot create the results folder {path}: {top.parent} is a file, not a "
            f"folder. Choose another with --out DIR."
        )
    return path, top


@dataclass
class ResultsFolder:
    """A run's results folder (see the module docstring).

    ``created`` is the top-most folder this run made (removed on :meth:`discard`), or
    ``None`` when the run was given an existing empty folder (then only its contents go).
    ``command`` is the subcommand (it names default folders); ``command_line`` the whole
    command, recorded in the marker.
    """

    path: Path
    created: Path | None
    command: str
    command_line: str = ""

    # ------------------------------------------------------------------ make one
    @classmethod
    def new(cls, command: str, base: Path | None = None, command_line: str = "") -> ResultsFolder:
        """A fresh, unique folder ``<base>/<command>-<YYYYmmdd-HHMMSS>-<random>``."""
        path = cls.fresh_path(command, base)
        folder = cls(path, path, command, command_line)
        folder._claim()
        return folder

    @staticmethod
    def fresh_path(command: str, base: Path | None = None) -> Path:
        """A new, unique, empty folder (made atomically) for a command that manages its
        own folder (no marker)."""
        base = default_base() if base is None else Path(base)
        _ensure_base(base)
        stamp = time.strftime("%Y%m%d-%H%M%S")
        try:
            return Path(tempfile.mkdtemp(prefix=f"{command}-{stamp}-", dir=base))
        except OSError as err:
            raise UnwritableFolderError(
                f"cannot create a results folder in {base}: {err.strerror or err}. "
                f"Choose a folder with --out DIR."
            ) from None

    @classmethod
    def open(cls, out, command: str, command_line: str = "") -> ResultsFolder:
        """``--out`` claimed (:meth:`claim`: a new or empty folder) when given, else a new
        folder (:meth:`new`): never an earlier run's folder."""
        if out:
            return cls.claim(out, command, command_line)
        return cls.new(command, command_line=command_line)

    @classmethod
    def claim(cls, path, command: str, command_line: str = "") -> ResultsFolder:
        """The folder given with ``--out``: made if new; if it exists it must be empty.

        Raises
        ------
        casroll.base.files.InputError
            The path is a file, the folder holds files or another run claimed it; or
            (``UnwritableFolderError``) it cannot be made or written to.
        """
        path, top = check_out_path(path)
        created: Path | None = None
        try:
            if not path.exists():
                path.parent.mkdir(parents=True, exist_ok=True)
                try:
                    path.mkdir()
                    created = top  # the top-most folder that did not exist
                except FileExistsError:
                    pass  # made by a concurrent run: it must be empty (below)
        except OSError as err:
            raise UnwritableFolderError(
                f"cannot create the results folder {path}: {err.strerror or err}. "
                f"Choose another with --out DIR."
            ) from None
        folder = cls(path, created, command, command_line)
        if created is None:
            folder._refuse_if_used()
        folder._claim()
        return folder

    def _refuse_if_used(self) -> None:
        try:
            names = sorted(os.listdir(self.path))
        except OSError as err:
            raise UnwritableFolderError(
                f"cannot read the results folder {self.path}: {err.strerror or err}. "
                f"Choose another with --out DIR."
            ) from None
        if names:
            shown = ", ".join(names[:4]) + (", ..." if len(names) > 4 else "")
            what = (
                f"another run is writing to it, or one failed or was killed in it (see its "
                f"{MARKER} file)"
                if MARKER in names
                else f"it already holds {len(names)} file(s): {shown}"
            )
            raise InputError(
                f"results folder {self.path} is in use: {what}. casroll never mixes two "
                f"runs in one folder: give a new or empty folder with --out, or leave "
                f"--out out for a fresh one under {default_base()}."
            )

    def _claim(self) -> None:
        """Create the marker exclusively: of two runs racing for a folder, one wins."""
        try:
            fd = os.open(self.path / MARKER, os.O_WRONLY | os.O_CREAT | os.O_EXCL, 0o666)
        except FileExistsError:
            raise InputError(
                f"results folder {self.path} is in use: another run is writing to it. "
                f"Give a new or empty folder with --out."
            ) from None
        except OSError as err:
            self.discard()
            raise UnwritableFolderError(
                f"cannot write to the results folder {self.path}: {err.strerror or err}. "
                f"Choose another with --out DIR."
            ) from None
        try:
            os.write(fd, _marker_text(self.command_line or self.command).encode())
        finally:
            os.close(fd)

    # ------------------------------------------------------------------ end of a run
    @property
    def marker(self) -> Path:
        return self.path / MARKER

    def finish(self, summary: dict) -> Path:
        """Write ``summary.json`` (last of all files), then remove the marker."""
        path = write_json(self.path / SUMMARY, summary)
        self.marker.unlink(missing_ok=True)
        return path

    def mark_failed(self, reason: str) -> None:
        """Keep the results written so far; the marker says why the run stopped."""
        try:
            with open(self.marker, "a", encoding="utf-8") as fh:
                fh.write(f"stopped: {time.strftime('%Y-%m-%d %H:%M:%S')}: {reason}\n")
        except OSError:
            pass  # the marker is there anyway (or the folder is gone)

    def discard(self) -> None:
        """Remove everything this run wrote (its folders too, if it made them)."""
        if self.created is not None:
            shutil.rmtree(self.created, ignore_errors=True)
            return
        for child in list(self.path.iterdir()) if self.path.is_dir() else []:
            if child.is_dir() and not child.is_symlink():
                shutil.rmtree(child, ignore_errors=True)
            else:
                child.unlink(missing_ok=True)
