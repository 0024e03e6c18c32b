"""Writing files safely: atomically (never a half-written file under the final name).

``atomic_write`` and ``save_npz`` moved here from ``casroll.simulate`` (which still
exports them) so that modules below the simulator (e.g. ``casroll.codegen``) can write
files without importing it.
"""

from __future__ import annotations

import os
import tempfile
from pathlib import Path

import numpy as np

__all__ = ["atomic_write", "save_npz"]


def atomic_write(path: Path, write) -> None:
    """Call ``write(tmp_path)`` then move the file into place (never a half-written file)."""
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
