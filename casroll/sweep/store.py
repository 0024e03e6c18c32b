"""A sweep's results folder: claimed by one sweep at a time, finished runs kept on disk
atomically, resumable.

Layout::

    sweep.lock          held (``flock``) by the sweep writing the folder, while it runs
    sweep.json          the sweep's identity (spec, configuration, hash) -- written first
    parts/part-*.json   finished runs, one file per completed task, each written to a
                        temporary file, fsynced and renamed (never half a file)
    runs.csv            the table, one row per run (written when the sweep completes)

The folder given is claimed before anything is written in it (:meth:`Store.open`): made if
new, then locked with an exclusive ``flock`` on ``sweep.lock`` -- of two sweeps racing for
one folder exactly one gets it, the other is refused; the lock goes with the process, so a
sweep that was killed outright does not block its own resume. Then, under the lock:

* a folder holding the same sweep (``sweep.json`` with the same hash) is resumed: its
  finished runs are kept and only the missing ones run (resume is keyed by the hash of
  everything that decides the results: :meth:`~casroll.sweep.spec.SweepSpec.hash`);
* a folder of another sweep (another hash) is refused, and so is one that holds anything
  else (another command's results: casroll never mixes two runs in one folder);
* an empty or new folder gets ``sweep.json``.

A part file that cannot be read (truncated, not JSON, not a part) is named in a warning,
moved aside to ``parts/damaged-*`` and its runs run again. A sweep that stops before its
first run is on disk (bad input found late, Ctrl-C, a failed compile or worker) leaves the
folder as it found it (:meth:`Store.close` with ``discard``).
"""

from __future__ import annotations

import contextlib
import csv
import errno
import io
import json
import logging
import math
import os
import re
import shutil
import uuid
from dataclasses import dataclass, field
from pathlib import Path

from casroll.base.files import UnwritableFolderError, atomic_write
from casroll.io.folders import check_out_path
from casroll.sweep.spec import SweepError, SweepSpec

__all__ = ["LOCK", "META", "Store", "check_folder", "read_table", "write_table"]

log = logging.getLogger("casroll.sweep")

#: The lock file a running sweep holds in its folder, and the sweep's identity file.
LOCK, META = "sweep.lock", "sweep.json"

try:
    import fcntl
except ImportError:  # pragma: no cover - not on Windows
    fcntl = None


def _dump(obj) -> str:
    return json.dumps(obj, sort_keys=True, indent=1, allow_nan=True, default=str)


def _in_use(root: Path, what: str) -> SweepError:
    return SweepError(
        f"results folder {root} is in use: {what}. casroll never mixes two runs in one "
        f"folder: give a new or empty folder with --out, the folder of this same sweep to "
        f"resume it, or leave --out out for a fresh one."
    )


