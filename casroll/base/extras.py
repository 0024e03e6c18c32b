"""Optional dependencies (pip extras): import them or say which install command is missing.

``require("mujoco", "mujoco", "the MuJoCo cross-check")`` returns the module, or raises
:class:`MissingExtraError` (a :class:`~casroll.base.errors.ConfigError`: the CLI exits with
status 2) with the one-line fix, e.g. ``pip install 'casroll[mujoco]'``.
"""

from __future__ import annotations

import importlib
from types import ModuleType

from casroll.base.errors import ConfigError

__all__ = ["MissingExtraError", "require"]


class MissingExtraError(ConfigError):
    """An optional dependency is not installed."""


def require(module: str, extra: str, what: str) -> ModuleType:
    """Import ``module`` for ``what``, or raise :class:`MissingExtraError` naming the extra."""
    try:
        return importlib.import_module(module)
    except ImportError as err:
        raise MissingExtraError(
            f"{what} needs the optional package '{module}' ({err.msg}); install it with: "
            f"python3 -m pip install 'casroll[{extra}]'"
        ) from None
