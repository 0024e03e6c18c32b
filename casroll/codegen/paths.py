"""Where generated code and libraries live: the repository tree or the per-user cache.

* The per-user cache (:func:`cache_root`): ``$CASROLL_CACHE`` if set, else
  ``$XDG_CACHE_HOME/casroll``, else ``~/.cache/casroll``. Everything casroll compiles
  on its own (the simulator's rollouts, :func:`~casroll.codegen.compile_functions`,
  models without an ``out_dir``) goes there, keyed by content, never into the
  installed package.
* The repository's ``generated/`` (:data:`REPO_GENERATED`): the committed sources of the
  default model, used only from a source checkout (an editable install or a clone);
  an installed (non-editable) casroll has no such tree and uses the cache instead.
"""

from __future__ import annotations

import os
from pathlib import Path

__all__ = ["CACHE_ENV", "REPO_GENERATED", "cache_root", "source_checkout"]

#: The environment variable that moves the per-user cache.
CACHE_ENV = "CASROLL_CACHE"
_PACKAGE_ROOT = Path(__file__).resolve().parent.parent.parent
#: The repository's tree of committed generated code (exists in a source checkout only).
REPO_GENERATED = _PACKAGE_ROOT / "generated"


def cache_root() -> Path:
    """The per-user cache folder (not created here): see the module docstring."""
    env = os.environ.get(CACHE_ENV)
    if env:
        return Path(env).expanduser().resolve()
    xdg = os.environ.get("XDG_CACHE_HOME")
    base = Path(xdg).expanduser() if xdg and Path(xdg).is_absolute() else Path.home() / ".cache"
    return (base / "casroll").resolve()


def source_checkout() -> bool:
    """Whether casroll runs from a source checkout with the committed ``generated/``.

    True when the folder above the package holds ``pyproject.toml`` and ``generated/``
    (a clone or an editable install); False for an installed package (site-packages),
    which must never be written into.
    """
    return (_PACKAGE_ROOT / "pyproject.toml").is_file() and REPO_GENERATED.is_dir()