@dataclass
class Store:
    """The results folder of one sweep (module docstring)."""

    root: Path
    spec: SweepSpec
    rows: dict[int, dict] = field(default_factory=dict)
    #: The part files found damaged when the folder was opened (moved aside).
    damaged: list[Path] = field(default_factory=list)
    #: How many of :attr:`rows` succeeded.
    successes: int = 0
    _fd: int | None = field(default=None, repr=False)
    _created: Path | None = field(default=None, repr=False)  # top-most folder this made
    _fresh: bool = field(default=False, repr=False)  # sweep.json written by this open
    _written: list[Path] = field(default_factory=list, repr=False)

    @property
    def parts(self) -> Path:
        return self.root / "parts"

    # ------------------------------------------------------------------ claiming
    def open(self) -> Store:
        """Claim the folder and create or resume it (module docstring).

        Raises
        ------
        SweepError
            The folder is in use by another sweep, holds another sweep's results or
            anything else, or is a file; (``UnwritableFolderError``) it cannot be made.
        """
        self._make()
        self._lock()
        try:
            self._identity()
            self._read_parts()
        except BaseException:
            self.close(discard=True)
            raise
        return self

    def _make(self) -> None:
        root = self.root
        _, top = check_out_path(root, SweepError)
        try:
            if not root.exists():
                root.parent.mkdir(parents=True, exist_ok=True)
                try:
                    root.mkdir()
                    self._created = top
                except FileExistsError:
                    pass  # made by a concurrent sweep: the lock decides (below)
        except OSError as err:
            raise UnwritableFolderError(
                f"cannot create the results folder {root}: {err.strerror or err}. Choose "
                f"another with --out DIR."
            ) from None

    def _lock(self) -> None:
        """Hold an exclusive ``flock`` on ``sweep.lock`` (retried when the file was removed
        by the sweep that held it between our open and our lock)."""
        path = self.root / LOCK
        for _ in range(100):
            try:
                fd = os.open(path, os.O_RDWR | os.O_CREAT, 0o666)
            except OSError as err:
                self._remove_created()
                raise UnwritableFolderError(
                    f"cannot write to the results folder {self.root}: {err.strerror or err}. "
                    f"Choose another with --out DIR."
                ) from None
            if fcntl is None:  # pragma: no cover
                self._fd = fd
                return
            try:
                fcntl.flock(fd, fcntl.LOCK_EX | fcntl.LOCK_NB)
            except OSError as err:
                os.close(fd)
                if err.errno in (errno.EWOULDBLOCK, errno.EAGAIN, errno.EACCES):
                    raise _in_use(self.root, "another sweep is writing to it now") from None
                log.warning("cannot lock %s (%s): two sweeps could share it", path, err)
                self._fd = os.open(path, os.O_RDWR)
                return
            try:
                same = os.fstat(fd).st_ino == os.stat(path).st_ino
            except FileNotFoundError:
                same = False
            if same:
                self._fd = fd
                os.ftruncate(fd, 0)
                os.write(fd, f"pid {os.getpid()}\n".encode())
                return
            os.close(fd)  # the holder removed it as we opened it: lock the new one
        raise _in_use(self.root, "another sweep is writing to it now")  # pragma: no cover

    def _identity(self) -> None:
        root = self.root
        ident = {"hash": self.spec.hash(), **self.spec.identity()}
        meta = root / META
        names = sorted(n for n in os.listdir(root) if n != LOCK and not _RERUN.match(n))
        if META in names:
            try:
                old = json.loads(meta.read_text())
                old_hash = old["hash"]
            except (OSError, ValueError, KeyError, TypeError):
                raise SweepError(
                    f"{meta} is damaged (not a sweep's identity): the folder's results "
                    f"cannot be matched to this sweep. Choose another --out folder, or "
                    f"delete {root}"
                ) from None
            if old_hash != ident["hash"]:
                raise SweepError(
                    f"results folder {root} holds results of another sweep (hash {old_hash} != "
                    f"{ident['hash']}): choose another --out folder, or delete it"
                )
            return
        if names:
            shown = ", ".join(names[:4]) + (", ..." if len(names) > 4 else "")
            raise _in_use(root, f"it already holds {len(names)} file(s): {shown}")
        try:
            atomic_write(meta, lambda tmp: Path(tmp).write_text(_dump(ident) + "\n"))
        except OSError as err:
            raise UnwritableFolderError(
                f"cannot write to the results folder {root}: {err.strerror or err}. "
                f"Choose another with --out DIR."
            ) from None
        self._fresh = True

    def _read_parts(self) -> None:
        h = self.spec.hash()
        self.parts.mkdir(exist_ok=True)
        for p in sorted(self.parts.glob("part-*.json")):
            try:
                data = json.loads(p.read_text())
                rows = data["rows"] if data.get("hash") == h else []
                found = {int(r["index"]): r for r in rows}
            except (OSError, ValueError, KeyError, TypeError, AttributeError) as err:
                aside = p.with_name(f"damaged-{p.name}")
                os.replace(p, aside)
                self.damaged.append(aside)
                log.warning(
                    "part file %s is damaged (%s: %s): moved aside to %s; its runs run again",
                    p,
                    type(err).__name__,
                    err,
                    aside.name,
                )
                continue
            self.rows.update(found)
        self.successes = sum(bool(r.get("success")) for r in self.rows.values())

    # ------------------------------------------------------------------ writing
    def pending(self, indices) -> list[int]:
        return [i for i in indices if i not in self.rows]

    def add(self, rows: list[dict]) -> None:
        """Keep finished runs: one atomic file, then in memory."""
        if not rows:
            return
        first = min(int(r["index"]) for r in rows)
        path = self.parts / f"part-{first:07d}-{uuid.uuid4().hex[:8]}.json"
        body = _dump({"hash": self.spec.hash(), "rows": rows})
        atomic_write(path, lambda tmp: Path(tmp).write_text(body + "\n"))
        self._written.append(path)
        for r in rows:
            i = int(r["index"])
            self.successes += bool(r["success"]) - bool(self.rows.get(i, {}).get("success"))
            self.rows[i] = r

    def adopt(self, src: Path) -> Path:
        """Move the file ``src`` (made outside the folder, e.g. the sweep's plan) in."""
        dest = self.root / Path(src).name
        shutil.move(str(src), dest)
        self._written.append(dest)
        return dest

    def table(self) -> list[dict]:
        return [self.rows[i] for i in sorted(self.rows)]

    # ------------------------------------------------------------------ ending
    @property
    def started(self) -> bool:
        """Whether the folder holds finished runs of this sweep (from before or now)."""
        return bool(self.rows)

    def close(self, discard: bool = False) -> None:
        """Release the folder. With ``discard`` and no finished run on disk, remove what
        this sweep wrote (and the folder, if it made it): the folder is left as it was."""
        undo = discard and self._fresh and not self.rows
        if undo:
            for p in [*self._written, self.root / META]:
                p.unlink(missing_ok=True)
            with contextlib.suppress(OSError):
                self.parts.rmdir()
        if self._fd is not None:
            (self.root / LOCK).unlink(missing_ok=True)  # while holding it (see _lock)
            os.close(self._fd)
            self._fd = None
        if undo:
            self._remove_created()

    def _remove_created(self) -> None:
        """Remove the folders this sweep made, if they hold nothing."""
        if self._created is not None:
            try:
                empty = not os.listdir(self.root)
            except OSError:
                return
            if empty:
                shutil.rmtree(self._created, ignore_errors=True)
            self._created = None


_RERUN = re.compile(r"^run-\d+\.(json|npz)$")


def check_folder(root: Path, spec: SweepSpec) -> None:
    """Refuse (:class:`SweepError`) a folder :meth:`Store.open` would refuse, without
    claiming it: checked before the loop is compiled, and for ``--run K --out DIR``, which
    writes ``run-K.json`` (and ``.npz``) into DIR. A new or empty folder, one holding only
    such files, or this sweep's own folder passes."""
    root = Path(root)
    if root.exists() and not root.is_dir():
        raise SweepError(f"--out {root} is a file, not a folder. Choose a folder.")
    if not root.is_dir():
        return
    names = sorted(n for n in os.listdir(root) if n != LOCK and not _RERUN.match(n))
    if not names:
        return
    try:
        same = json.loads((root / META).read_text())["hash"] == spec.hash()
    except (OSError, ValueError, KeyError, TypeError):
        same = False
    if not same:
        shown = ", ".join(names[:4]) + (", ..." if len(names) > 4 else "")
        what = (
            "it holds results of another sweep"
            if META in names
            else f"it already holds {len(names)} file(s): {shown}"
        )
        raise _in_use(root, what)


check_rerun_folder = check_folder  # the name of the --run check


def _cell(v) -> str:
    if isinstance(v, bool):
        return "True" if v else "False"
    if isinstance(v, float):
        return repr(v) if math.isfinite(v) else ("nan" if math.isnan(v) else repr(v))
    return "" if v is None else str(v)


def write_table(path: Path, rows: list[dict], columns: list[str]) -> Path:
    """The table as CSV (floats with 17 significant digits: they read back exactly)."""
    buf = io.StringIO()
    w = csv.writer(buf, lineterminator="\n")
    w.writerow(columns)
    for r in rows:
        w.writerow([_cell(r.get(c)) for c in columns])
    text = buf.getvalue()
    atomic_write(Path(path), lambda tmp: Path(tmp).write_text(text))
    return Path(path)


def read_table(path: Path) -> list[dict]:
    """Rows of a ``runs.csv`` with numbers and booleans parsed (no pandas needed)."""

    def parse(s: str):
        if s in ("True", "False"):
            return s == "True"
        try:
            return int(s) if s.lstrip("-").isdigit() else float(s)
        except ValueError:
            return s

    with open(path, newline="") as fh:
        return [{k: parse(v) for k, v in row.items()} for row in csv.DictReader(fh)]
